/* bridge_port.h on the host: the simulated CRM100 sits behind the SPI transfer. */
#include "port_host.h"

#include <string.h>

#include "../core/bridge_port.h"

host_port_t host;

uint32_t port_time_us(void)
{
    return host.now_us;
}

int port_spi_transfer(const uint8_t tx[6], uint8_t rx[6])
{
    host.transferred = 1;
    host.transfer_us = host.now_us;
    if (host.spi_error_next) {
        host.spi_error_next = 0;
        memcpy(host.last_rx, rx, 6u);
        return 1;
    }
    sim_crm100_message(&host.sim, tx, rx, host.now_us);
    memcpy(host.last_rx, rx, 6u);
    return 0;
}

void port_reset_line(int held)
{
    if (!held && host.reset_held) {
        host.released_at_us = host.now_us;
    }
    host.reset_held = held;
    sim_crm100_reset_line(&host.sim, held, host.now_us);
}

void port_uart_kick(void)
{
    host.kicks++;
}
