/* The CRM100 bridge core: reset and start-up sequence, one SPI message per sample tick,
 * bridge frame v1 into a TX ring that the board's UART drains.
 *
 * C99, no dynamic memory, no floating point. Single producer (bridge_tick, main loop),
 * single consumer (bridge_ring_get, the UART interrupt): no lock is needed.
 */
#ifndef BRIDGE_H
#define BRIDGE_H

#include <stdint.h>

#include "crm100_protocol.h"

/* 25 frames: 25 ms of output at 1 kHz before frames are dropped (and flagged) */
#define BRIDGE_RING_SIZE 512u

typedef struct {
    volatile uint8_t buf[BRIDGE_RING_SIZE];
    volatile uint16_t head; /* written by the producer only; free-running */
    volatile uint16_t tail; /* written by the consumer only; free-running */
} bridge_ring_t;

typedef enum { BRIDGE_HOLD = 0, BRIDGE_STARTUP = 1, BRIDGE_RUN = 2 } bridge_state_t;

typedef struct {
    bridge_ring_t ring;
    bridge_state_t state;
    uint32_t since_us;      /* when the current state began */
    uint16_t counter;       /* counter of the next frame: +1 per SPI message, wraps */
    uint8_t range_request;  /* command sent in the next message */
    uint8_t range_in_use;   /* range the next answer was sampled under; 0 = unknown (after a reset) */
    uint8_t overrun;        /* BRIDGE_FLAG_OVERRUN while frames were dropped since the last one queued */
    uint16_t fails_in_row;  /* messages in a row with an SPI error or a bad checksum */
    uint32_t frames_queued;
    uint32_t frames_dropped;
    uint32_t resets;        /* sensor restarts after failures (the power-on one not counted) */
} bridge_t;

/* Start the power-on sequence: RESET held now, released after CRM100_RESET_HOLD_US. */
void bridge_init(bridge_t *b, uint8_t range_command);

/* Ask for another range; it is sent in the next message. Returns 0, or -1 for a byte
 * that is not one of the four range commands (nothing changes then). */
int bridge_request_range(bridge_t *b, uint8_t range_command);

/* One sample tick: advance the reset sequence, or do one SPI message and queue its frame. */
void bridge_tick(bridge_t *b);

/* UART side: take the next byte to send. Returns 1 and sets *byte, or 0 when empty. */
int bridge_ring_get(bridge_ring_t *r, uint8_t *byte);

/* Bytes waiting in the ring. */
uint16_t bridge_ring_used(const bridge_ring_t *r);

/* The pieces, exposed for tests. */
uint16_t bridge_fletcher16(const uint8_t *data, uint8_t len);
uint8_t crm100_checksum(const uint8_t *data);
void crm100_command(uint8_t range_command, uint8_t tx[CRM100_MSG_LEN]);
void bridge_encode_frame(uint8_t out[BRIDGE_FRAME_LEN_V1], uint16_t counter, uint32_t timestamp_us,
                         const uint8_t response[CRM100_MSG_LEN], uint8_t flags, uint8_t range_command);

#endif
