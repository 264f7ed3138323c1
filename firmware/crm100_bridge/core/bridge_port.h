/* What a board provides to the bridge core: four functions, no more.
 *
 * The core calls them from bridge_tick(), i.e. from the main loop once per sample tick
 * (the board raises the tick at 100 Hz ... 1 kHz). None is called from an interrupt.
 */
#ifndef BRIDGE_PORT_H
#define BRIDGE_PORT_H

#include <stdint.h>

/* A free-running microsecond counter; wraps at 2^32 (about 71.6 minutes). */
uint32_t port_time_us(void);

/* One chip-select-framed 6-byte full-duplex transfer. Returns 0 when the peripheral
 * completed it, nonzero on a peripheral fault (timeout, overrun, mode fault); rx holds
 * what was clocked in either way. */
int port_spi_transfer(const uint8_t tx[6], uint8_t rx[6]);

/* Drive the CRM100 RESET line: 1 = held in reset (line low), 0 = released. */
void port_reset_line(int held);

/* Bytes wait in the core's TX ring: start sending them if the UART is idle. */
void port_uart_kick(void);

#endif
