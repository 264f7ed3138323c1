/* Host unit test of the bridge core against the simulated CRM100.
 *
 * Every scenario runs on one bridge at 1 kHz with the UART drained at 460800 baud (46
 * bytes per tick) unless a scenario slows it: power-on reset and start-up, status bits,
 * bad CRM checksums, SPI errors, range changes, UART overrun, a sensor that goes silent
 * (restart after CRM100_FAILS_BEFORE_RESET failures), counter wrap and timestamp wrap.
 *
 * The test keeps its own model of what every frame must hold (counter, timestamp, the
 * answer the sensor gave, flags, range) without calling the core's encoder, checks the
 * UART bytes against it with its own decoder, and writes both out:
 *   <dir>/frames.bin    the bytes the UART sent
 *   <dir>/expected.csv  one row per frame: what the model says it holds
 * test/firmware/test_bridge_firmware.py then checks the same bytes against the Python
 * reference encoder (gyro_allan.io.bridge).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/bridge.h"
#include "port_host.h"

#define PERIOD_US 1000u
#define UART_BYTES_PER_TICK 46u
#define MAX_FRAMES 80000u
#define START_US (0xFFFFFFFFu - 2000000u + 1u) /* the timer wraps 2 s in */

typedef struct {
    uint16_t counter;
    uint32_t timestamp_us;
    uint8_t response[6];
    uint8_t flags;
    uint8_t range;
    int32_t rate_mdps;
} row_t;

static bridge_t bridge;
static row_t rows[MAX_FRAMES];
static uint32_t n_rows;
static uint8_t uart[MAX_FRAMES * BRIDGE_FRAME_LEN_V1];
static uint32_t uart_len;
static int failures;

/* the model */
static uint16_t m_counter;
static uint8_t m_range;          /* range the next answer is sampled under (0 = unknown) */
static uint8_t m_request;        /* range the test asked for */
static uint32_t m_ring_used;
static int m_dropped;
static uint32_t m_transfers_in_hold;

#define CHECK(cond, ...)                                                   \
    do {                                                                   \
        if (!(cond) && ++failures <= 20) {                                 \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);           \
            fprintf(stderr, __VA_ARGS__);                                  \
            fputc('\n', stderr);                                           \
        }                                                                  \
    } while (0)

static void drain(uint32_t max)
{
    uint8_t byte;
    uint32_t n = 0;
    while (n < max && bridge_ring_get(&bridge.ring, &byte)) {
        uart[uart_len++] = byte;
        n++;
    }
    m_ring_used -= (n < m_ring_used ? n : m_ring_used);
}

/* One tick and the model's prediction for it; a fault is injected before the call. */
static void tick(uint32_t uart_bytes, int corrupt, int spi_error)
{
    int held_before = host.reset_held;
    uint8_t flags = 0;
    host.now_us += PERIOD_US;
    host.transferred = 0;
    host.sim.corrupt_next = corrupt;
    host.spi_error_next = spi_error;
    bridge_tick(&bridge);
    if (!host.transferred) {
        host.spi_error_next = 0;
        drain(uart_bytes);
        return;
    }
    if (held_before && host.reset_held) {
        m_transfers_in_hold++;
    }
    if (spi_error) {
        flags |= BRIDGE_FLAG_SPI_ERROR;
    } else if (corrupt || host.sim.silent) {
        flags |= BRIDGE_FLAG_BAD_CRM_CHECKSUM;
    }
    if ((uint32_t)(host.transfer_us - host.released_at_us) < CRM100_STARTUP_US) {
        flags |= BRIDGE_FLAG_IN_RESET;
    }
    if (BRIDGE_RING_SIZE - m_ring_used >= BRIDGE_FRAME_LEN_V1) {
        row_t *r = &rows[n_rows++];
        r->counter = m_counter;
        r->timestamp_us = host.transfer_us;
        memcpy(r->response, host.last_rx, 6);
        r->flags = (uint8_t)(flags | (m_dropped ? BRIDGE_FLAG_OVERRUN : 0u));
        r->range = m_range;
        r->rate_mdps = spi_error ? 0 : host.sim.last_rate_mdps;
        m_ring_used += BRIDGE_FRAME_LEN_V1;
        m_dropped = 0;
    } else {
        m_dropped = 1;
    }
    m_counter++;
    if (!spi_error) {
        m_range = m_request;
    }
    if (host.reset_held && !held_before) {
        m_range = 0; /* the bridge restarted the sensor after this message */
    }
    drain(uart_bytes);
}

static void run(uint32_t ticks)
{
    uint32_t i;
    for (i = 0; i < ticks; ++i) {
        tick(UART_BYTES_PER_TICK, 0, 0);
    }
}

static void request(uint8_t range)
{
    CHECK(bridge_request_range(&bridge, range) == 0, "range 0x%02x refused", range);
    m_request = range;
}

/* RFC 1146 as written there (mod 255 at every step): independent of the core's version. */
static uint16_t fletcher_rfc(const uint8_t *d, unsigned n)
{
    unsigned s1 = 0, s2 = 0, i;
    for (i = 0; i < n; ++i) {
        s1 = (s1 + d[i]) % 255u;
        s2 = (s2 + s1) % 255u;
    }
    return (uint16_t)((s2 << 8) | s1);
}

static void check_uart_against_model(void)
{
    uint32_t i;
    CHECK(uart_len == n_rows * BRIDGE_FRAME_LEN_V1, "uart sent %u bytes for %u frames", uart_len, n_rows);
    for (i = 0; i < n_rows && (i + 1u) * BRIDGE_FRAME_LEN_V1 <= uart_len; ++i) {
        const uint8_t *f = &uart[i * BRIDGE_FRAME_LEN_V1];
        const row_t *r = &rows[i];
        uint16_t counter = (uint16_t)(f[4] | (f[5] << 8));
        uint32_t ts = (uint32_t)f[6] | ((uint32_t)f[7] << 8) | ((uint32_t)f[8] << 16) | ((uint32_t)f[9] << 24);
        uint16_t check = fletcher_rfc(&f[2], 16);
        int ok = f[0] == 0xA5 && f[1] == 0x5A && f[2] == 0x11 && f[3] == 14 && counter == r->counter &&
                 ts == r->timestamp_us && memcmp(&f[10], r->response, 6) == 0 && f[16] == r->flags &&
                 f[17] == r->range && f[18] == (check & 0xFF) && f[19] == (check >> 8);
        CHECK(ok, "frame %u differs from the model (counter %u/%u flags 0x%02x/0x%02x range 0x%02x/0x%02x)", i,
              counter, r->counter, f[16], r->flags, f[17], r->range);
        if (!ok) {
            break;
        }
    }
}

static uint32_t count_flag(uint8_t flag)
{
    uint32_t i, n = 0;
    for (i = 0; i < n_rows; ++i) {
        n += (rows[i].flags & flag) != 0;
    }
    return n;
}

/* the range byte is the one the data were taken under: lsb * 1000 / scale = the true rate */
static void check_rates_follow_range(void)
{
    uint32_t i, checked = 0;
    for (i = 0; i < n_rows; ++i) {
        const row_t *r = &rows[i];
        int32_t lsb = (int16_t)((r->response[1] << 8) | r->response[2]);
        int32_t scale = (int32_t)sim_crm100_lsb_per_dps(r->range);
        int32_t err;
        if (r->flags != 0 || scale == 0) {
            continue;
        }
        err = lsb * 1000 - r->rate_mdps * scale;
        CHECK(err > -1000 && err < 1000, "frame %u: %d LSB at range 0x%02x is not %d mdeg/s", i, lsb, r->range,
              r->rate_mdps);
        checked++;
    }
    CHECK(checked > 60000u, "only %u frames checked for their range", checked);
}

static int write_outputs(const char *dir)
{
    char path[1024];
    FILE *fb, *fc;
    uint32_t i;
    snprintf(path, sizeof path, "%s/frames.bin", dir);
    fb = fopen(path, "wb");
    snprintf(path, sizeof path, "%s/expected.csv", dir);
    fc = fopen(path, "w");
    if (fb == NULL || fc == NULL) {
        fprintf(stderr, "error: cannot write into %s\n", dir);
        return 1;
    }
    fwrite(uart, 1, uart_len, fb);
    fprintf(fc, "counter,timestamp_us,response_hex,flags,range_command,rate_mdps\n");
    for (i = 0; i < n_rows; ++i) {
        const row_t *r = &rows[i];
        fprintf(fc, "%u,%lu,%02x%02x%02x%02x%02x%02x,%u,%u,%ld\n", r->counter, (unsigned long)r->timestamp_us,
                r->response[0], r->response[1], r->response[2], r->response[3], r->response[4], r->response[5],
                r->flags, r->range, (long)r->rate_mdps);
    }
    fclose(fb);
    fclose(fc);
    return 0;
}

int main(int argc, char **argv)
{
    uint32_t i, before, resets_frames;
    uint8_t byte;
    const char *dir = argc > 1 ? argv[1] : ".";

    memset(&host, 0, sizeof host);
    sim_crm100_init(&host.sim, 12345u, 350, 2000); /* 0.35 deg/s bias, +-2 deg/s noise */
    host.now_us = START_US;
    m_request = CRM100_RANGE_300_DPS;
    bridge_init(&bridge, CRM100_RANGE_300_DPS);
    CHECK(host.reset_held, "power-on: RESET not held");
    CHECK(bridge_request_range(&bridge, 0x12) == -1, "a non-range byte was accepted");
    CHECK(crm100_checksum((const uint8_t *)"\x28\x00\x00\x00\x00") == 0xD7, "command checksum");

    /* power-on: 100 ms of reset with no message, then 300 ms of start-up frames */
    run(99);
    CHECK(n_rows == 0 && host.sim.messages == 0, "%u frames during the reset hold", n_rows);
    run(1);
    CHECK(!host.reset_held && n_rows == 1, "reset not released after %u us", CRM100_RESET_HOLD_US);
    run(600);
    CHECK(count_flag(BRIDGE_FLAG_IN_RESET) == CRM100_STARTUP_US / PERIOD_US, "%u start-up frames",
          count_flag(BRIDGE_FLAG_IN_RESET));
    run(2000);

    /* status bits are forwarded unchanged and flag nothing */
    host.sim.status = 0x42;
    run(10);
    host.sim.status = CRM100_STATUS_OK;
    for (i = 0; i < 10; ++i) {
        CHECK(rows[n_rows - 1 - i].response[0] == 0x42 && rows[n_rows - 1 - i].flags == 0, "status not forwarded");
    }
    CHECK(rows[n_rows - 11].response[0] == CRM100_STATUS_OK, "status 0x42 too early");

    /* bad CRM checksums and SPI errors: flagged, counted, never a restart */
    for (i = 0; i < 5; ++i) {
        tick(UART_BYTES_PER_TICK, 1, 0);
        run(7);
    }
    for (i = 0; i < 3; ++i) {
        tick(UART_BYTES_PER_TICK, 0, 1);
        run(11);
    }
    CHECK(count_flag(BRIDGE_FLAG_BAD_CRM_CHECKSUM) == 5 && count_flag(BRIDGE_FLAG_SPI_ERROR) == 3,
          "%u bad checksums, %u SPI errors flagged", count_flag(BRIDGE_FLAG_BAD_CRM_CHECKSUM),
          count_flag(BRIDGE_FLAG_SPI_ERROR));
    CHECK(bridge.resets == 0, "isolated faults restarted the sensor");

    /* range changes: each takes effect on the next answer, and the frame says which */
    request(CRM100_RANGE_75_DPS);
    run(500);
    request(CRM100_RANGE_900_DPS);
    run(500);
    request(CRM100_RANGE_150_DPS);
    tick(UART_BYTES_PER_TICK, 0, 1); /* an SPI error right at a change: the old range stays */
    run(500);
    request(CRM100_RANGE_300_DPS);
    run(500);

    /* UART overrun: a UART at a fifth of the needed speed for 300 ticks */
    before = n_rows;
    for (i = 0; i < 300; ++i) {
        tick(4, 0, 0);
    }
    run(100);
    CHECK(bridge.frames_dropped > 100 && count_flag(BRIDGE_FLAG_OVERRUN) > 0, "%u dropped, %u flagged overrun",
          bridge.frames_dropped, count_flag(BRIDGE_FLAG_OVERRUN));
    CHECK(n_rows - before < 400, "no frame was dropped");

    /* the sensor goes silent (unplugged): 0xFF answers, a restart after 100, then back */
    host.sim.silent = 1;
    run(150);
    CHECK(bridge.resets == 1, "%u restarts of a silent sensor", bridge.resets);
    host.sim.silent = 0;
    resets_frames = n_rows;
    run(1000);
    CHECK(bridge.state == BRIDGE_RUN, "not running after the restart");
    CHECK(rows[resets_frames].flags & BRIDGE_FLAG_IN_RESET, "no start-up flag after the restart");
    CHECK(m_transfers_in_hold == 0, "%u messages sent while RESET was held", m_transfers_in_hold);

    /* run on past the counter wrap (65536 messages) */
    run(63000);
    while (bridge_ring_get(&bridge.ring, &byte)) {
        uart[uart_len++] = byte;
    }
    CHECK(host.sim.bad_commands == 0, "%u commands the sensor could not take", host.sim.bad_commands);
    CHECK(m_counter < 5000u, "the counter did not wrap (next %u)", m_counter);
    CHECK(host.now_us < START_US, "the timer did not wrap");

    check_uart_against_model();
    check_rates_follow_range();
    if (write_outputs(dir) != 0) {
        return 2;
    }
    printf("host-test: %u frames, %u dropped, %u restarts, %u start-up, %u bad checksum, %u SPI error, "
           "%u overrun flags: %s\n", n_rows, bridge.frames_dropped, bridge.resets,
           count_flag(BRIDGE_FLAG_IN_RESET), count_flag(BRIDGE_FLAG_BAD_CRM_CHECKSUM),
           count_flag(BRIDGE_FLAG_SPI_ERROR), count_flag(BRIDGE_FLAG_OVERRUN), failures ? "FAIL" : "ok");
    return failures ? 1 : 0;
}
