/* A simulated CRM100 at the SPI message layer (see sim_crm100.h). */
#include "sim_crm100.h"

#include "../core/crm100_protocol.h"

/* The sensor's own checksum, written apart from the bridge's so that the two check each other. */
static uint8_t checksum5(const uint8_t *d)
{
    unsigned sum = 0u, i;
    for (i = 0u; i < 5u; ++i) {
        sum += d[i];
    }
    return (uint8_t)(~sum & 0xFFu);
}

uint32_t sim_crm100_sizeof(void)
{
    return (uint32_t)sizeof(sim_crm100_t);
}

void sim_crm100_init(sim_crm100_t *s, uint32_t seed, int32_t bias_mdps, int32_t noise_mdps)
{
    s->lcg = seed;
    s->bias_mdps = bias_mdps;
    s->noise_mdps = noise_mdps;
    s->temperature_raw = 600u; /* about 25 degC */
    s->range = SIM_POWER_ON_RANGE;
    s->status = CRM100_STATUS_OK;
    s->reset_held = 0;
    s->released_at_us = 0u;
    s->corrupt_next = 0;
    s->silent = 0;
    s->messages = 0u;
    s->bad_commands = 0u;
    s->last_rate_lsb = 0;
    s->last_rate_mdps = 0;
}

void sim_crm100_reset_line(sim_crm100_t *s, int held, uint32_t now_us)
{
    if (held) {
        s->range = SIM_POWER_ON_RANGE;
    } else if (s->reset_held) {
        s->released_at_us = now_us;
    }
    s->reset_held = held;
}

uint32_t sim_crm100_lsb_per_dps(uint8_t range_command)
{
    switch (range_command) {
    case CRM100_RANGE_75_DPS: return CRM100_LSB_PER_DPS_75;
    case CRM100_RANGE_150_DPS: return CRM100_LSB_PER_DPS_150;
    case CRM100_RANGE_300_DPS: return CRM100_LSB_PER_DPS_300;
    case CRM100_RANGE_900_DPS: return CRM100_LSB_PER_DPS_900;
    default: return 0u;
    }
}

/* Numerical Recipes' 32-bit LCG: enough for test noise, identical on every compiler. */
static int32_t noise(sim_crm100_t *s)
{
    uint32_t span = 2u * (uint32_t)s->noise_mdps + 1u;
    s->lcg = s->lcg * 1664525u + 1013904223u;
    return s->noise_mdps > 0 ? (int32_t)((s->lcg >> 8) % span) - s->noise_mdps : 0;
}

void sim_crm100_message(sim_crm100_t *s, const uint8_t tx[6], uint8_t rx[6], uint32_t now_us)
{
    uint8_t i;
    int32_t lsb;
    s->messages++;
    if (s->reset_held || s->silent) {
        for (i = 0; i < 6u; ++i) {
            rx[i] = 0xFFu;
        }
        return;
    }
    if ((uint32_t)(now_us - s->released_at_us) < CRM100_STARTUP_US) {
        rx[0] = SIM_STATUS_STARTING;
        s->last_rate_mdps = 0;
        lsb = 0;
    } else {
        rx[0] = s->status;
        s->last_rate_mdps = s->bias_mdps + noise(s);
        lsb = s->last_rate_mdps * (int32_t)sim_crm100_lsb_per_dps(s->range) / 1000;
        if (lsb > 32767) {
            lsb = 32767;
        } else if (lsb < -32768) {
            lsb = -32768;
        }
    }
    s->last_rate_lsb = (int16_t)lsb;
    rx[1] = (uint8_t)(((uint32_t)lsb >> 8) & 0xFFu);
    rx[2] = (uint8_t)((uint32_t)lsb & 0xFFu);
    rx[3] = (uint8_t)(s->temperature_raw >> 8);
    rx[4] = (uint8_t)(s->temperature_raw & 0xFFu);
    rx[5] = checksum5(rx);
    if (s->corrupt_next) {
        rx[5] ^= 0x5Au;
        s->corrupt_next = 0;
    }
    /* the command rules the next answer, if it is a whole, known command */
    if (checksum5(tx) == tx[5] && sim_crm100_lsb_per_dps(tx[0]) != 0u) {
        s->range = tx[0];
    } else {
        s->bad_commands++;
    }
}
