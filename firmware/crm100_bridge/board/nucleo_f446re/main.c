/* Board port: ST NUCLEO-F446RE (STM32F446RE, Cortex-M4), registers only (no HAL, no CMSIS).
 *
 * Clock: HSI 16 MHz -> PLL (M 8, N 168, P 4) -> 84 MHz SYSCLK/AHB, APB1 42 MHz (its
 * timers 84 MHz), APB2 84 MHz; flash 2 wait states (RM0390 3.4.1, 84 MHz at 2.7-3.6 V).
 *   SPI1   PA5 SCK, PA6 MISO, PA7 MOSI (AF5), mode 0 (CPOL 0, CPHA 0, as the public CRM100
 *          code configures it), 84 MHz / 128 = 656 kHz, MSB first, 8 bit, software CS
 *   CS     PB6 (Arduino D10), RESET PC7 (D9), push-pull outputs
 *   USART2 PA2 TX (AF7) -> the ST-LINK virtual COM port, 460800 8N1 (BRR 5 + 11/16: +0.16 %)
 *   TIM2   32-bit free-running at 1 MHz: the frame timestamp
 *   SysTick the sample tick at BRIDGE_RATE_HZ
 * Register addresses and bits: RM0390 (STM32F446xx reference manual), PM0214 (Cortex-M4).
 */
#include <stdint.h>

#include "../../core/bridge.h"
#include "../../core/bridge_port.h"

#ifndef BRIDGE_RATE_HZ
#define BRIDGE_RATE_HZ 1000u
#endif
#ifndef BRIDGE_RANGE
#define BRIDGE_RANGE CRM100_RANGE_300_DPS
#endif
#if BRIDGE_RATE_HZ < 100 || BRIDGE_RATE_HZ > 1000
#error "BRIDGE_RATE_HZ must be 100 ... 1000"
#endif
/* chip-select set-up and hold around a message, microseconds (not from a datasheet: the
 * public code waited 1 ms, which caps the rate at 500 Hz; raise this if your part needs it) */
#ifndef CS_DELAY_US
#define CS_DELAY_US 5u
#endif
#define SYSCLK_HZ 84000000u
/* SPI clock = SYSCLK / 2^SPI_DIV_LOG2 (APB2 = SYSCLK): 7 -> 656 kHz, the rate public code ran */
#define SPI_DIV_LOG2 7u
#define SPI_TIMEOUT_US 500u

#define REG(addr) (*(volatile uint32_t *)(addr))
#define RCC 0x40023800u
#define RCC_CR REG(RCC + 0x00u)
#define RCC_PLLCFGR REG(RCC + 0x04u)
#define RCC_CFGR REG(RCC + 0x08u)
#define RCC_AHB1ENR REG(RCC + 0x30u)
#define RCC_APB1ENR REG(RCC + 0x40u)
#define RCC_APB2ENR REG(RCC + 0x44u)
#define FLASH_ACR REG(0x40023C00u)
#define GPIOA 0x40020000u
#define GPIOB 0x40020400u
#define GPIOC 0x40020800u
#define GPIO_MODER(g) REG((g) + 0x00u)
#define GPIO_OSPEEDR(g) REG((g) + 0x08u)
#define GPIO_BSRR(g) REG((g) + 0x18u)
#define GPIO_AFRL(g) REG((g) + 0x20u)
#define SPI1 0x40013000u
#define SPI_CR1 REG(SPI1 + 0x00u)
#define SPI_SR REG(SPI1 + 0x08u)
#define SPI_DR REG(SPI1 + 0x0Cu)
#define USART2 0x40004400u
#define USART_SR REG(USART2 + 0x00u)
#define USART_DR REG(USART2 + 0x04u)
#define USART_BRR REG(USART2 + 0x08u)
#define USART_CR1 REG(USART2 + 0x0Cu)
#define TIM2 0x40000000u
#define TIM2_CR1 REG(TIM2 + 0x00u)
#define TIM2_EGR REG(TIM2 + 0x14u)
#define TIM2_CNT REG(TIM2 + 0x24u)
#define TIM2_PSC REG(TIM2 + 0x28u)
#define TIM2_ARR REG(TIM2 + 0x2Cu)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define NVIC_ISER1 REG(0xE000E104u)
#define USART2_IRQN 38u

#define USART_SR_TXE (1u << 7)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_TE (1u << 3)
#define SPI_SR_RXNE (1u << 0)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_MODF (1u << 5)
#define SPI_SR_OVR (1u << 6)
#define SPI_SR_BSY (1u << 7)

static bridge_t bridge;
static volatile uint32_t ticks_pending;

uint32_t port_time_us(void)
{
    return TIM2_CNT;
}

static void delay_us(uint32_t us)
{
    uint32_t t0 = TIM2_CNT;
    while ((uint32_t)(TIM2_CNT - t0) < us) {
    }
}

static int wait_sr(uint32_t bit, uint32_t t0)
{
    while ((SPI_SR & bit) == 0u) {
        if ((uint32_t)(TIM2_CNT - t0) > SPI_TIMEOUT_US) {
            return -1;
        }
    }
    return 0;
}

int port_spi_transfer(const uint8_t tx[6], uint8_t rx[6])
{
    uint32_t i, t0;
    int err = 0;
    GPIO_BSRR(GPIOB) = 1u << (6u + 16u); /* CS low */
    delay_us(CS_DELAY_US);
    t0 = TIM2_CNT;
    for (i = 0; i < CRM100_MSG_LEN && err == 0; ++i) {
        if (wait_sr(SPI_SR_TXE, t0) != 0) {
            err = 1;
            break;
        }
        *(volatile uint8_t *)&SPI_DR = tx[i];
        if (wait_sr(SPI_SR_RXNE, t0) != 0) {
            err = 1;
            break;
        }
        rx[i] = *(volatile uint8_t *)&SPI_DR;
    }
    while ((SPI_SR & SPI_SR_BSY) != 0u && (uint32_t)(TIM2_CNT - t0) <= SPI_TIMEOUT_US) {
    }
    if ((SPI_SR & (SPI_SR_MODF | SPI_SR_OVR)) != 0u) {
        (void)SPI_DR; /* RM0390 28.4.8: clear OVR by reading DR then SR */
        (void)SPI_SR;
        err = 1;
    }
    delay_us(CS_DELAY_US);
    GPIO_BSRR(GPIOB) = 1u << 6u; /* CS high */
    return err;
}

void port_reset_line(int held)
{
    GPIO_BSRR(GPIOC) = held ? (1u << (7u + 16u)) : (1u << 7u); /* RESET is active low */
}

void port_uart_kick(void)
{
    USART_CR1 |= USART_CR1_TXEIE; /* the interrupt drains the ring and switches itself off */
}

void USART2_IRQHandler(void)
{
    uint8_t byte;
    if ((USART_SR & USART_SR_TXE) != 0u) {
        if (bridge_ring_get(&bridge.ring, &byte)) {
            USART_DR = byte;
        } else {
            USART_CR1 &= ~USART_CR1_TXEIE;
        }
    }
}

void SysTick_Handler(void)
{
    ticks_pending++;
}

static void clock_init(void)
{
    FLASH_ACR = 2u | (1u << 8) | (1u << 9) | (1u << 10); /* 2 WS, prefetch, I- and D-cache */
    RCC_PLLCFGR = 8u | (168u << 6) | (1u << 16) | (7u << 24) | (2u << 28); /* HSI/8*168/4 = 84 MHz */
    RCC_CR |= 1u << 24;                                                  /* PLLON */
    while ((RCC_CR & (1u << 25)) == 0u) {                                /* PLLRDY */
    }
    RCC_CFGR = (4u << 10) | 2u; /* APB1 /2, APB2 /1, AHB /1, system clock from the PLL */
    while ((RCC_CFGR & (3u << 2)) != (2u << 2)) {
    }
}

static void set_mode(uint32_t gpio, uint32_t pin, uint32_t mode)
{
    GPIO_MODER(gpio) = (GPIO_MODER(gpio) & ~(3u << (2u * pin))) | (mode << (2u * pin));
    GPIO_OSPEEDR(gpio) |= 2u << (2u * pin); /* fast */
}

static void set_af(uint32_t gpio, uint32_t pin, uint32_t af)
{
    GPIO_AFRL(gpio) = (GPIO_AFRL(gpio) & ~(0xFu << (4u * pin))) | (af << (4u * pin));
    set_mode(gpio, pin, 2u);
}

static void peripherals_init(void)
{
    RCC_AHB1ENR |= 0x7u;                      /* GPIOA, GPIOB, GPIOC */
    RCC_APB1ENR |= (1u << 0) | (1u << 17);    /* TIM2, USART2 */
    RCC_APB2ENR |= 1u << 12;                  /* SPI1 */
    (void)RCC_APB2ENR;                        /* RM0390 6.3.11: a read after enabling a clock */

    TIM2_PSC = SYSCLK_HZ / 1000000u - 1u;     /* 84 MHz timer clock -> 1 MHz */
    TIM2_ARR = 0xFFFFFFFFu;
    TIM2_EGR = 1u;                            /* load the prescaler */
    TIM2_CR1 = 1u;

    GPIO_BSRR(GPIOB) = 1u << 6u;              /* CS idle high */
    GPIO_BSRR(GPIOC) = 1u << (7u + 16u);      /* RESET held from the start */
    set_mode(GPIOB, 6u, 1u);
    set_mode(GPIOC, 7u, 1u);
    set_af(GPIOA, 5u, 5u);
    set_af(GPIOA, 6u, 5u);
    set_af(GPIOA, 7u, 5u);
    set_af(GPIOA, 2u, 7u);
    set_af(GPIOA, 3u, 7u);

    /* master, baud /2^SPI_DIV_LOG2 (BR = SPI_DIV_LOG2 - 1), SSM + SSI, mode 0, 8 bit, MSB first, enabled */
    SPI_CR1 = (1u << 2) | ((SPI_DIV_LOG2 - 1u) << 3) | (1u << 9) | (1u << 8) | (1u << 6);

    USART_BRR = (5u << 4) | 11u;              /* 42 MHz / (16 * 5.6875) = 461538 baud */
    USART_CR1 = USART_CR1_UE | USART_CR1_TE;
    NVIC_ISER1 = 1u << (USART2_IRQN - 32u);

    SYST_RVR = SYSCLK_HZ / BRIDGE_RATE_HZ - 1u;
    SYST_CVR = 0u;
    SYST_CSR = 7u;                            /* processor clock, interrupt, enabled */
}

int main(void)
{
    clock_init();
    peripherals_init();
    bridge_init(&bridge, BRIDGE_RANGE);
    for (;;) {
        __asm__ volatile("cpsid i" ::: "memory");
        if (ticks_pending == 0u) {
            __asm__ volatile("wfi"); /* a pending interrupt still wakes it (PM0214 3.12.11) */
        }
        __asm__ volatile("cpsie i" ::: "memory");
        if (ticks_pending != 0u) {
            ticks_pending = 0u; /* ticks missed while busy are not made up: the timestamps show them */
            bridge_tick(&bridge);
        }
    }
}
