/* The host "board": port functions over a simulated CRM100 and a simulated microsecond
 * clock, for the host test and the host stream. Faults are injected through `host`. */
#ifndef PORT_HOST_H
#define PORT_HOST_H

#include <stdint.h>

#include "sim_crm100.h"

typedef struct {
    sim_crm100_t sim;
    uint32_t now_us;         /* the board's microsecond timer (the test advances it) */
    int spi_error_next;      /* the next transfer fails in the peripheral, never reaching the sensor */
    int reset_held;
    uint32_t released_at_us; /* when the reset line was last released */
    int transferred;         /* set by every transfer; the caller clears it */
    uint32_t transfer_us;    /* timer value at the last transfer */
    uint8_t last_rx[6];      /* what the last transfer clocked in */
    uint32_t kicks;
} host_port_t;

extern host_port_t host;

#endif
