/* The STM32F4 registers this HAL uses, written from RM0390 (STM32F446) / RM0090 (STM32F405):
 * only those, at their reference-manual addresses. No vendor HAL, no CMSIS package needed. */
#ifndef BRIDGE_STM32F4_H
#define BRIDGE_STM32F4_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))

/* Cortex-M4 core (ARMv7-M ARM) */
#define SYST_CSR REG32(0xE000E010u)          /* SysTick control and status */
#define SYST_RVR REG32(0xE000E014u)          /* reload value */
#define SYST_CVR REG32(0xE000E018u)          /* current value (counts down) */
#define SYST_CSR_ENABLE 0x1u
#define SYST_CSR_TICKINT 0x2u
#define SYST_CSR_CLKSOURCE 0x4u              /* the processor clock */
#define SYST_CSR_COUNTFLAG 0x10000u
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define SCB_CPACR REG32(0xE000ED88u)         /* coprocessor access: the FPU (CP10, CP11) */
#define DWT_CTRL REG32(0xE0001000u)
#define DWT_CYCCNT REG32(0xE0001004u)
#define DEMCR REG32(0xE000EDFCu)

/* RCC (RM0390 §6.3) */
#define RCC_BASE 0x40023800u
#define RCC_AHB1ENR REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR REG32(RCC_BASE + 0x40u)
#define RCC_APB2ENR REG32(RCC_BASE + 0x44u)
#define RCC_AHB1ENR_GPIOAEN 0x1u
#define RCC_APB1ENR_USART2EN (1u << 17)

/* GPIO (RM0390 §7.4) */
#define GPIOA_BASE 0x40020000u
#define GPIO_MODER(base) REG32((base) + 0x00u)
#define GPIO_AFRL(base) REG32((base) + 0x20u)

/* USART2 (RM0390 §25.6): the NUCLEO's ST-LINK virtual COM port on PA2 (TX) / PA3 (RX), AF7 */
#define USART2_BASE 0x40004400u
#define USART_SR(base) REG32((base) + 0x00u)
#define USART_DR(base) REG32((base) + 0x04u)
#define USART_BRR(base) REG32((base) + 0x08u)
#define USART_CR1(base) REG32((base) + 0x0Cu)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_SR_ORE (1u << 3)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_OVER8 (1u << 15)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RE (1u << 2)
#define USART2_IRQ 38u

/* IWDG (RM0390 §19.4): the independent watchdog, the second line behind the protocol's */
#define IWDG_KR REG32(0x40003000u)
#define IWDG_PR REG32(0x40003004u)
#define IWDG_RLR REG32(0x40003008u)

/* The 96-bit unique ID (RM0390 §34.1) */
#define UID_BASE 0x1FFF7A10u

#endif
