/* CRM100 SPI protocol and bridge frame v1: the constants both sides of the wire use.
 *
 * The Python side holds the same facts in gyro_allan/crm100.py (CRM100) and
 * gyro_allan/io/bridge.py (frame); test/firmware/test_protocol_agrees.py parses this
 * header and fails when the two disagree.
 *
 * CRM100 facts come from public driver code (the datasheet was not available):
 *   - one message is 6 bytes, full duplex: the host sends command, 4 zero bytes and a
 *     checksum; the sensor answers status, rate (int16 big-endian), temperature (uint16
 *     big-endian) and a checksum;
 *   - checksum = bitwise NOT of the 8-bit sum of the first five bytes (both directions);
 *   - the command byte selects the range: 0x38/0x30/0x28/0x20 = +-75/150/300/900 deg/s;
 *   - RESET is active low; public code holds it low for 100 ms.
 * A range command takes effect on the next message: the answer to a message was sampled
 * before its command arrived (the bridge reports the range its data were taken under).
 */
#ifndef CRM100_PROTOCOL_H
#define CRM100_PROTOCOL_H

#define CRM100_MSG_LEN 6u
#define CRM100_RANGE_75_DPS 0x38u
#define CRM100_RANGE_150_DPS 0x30u
#define CRM100_RANGE_300_DPS 0x28u
#define CRM100_RANGE_900_DPS 0x20u
#define CRM100_DEFAULT_RANGE CRM100_RANGE_300_DPS
/* LSB per deg/s of each range (integers: 7200 / range) */
#define CRM100_LSB_PER_DPS_75 96u
#define CRM100_LSB_PER_DPS_150 48u
#define CRM100_LSB_PER_DPS_300 24u
#define CRM100_LSB_PER_DPS_900 8u
/* temperature: (raw - 531) / 2.75 degC */
#define CRM100_TEMP_OFFSET_RAW 531u
/* status byte of a healthy sensor; the bridge forwards any other value unchanged */
#define CRM100_STATUS_OK 0x00u
/* reset: hold the line this long, then wait this long before the data are trusted */
#define CRM100_RESET_HOLD_US 100000u
#define CRM100_STARTUP_US 300000u
/* this many failed messages in a row (SPI error or bad checksum) restart the sensor */
#define CRM100_FAILS_BEFORE_RESET 100u

/* bridge frame v1 (README "Bridge frame, version 1") */
#define BRIDGE_SYNC0 0xA5u
#define BRIDGE_SYNC1 0x5Au
#define BRIDGE_VERSION 1u
#define BRIDGE_TYPE_CRM100 1u
#define BRIDGE_BODY_LEN_V1 14u
#define BRIDGE_FRAME_LEN_V1 20u
#define BRIDGE_FLAG_SPI_ERROR 0x01u
#define BRIDGE_FLAG_BAD_CRM_CHECKSUM 0x02u
#define BRIDGE_FLAG_OVERRUN 0x04u
#define BRIDGE_FLAG_IN_RESET 0x08u
#define BRIDGE_DEFAULT_BAUD 460800u

#endif
