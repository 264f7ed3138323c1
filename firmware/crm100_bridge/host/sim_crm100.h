/* A simulated CRM100 at the SPI message layer (host only).
 *
 * The C host test puts it behind port_spi_transfer(); the Python tests load the same
 * code as a shared library (libcrm100_sim.so) behind the driver's spidev transport, so
 * both sides are checked against one model of the sensor. Integer arithmetic only.
 *
 * Behaviour (the public facts of crm100_protocol.h, plus choices of this model, marked):
 *   - RESET held: the sensor is silent, MISO reads 0xFF;
 *   - for CRM100_STARTUP_US after release: status SIM_STATUS_STARTING (model's choice),
 *     rate 0;
 *   - running: status sim->status (0 unless a test sets it), rate = true rate in
 *     milli-deg/s times the range's LSB per deg/s / 1000, saturated to int16, big-endian;
 *   - the command of a message rules the next answer; a command with a bad checksum or an
 *     unknown range byte is ignored and counted;
 *   - the power-on range is SIM_POWER_ON_RANGE (model's choice: the datasheet was not
 *     available).
 */
#ifndef SIM_CRM100_H
#define SIM_CRM100_H

#include <stdint.h>

#define SIM_STATUS_STARTING 0x01u
#define SIM_POWER_ON_RANGE 0x20u

typedef struct {
    uint32_t lcg;           /* noise generator state */
    int32_t bias_mdps;      /* true rate = bias + uniform noise in [-noise, +noise], milli-deg/s */
    int32_t noise_mdps;
    uint16_t temperature_raw;
    uint8_t range;          /* range command in effect */
    uint8_t status;         /* status byte while running */
    int reset_held;
    uint32_t released_at_us;
    int corrupt_next;       /* the next answer gets a wrong checksum */
    int silent;             /* disconnected: MISO reads 0xFF */
    uint32_t messages;
    uint32_t bad_commands;
    int16_t last_rate_lsb;  /* rate of the last answer (for tests) */
    int32_t last_rate_mdps; /* true rate behind it */
} sim_crm100_t;

uint32_t sim_crm100_sizeof(void);
void sim_crm100_init(sim_crm100_t *s, uint32_t seed, int32_t bias_mdps, int32_t noise_mdps);
void sim_crm100_reset_line(sim_crm100_t *s, int held, uint32_t now_us);
void sim_crm100_message(sim_crm100_t *s, const uint8_t tx[6], uint8_t rx[6], uint32_t now_us);
uint32_t sim_crm100_lsb_per_dps(uint8_t range_command);

#endif
