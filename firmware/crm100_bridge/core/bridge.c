/* The CRM100 bridge core (see bridge.h). */
#include "bridge.h"

#include "bridge_port.h"

/* RFC 1146 Fletcher-16 over len bytes: (sum2 << 8) | sum1, sums mod 255. The reduction
 * is taken once at the end (it commutes with the sums): no division in the loop, which
 * matters on cores without a divider. len <= 255 keeps sum2 below 2^32. */
uint16_t bridge_fletcher16(const uint8_t *data, uint8_t len)
{
    uint32_t s1 = 0, s2 = 0;
    uint8_t i;
    for (i = 0; i < len; ++i) {
        s1 += data[i];
        s2 += s1;
    }
    return (uint16_t)(((s2 % 255u) << 8) | (s1 % 255u));
}

/* CRM100 checksum: bitwise NOT of the 8-bit sum of the first five bytes (public driver code). */
uint8_t crm100_checksum(const uint8_t *data)
{
    uint8_t sum = (uint8_t)(data[0] + data[1] + data[2] + data[3] + data[4]);
    return (uint8_t)~sum;
}

void crm100_command(uint8_t range_command, uint8_t tx[CRM100_MSG_LEN])
{
    tx[0] = range_command;
    tx[1] = tx[2] = tx[3] = tx[4] = 0u;
    tx[5] = crm100_checksum(tx);
}

/* Bridge frame v1, README "Bridge frame, version 1": little-endian fields, the CRM100
 * answer unchanged, Fletcher-16 over bytes 2..17. */
void bridge_encode_frame(uint8_t out[BRIDGE_FRAME_LEN_V1], uint16_t counter, uint32_t timestamp_us,
                         const uint8_t response[CRM100_MSG_LEN], uint8_t flags, uint8_t range_command)
{
    uint8_t i;
    uint16_t check;
    out[0] = BRIDGE_SYNC0;
    out[1] = BRIDGE_SYNC1;
    out[2] = (uint8_t)((BRIDGE_VERSION << 4) | BRIDGE_TYPE_CRM100);
    out[3] = BRIDGE_BODY_LEN_V1;
    out[4] = (uint8_t)(counter & 0xFFu);
    out[5] = (uint8_t)(counter >> 8);
    out[6] = (uint8_t)(timestamp_us & 0xFFu);
    out[7] = (uint8_t)((timestamp_us >> 8) & 0xFFu);
    out[8] = (uint8_t)((timestamp_us >> 16) & 0xFFu);
    out[9] = (uint8_t)(timestamp_us >> 24);
    for (i = 0; i < CRM100_MSG_LEN; ++i) {
        out[10 + i] = response[i];
    }
    out[16] = flags;
    out[17] = range_command;
    check = bridge_fletcher16(&out[2], 16u);
    out[18] = (uint8_t)(check & 0xFFu);
    out[19] = (uint8_t)(check >> 8);
}

uint16_t bridge_ring_used(const bridge_ring_t *r)
{
    return (uint16_t)(r->head - r->tail);
}

/* Whole frame or nothing: a partial frame would cost the parser a resync. */
static int ring_put_frame(bridge_ring_t *r, const uint8_t *frame)
{
    uint16_t head = r->head;
    uint8_t i;
    if (BRIDGE_RING_SIZE - bridge_ring_used(r) < BRIDGE_FRAME_LEN_V1) {
        return -1;
    }
    for (i = 0; i < BRIDGE_FRAME_LEN_V1; ++i) {
        r->buf[(uint16_t)(head + i) & (BRIDGE_RING_SIZE - 1u)] = frame[i];
    }
    r->head = (uint16_t)(head + BRIDGE_FRAME_LEN_V1); /* published after the bytes (volatile order) */
    return 0;
}

int bridge_ring_get(bridge_ring_t *r, uint8_t *byte)
{
    uint16_t tail = r->tail;
    if (tail == r->head) {
        return 0;
    }
    *byte = r->buf[tail & (BRIDGE_RING_SIZE - 1u)];
    r->tail = (uint16_t)(tail + 1u);
    return 1;
}

static int is_range_command(uint8_t c)
{
    return c == CRM100_RANGE_75_DPS || c == CRM100_RANGE_150_DPS || c == CRM100_RANGE_300_DPS ||
           c == CRM100_RANGE_900_DPS;
}

static void hold_reset(bridge_t *b, uint32_t now)
{
    port_reset_line(1);
    b->state = BRIDGE_HOLD;
    b->since_us = now;
    b->range_in_use = 0u; /* the sensor's power-on range is not known */
    b->fails_in_row = 0u;
}

void bridge_init(bridge_t *b, uint8_t range_command)
{
    b->ring.head = 0u;
    b->ring.tail = 0u;
    b->counter = 0u;
    b->range_request = is_range_command(range_command) ? range_command : CRM100_DEFAULT_RANGE;
    b->overrun = 0u;
    b->frames_queued = 0u;
    b->frames_dropped = 0u;
    b->resets = 0u;
    hold_reset(b, port_time_us());
}

int bridge_request_range(bridge_t *b, uint8_t range_command)
{
    if (!is_range_command(range_command)) {
        return -1;
    }
    b->range_request = range_command;
    return 0;
}

void bridge_tick(bridge_t *b)
{
    uint8_t tx[CRM100_MSG_LEN], rx[CRM100_MSG_LEN] = {0u, 0u, 0u, 0u, 0u, 0u};
    uint8_t frame[BRIDGE_FRAME_LEN_V1];
    uint8_t flags = 0u;
    uint32_t now = port_time_us();

    if (b->state == BRIDGE_HOLD) {
        if ((uint32_t)(now - b->since_us) < CRM100_RESET_HOLD_US) {
            return; /* a sensor in reset cannot answer: no message, no frame */
        }
        port_reset_line(0);
        b->state = BRIDGE_STARTUP;
        b->since_us = now;
    }
    if (b->state == BRIDGE_STARTUP && (uint32_t)(now - b->since_us) >= CRM100_STARTUP_US) {
        b->state = BRIDGE_RUN;
    }

    crm100_command(b->range_request, tx);
    if (port_spi_transfer(tx, rx) != 0) {
        flags |= BRIDGE_FLAG_SPI_ERROR;
    } else if (crm100_checksum(rx) != rx[5]) {
        flags |= BRIDGE_FLAG_BAD_CRM_CHECKSUM;
    }
    if (b->state == BRIDGE_STARTUP) {
        flags |= BRIDGE_FLAG_IN_RESET;
    }
    bridge_encode_frame(frame, b->counter, now, rx, (uint8_t)(flags | b->overrun), b->range_in_use);
    b->counter = (uint16_t)(b->counter + 1u);
    if ((flags & BRIDGE_FLAG_SPI_ERROR) == 0u) {
        b->range_in_use = b->range_request; /* the sensor took the command: it rules the next answer */
    }
    if (ring_put_frame(&b->ring, frame) == 0) {
        b->overrun = 0u;
        b->frames_queued++;
        port_uart_kick();
    } else {
        b->overrun = BRIDGE_FLAG_OVERRUN;
        b->frames_dropped++;
    }

    if ((flags & (BRIDGE_FLAG_SPI_ERROR | BRIDGE_FLAG_BAD_CRM_CHECKSUM)) == 0u) {
        b->fails_in_row = 0u;
    } else if (b->state == BRIDGE_RUN && ++b->fails_in_row >= CRM100_FAILS_BEFORE_RESET) {
        b->resets++;
        hold_reset(b, now);
    }
}
