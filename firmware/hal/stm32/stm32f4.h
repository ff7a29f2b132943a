/* The STM32F4 registers this HAL uses, written from RM0390 (STM32F446) / RM0090 (STM32F405):
 * only those, at their reference-manual addresses. No vendor HAL, no CMSIS package needed. */
#ifndef BRIDGE_STM32F4_H
#define BRIDGE_STM32F4_H

#include <stdbool.h>
#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#define REG8(addr) (*(volatile uint8_t *)(uintptr_t)(addr))

/* Cortex-M4 core (ARMv7-M ARM) */
#define SYST_CSR REG32(0xE000E010u)          /* SysTick control and status */
#define SYST_RVR REG32(0xE000E014u)          /* reload value */
#define SYST_CVR REG32(0xE000E018u)          /* current value (counts down) */
#define SYST_CSR_ENABLE 0x1u
#define SYST_CSR_TICKINT 0x2u
#define SYST_CSR_CLKSOURCE 0x4u              /* the processor clock */
#define SYST_CSR_COUNTFLAG 0x10000u
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define NVIC_IPR(irq) REG8(0xE000E400u + (irq))      /* priority: the upper 4 bits (F4) */
#define SCB_SHPR3 REG32(0xE000ED20u)         /* bits 31:24 SysTick's priority */
#define SCB_ICSR REG32(0xE000ED04u)          /* interrupt control and state */
#define SCB_ICSR_PENDSTSET (1u << 26)        /* SysTick's exception is pending */
#define SCB_CPACR REG32(0xE000ED88u)         /* coprocessor access: the FPU (CP10, CP11) */
#define DEMCR REG32(0xE000EDFCu)             /* debug exception and monitor control */
#define DEMCR_TRCENA (1u << 24)              /* the DWT on */
#define DWT_CTRL REG32(0xE0001000u)
#define DWT_CYCCNT REG32(0xE0001004u)        /* the core's cycles, wrapping */
#define DWT_CTRL_CYCCNTENA (1u << 0)

/* The clock every build runs at (QEMU's netduinoplus2 has it from reset; the NUCLEO's PLL) */
#define CORE_HZ 168000000u
#define TICK_HZ 1000u

/* RCC (RM0390 §6.3), PWR (§5.4), FLASH (§3.8) */
#define RCC_BASE 0x40023800u
#define RCC_CR REG32(RCC_BASE + 0x00u)
#define RCC_PLLCFGR REG32(RCC_BASE + 0x04u)
#define RCC_CFGR REG32(RCC_BASE + 0x08u)
#define RCC_AHB1ENR REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR REG32(RCC_BASE + 0x40u)
#define RCC_APB2ENR REG32(RCC_BASE + 0x44u)
#define RCC_CSR REG32(RCC_BASE + 0x74u)      /* the reset flags (§6.3.10) */
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_HSEBYP (1u << 18)             /* an external clock on OSC_IN (ST-LINK's MCO) */
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
#define RCC_CSR_RMVF (1u << 24)              /* write 1: clear the flags below */
#define RCC_CSR_BORRSTF (1u << 25)
#define RCC_CSR_PINRSTF (1u << 26)
#define RCC_CSR_PORRSTF (1u << 27)
#define RCC_CSR_SFTRSTF (1u << 28)
#define RCC_CSR_IWDGRSTF (1u << 29)
#define RCC_CSR_WWDGRSTF (1u << 30)
#define RCC_CSR_LPWRRSTF (1u << 31)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_CFGR_SW_PLL 0x2u
#define RCC_CFGR_SWS_MASK 0xCu
#define RCC_CFGR_SWS_PLL 0x8u
#define RCC_CFGR_PPRE1_DIV4 (5u << 10)
#define RCC_CFGR_PPRE2_DIV2 (4u << 13)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_AHB1ENR_GPIOBEN (1u << 1)
#define RCC_AHB1ENR_GPIOCEN (1u << 2)
#define RCC_AHB1ENR_GPIODEN (1u << 3)
#define RCC_APB1ENR_TIM2EN (1u << 0)
#define RCC_APB1ENR_TIM3EN (1u << 1)
#define RCC_APB1ENR_TIM4EN (1u << 2)
#define RCC_APB1ENR_TIM5EN (1u << 3)
#define RCC_APB1ENR_TIM12EN (1u << 6)
#define RCC_APB1ENR_TIM13EN (1u << 7)
#define RCC_APB1ENR_TIM14EN (1u << 8)
#define RCC_APB1ENR_USART2EN (1u << 17)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB2ENR_TIM1EN (1u << 0)
#define RCC_APB2ENR_TIM8EN (1u << 1)
#define RCC_APB2ENR_ADC1EN (1u << 8)
#define RCC_APB2ENR_ADC2EN (1u << 9)
#define RCC_APB2ENR_TIM10EN (1u << 17)
#define RCC_APB2ENR_TIM11EN (1u << 18)
#define PWR_CR REG32(0x40007000u)
#define PWR_CR_VOS_SCALE1 (3u << 14)
#define FLASH_ACR REG32(0x40023C00u)
#define FLASH_ACR_LATENCY_5WS 5u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)
#define FLASH_OPTKEYR REG32(0x40023C08u)
#define FLASH_SR REG32(0x40023C0Cu)
#define FLASH_OPTCR REG32(0x40023C14u)       /* the option bytes (RM0390 §3.9.10) */
#define FLASH_SR_BSY (1u << 16)
#define FLASH_OPTCR_OPTLOCK (1u << 0)
#define FLASH_OPTCR_OPTSTRT (1u << 1)
#define FLASH_OPTCR_BOR_LEV_MASK (3u << 2)   /* 00: level 3 (2.70 V), 11: off (the default) */
#define FLASH_OPTKEY1 0x08192A3Bu
#define FLASH_OPTKEY2 0x4C5D6E7Fu

/* GPIO (RM0390 §7.4) */
#define GPIOA_BASE 0x40020000u
#define GPIOB_BASE 0x40020400u
#define GPIOC_BASE 0x40020800u
#define GPIOD_BASE 0x40020C00u
#define GPIO_MODER(base) REG32((base) + 0x00u)
#define GPIO_PUPDR(base) REG32((base) + 0x0Cu)
#define GPIO_IDR(base) REG32((base) + 0x10u)
#define GPIO_ODR(base) REG32((base) + 0x14u)
#define GPIO_BSRR(base) REG32((base) + 0x18u)
#define GPIO_AFR(base, pin) REG32((base) + 0x20u + 4u * ((pin) / 8u))
#define GPIO_MODE_INPUT 0u
#define GPIO_MODE_OUTPUT 1u
#define GPIO_MODE_ALTERNATE 2u
#define GPIO_MODE_ANALOG 3u

static inline void gpio_mode(uint32_t base, uint32_t pin, uint32_t mode)
{
    GPIO_MODER(base) = (GPIO_MODER(base) & ~(3u << (2u * pin))) | (mode << (2u * pin));
}

static inline void gpio_alternate(uint32_t base, uint32_t pin, uint32_t af)
{
    uint32_t shift = 4u * (pin % 8u);
    GPIO_AFR(base, pin) = (GPIO_AFR(base, pin) & ~(0xFu << shift)) | (af << shift);
    gpio_mode(base, pin, GPIO_MODE_ALTERNATE);
}

static inline void gpio_pull_up(uint32_t base, uint32_t pin)
{
    GPIO_PUPDR(base) = (GPIO_PUPDR(base) & ~(3u << (2u * pin))) | (1u << (2u * pin));
}

/* The host build of the HAL (firmware/test/stm32_model.c) has the registers as plain memory; a
 * write to BSRR, which the chip turns into ODR's bits, is handed to that model, and a loop that
 * waits on a ready bit lets the model set it (STM32_SPIN: nothing on the chip). */
#ifdef STM32_REGISTER_MODEL
void stm32_model_bsrr_written(uint32_t base);
void stm32_model_spin(void);
void stm32_model_halt(void) __attribute__((noreturn));
#define GPIO_BSRR_WRITTEN(base) stm32_model_bsrr_written(base)
#define STM32_SPIN() stm32_model_spin()
#define STM32_HALT() stm32_model_halt()
#else
#define GPIO_BSRR_WRITTEN(base) ((void)0)
#define STM32_SPIN() ((void)0)
#define STM32_HALT() for (;;) {}
#endif

static inline void gpio_write(uint32_t base, uint32_t pin, bool high)
{
    GPIO_BSRR(base) = high ? 1u << pin : 1u << (pin + 16u);    /* atomic set / reset */
    GPIO_BSRR_WRITTEN(base);
}

/* A pin low with one store (the fault handler's: no call, no stack). */
#define GPIO_RESET(base, pin) (GPIO_BSRR(base) = 1u << ((pin) + 16u), GPIO_BSRR_WRITTEN(base))

static inline bool gpio_read(uint32_t base, uint32_t pin)
{
    return (GPIO_IDR(base) >> pin) & 1u;
}

/* USART2 (RM0390 §25.6): the NUCLEO's ST-LINK virtual COM port on PA2 (TX) / PA3 (RX), AF7;
 */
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
#define USART_CR1_TXEIE (1u << 7)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RE (1u << 2)
#define USART2_IRQ 38u

/* Timers (RM0390 §16–19): the encoders' TIM1/2/3/4/5/8, the PWM's TIM10/11/12/13/14 */
#define TIM1_BASE 0x40010000u
#define TIM2_BASE 0x40000000u
#define TIM3_BASE 0x40000400u
#define TIM4_BASE 0x40000800u
#define TIM5_BASE 0x40000C00u
#define TIM8_BASE 0x40010400u
#define TIM10_BASE 0x40014400u
#define TIM11_BASE 0x40014800u
#define TIM12_BASE 0x40001800u
#define TIM13_BASE 0x40001C00u
#define TIM14_BASE 0x40002000u
#define TIM_CR1(base) REG32((base) + 0x00u)
#define TIM_SMCR(base) REG32((base) + 0x08u)
#define TIM_DIER(base) REG32((base) + 0x0Cu)
#define TIM_SR(base) REG32((base) + 0x10u)
#define TIM_EGR(base) REG32((base) + 0x14u)
#define TIM_CCMR1(base) REG32((base) + 0x18u)
#define TIM_CCER(base) REG32((base) + 0x20u)
#define TIM_CNT(base) REG32((base) + 0x24u)
#define TIM_PSC(base) REG32((base) + 0x28u)
#define TIM_ARR(base) REG32((base) + 0x2Cu)
#define TIM_CCR(base, ch) REG32((base) + 0x30u + 4u * (ch))    /* ch 1 … 4 */
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_SMCR_SMS_ENCODER3 3u             /* count on both edges of TI1 and TI2: ×4 */
#define TIM_DIER_UIE (1u << 0)
#define TIM_SR_UIF (1u << 0)
#define TIM_EGR_UG (1u << 0)
#define TIM8_BRK_TIM12_IRQ 43u

/* ADC (RM0390 §13.13): the current-sense inputs, converted as injected groups */
#define ADC1_BASE 0x40012000u
#define ADC2_BASE 0x40012100u
#define ADC_CCR REG32(0x40012304u)
#define ADC_SR(base) REG32((base) + 0x00u)
#define ADC_CR1(base) REG32((base) + 0x04u)
#define ADC_CR2(base) REG32((base) + 0x08u)
#define ADC_SMPR1(base) REG32((base) + 0x0Cu)
#define ADC_SMPR2(base) REG32((base) + 0x10u)
#define ADC_JSQR(base) REG32((base) + 0x38u)
#define ADC_JDR(base, k) REG32((base) + 0x3Cu + 4u * ((k) - 1u))   /* k 1 … 4 */
#define ADC_SR_JEOC (1u << 2)
#define ADC_CR1_SCAN (1u << 8)
#define ADC_CR2_ADON (1u << 0)
#define ADC_CR2_JSWSTART (1u << 22)
#define ADC_CCR_ADCPRE_DIV4 (1u << 16)

/* IWDG (RM0390 §19.4): the independent watchdog, the second line behind the protocol's */
#define IWDG_KR REG32(0x40003000u)
#define IWDG_PR REG32(0x40003004u)
#define IWDG_RLR REG32(0x40003008u)

/* The 96-bit unique ID (RM0390 §34.1) */
#define UID_BASE 0x1FFF7A10u

#endif
