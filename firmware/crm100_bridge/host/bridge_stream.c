/* The bridge core on the host, streaming frames to stdout: a stand-in for a flashed board.
 *
 *   bridge_stream [--rate-hz 1000] [--seconds 10] [--realtime] [--truth truth.csv]
 *                 [--range-at SAMPLE:0xCC] [--corrupt-every N]
 *
 * The simulated CRM100 (0.35 deg/s bias, +-2 deg/s uniform noise) answers every message;
 * the timer advances by exactly one period per tick, --realtime paces ticks on the wall
 * clock. --truth writes, per frame, what the sensor said and the flags it must carry.
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "../core/bridge.h"
#include "port_host.h"

static bridge_t bridge;

static int usage(const char *why)
{
    fprintf(stderr, "error: %s — usage: bridge_stream [--rate-hz 100..1000] [--seconds S] [--realtime] "
                    "[--truth FILE] [--range-at SAMPLE:0xCC] [--corrupt-every N]\n", why);
    return 2;
}

int main(int argc, char **argv)
{
    long rate_hz = 1000, corrupt_every = 0, range_at = -1;
    double seconds = 10.0;
    unsigned range_cmd = 0;
    int realtime = 0, a;
    const char *truth_path = NULL;
    FILE *truth = NULL;
    uint32_t period_us, ticks, t, counter = 0, transfers_since_release = 0;
    uint8_t range_model = 0, byte, out[64];
    struct timespec next;

    for (a = 1; a < argc; ++a) {
        if (strcmp(argv[a], "--rate-hz") == 0 && a + 1 < argc) {
            rate_hz = strtol(argv[++a], NULL, 10);
        } else if (strcmp(argv[a], "--seconds") == 0 && a + 1 < argc) {
            seconds = strtod(argv[++a], NULL);
        } else if (strcmp(argv[a], "--realtime") == 0) {
            realtime = 1;
        } else if (strcmp(argv[a], "--truth") == 0 && a + 1 < argc) {
            truth_path = argv[++a];
        } else if (strcmp(argv[a], "--range-at") == 0 && a + 1 < argc) {
            if (sscanf(argv[++a], "%ld:%x", &range_at, &range_cmd) != 2) {
                return usage("--range-at takes SAMPLE:0xCC");
            }
        } else if (strcmp(argv[a], "--corrupt-every") == 0 && a + 1 < argc) {
            corrupt_every = strtol(argv[++a], NULL, 10);
        } else {
            return usage(argv[a]);
        }
    }
    if (rate_hz < 100 || rate_hz > 1000 || seconds <= 0.0 || 1000000 % rate_hz != 0) {
        return usage("the rate must divide 1 s into whole microseconds, 100 ... 1000 Hz");
    }
    if (truth_path != NULL && (truth = fopen(truth_path, "w")) == NULL) {
        return usage("cannot write the --truth file");
    }
    if (truth != NULL) {
        fprintf(truth, "counter,timestamp_us,rate_lsb,range_command,flags\n");
    }
    period_us = (uint32_t)(1000000 / rate_hz);
    ticks = (uint32_t)(seconds * (double)rate_hz);
    memset(&host, 0, sizeof host);
    sim_crm100_init(&host.sim, 2024u, 350, 2000);
    bridge_init(&bridge, CRM100_RANGE_300_DPS);
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (t = 0; t < ticks; ++t) {
        uint8_t flags = 0;
        size_t n = 0;
        int corrupt;
        host.now_us += period_us;
        host.transferred = 0;
        corrupt = corrupt_every > 0 && transfers_since_release > 0 &&
                  transfers_since_release % (uint32_t)corrupt_every == 0;
        host.sim.corrupt_next = corrupt;
        if (range_at >= 0 && (long)counter == range_at) {
            if (bridge_request_range(&bridge, (uint8_t)range_cmd) != 0) {
                return usage("--range-at needs a range command byte 0x38, 0x30, 0x28 or 0x20");
            }
        }
        bridge_tick(&bridge);
        if (host.transferred) {
            flags = corrupt ? BRIDGE_FLAG_BAD_CRM_CHECKSUM : 0u;
            if ((uint32_t)(host.transfer_us - host.released_at_us) < CRM100_STARTUP_US) {
                flags |= BRIDGE_FLAG_IN_RESET;
            }
            if (truth != NULL) {
                fprintf(truth, "%lu,%lu,%d,%u,%u\n", (unsigned long)(counter & 0xFFFFu),
                        (unsigned long)host.transfer_us, host.sim.last_rate_lsb, range_model, flags);
            }
            range_model = bridge.range_request;
            counter++;
            transfers_since_release++;
        }
        while (n < sizeof out && bridge_ring_get(&bridge.ring, &byte)) {
            out[n++] = byte;
        }
        if (n > 0 && (fwrite(out, 1, n, stdout) != n || fflush(stdout) != 0)) {
            return 1; /* the reader went away */
        }
        if (realtime) {
            next.tv_nsec += (long)period_us * 1000L;
            if (next.tv_nsec >= 1000000000L) {
                next.tv_nsec -= 1000000000L;
                next.tv_sec++;
            }
            clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        }
    }
    if (truth != NULL) {
        fclose(truth);
    }
    fprintf(stderr, "bridge_stream: %lu frames, %lu dropped\n", (unsigned long)bridge.frames_queued,
            (unsigned long)bridge.frames_dropped);
    return 0;
}
