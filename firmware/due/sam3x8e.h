/* The SAM3X8E's registers that the sketch gate's Arduino layer uses (UART, PWM, TWI1, WDT, PMC, EEFC, PIO) and the
 * Cortex-M3's SysTick and NVIC, written from the SAM3X/A datasheet (Atmel 11057) and the ARMv7-M Architecture
 * Reference Manual. Every address, bit field and peripheral ID here is checked against Atmel's ATSAM3X8E.svd
 * (the core's registers, absent from it, against the ARMv7-M manual) by tests/firmware/test_sam3x8e.py; a
 * value the SVD does not carry (a write key) says "datasheet:" and where. One form per line, as that test
 * reads them:
 *   #define <P>_BASE 0x...u                             a peripheral's base address
 *   #define ID_<P> nu                                   its peripheral identifier (= its NVIC interrupt)
 *   #define <REG> SAM_REG(<P>_BASE + 0x...u)            a register (<REG> is the SVD's name, or <P>_ and it)
 *   #define <REG>_<FIELD> (1u << n)                     a one-bit field
 *   #define <REG>_<FIELD>_Msk (0x...u << n)             a wider field, and its setter:
 *   #define <REG>_<FIELD>(v) (((uint32_t)(v) << n) & <REG>_<FIELD>_Msk)
 *   #define <REG>_<FIELD>_<VALUE> <REG>_<FIELD>(0x...u)  one of the field's enumerated values */
#ifndef SAM3X8E_H
#define SAM3X8E_H

#include <stdint.h>

#define SAM_REG(address) (*(volatile uint32_t *)(address))

/* ---------------------------------------------------------------- peripheral identifiers (datasheet 9.1) */
#define ID_EFC0 6u
#define ID_UART 8u
#define ID_PIOA 11u
#define ID_PIOB 12u
#define ID_PIOC 13u
#define ID_TWI1 23u
#define ID_PWM 36u

/* ---------------------------------------------------------------- base addresses (datasheet 7.2, Figure 7-1) */
#define TWI1_BASE 0x40090000u
#define PWM_BASE 0x40094000u
#define PMC_BASE 0x400E0600u
#define UART_BASE 0x400E0800u
#define EFC0_BASE 0x400E0A00u
#define EFC1_BASE 0x400E0C00u
#define PIOA_BASE 0x400E0E00u
#define PIOB_BASE 0x400E1000u
#define PIOC_BASE 0x400E1200u
#define WDT_BASE 0x400E1A50u
#define SYST_BASE 0xE000E010u /* ARMv7-M B3.3.2: the system timer */
#define NVIC_BASE 0xE000E100u /* ARMv7-M B3.4.3 */

/* ---------------------------------------------------------------- PMC: power management controller (28.15) */
#define PMC_PCER0 SAM_REG(PMC_BASE + 0x0010u)
#define PMC_PCER1 SAM_REG(PMC_BASE + 0x0100u)
#define CKGR_MOR SAM_REG(PMC_BASE + 0x0020u)
#define CKGR_MOR_MOSCXTEN (1u << 0)
#define CKGR_MOR_MOSCRCEN (1u << 3)
#define CKGR_MOR_MOSCXTST_Msk (0xFFu << 8)
#define CKGR_MOR_MOSCXTST(v) (((uint32_t)(v) << 8) & CKGR_MOR_MOSCXTST_Msk)
#define CKGR_MOR_KEY_Msk (0xFFu << 16)
#define CKGR_MOR_KEY(v) (((uint32_t)(v) << 16) & CKGR_MOR_KEY_Msk)
#define CKGR_MOR_MOSCSEL (1u << 24)
#define CKGR_MOR_KEY_PASSWD 0x37u /* datasheet: 28.15.9, the write key of CKGR_MOR */
#define CKGR_PLLAR SAM_REG(PMC_BASE + 0x0028u)
#define CKGR_PLLAR_DIVA_Msk (0xFFu << 0)
#define CKGR_PLLAR_DIVA(v) (((uint32_t)(v) << 0) & CKGR_PLLAR_DIVA_Msk)
#define CKGR_PLLAR_PLLACOUNT_Msk (0x3Fu << 8)
#define CKGR_PLLAR_PLLACOUNT(v) (((uint32_t)(v) << 8) & CKGR_PLLAR_PLLACOUNT_Msk)
#define CKGR_PLLAR_MULA_Msk (0x7FFu << 16)
#define CKGR_PLLAR_MULA(v) (((uint32_t)(v) << 16) & CKGR_PLLAR_MULA_Msk)
#define CKGR_PLLAR_ONE (1u << 29)
#define PMC_MCKR SAM_REG(PMC_BASE + 0x0030u)
#define PMC_MCKR_CSS_Msk (0x3u << 0)
#define PMC_MCKR_CSS(v) (((uint32_t)(v) << 0) & PMC_MCKR_CSS_Msk)
#define PMC_MCKR_CSS_MAIN_CLK PMC_MCKR_CSS(0x1u)
#define PMC_MCKR_CSS_PLLA_CLK PMC_MCKR_CSS(0x2u)
#define PMC_MCKR_PRES_Msk (0x7u << 4)
#define PMC_MCKR_PRES(v) (((uint32_t)(v) << 4) & PMC_MCKR_PRES_Msk)
#define PMC_MCKR_PRES_CLK_2 PMC_MCKR_PRES(0x1u)
#define PMC_SR SAM_REG(PMC_BASE + 0x0068u)
#define PMC_SR_MOSCXTS (1u << 0)
#define PMC_SR_LOCKA (1u << 1)
#define PMC_SR_MCKRDY (1u << 3)
#define PMC_SR_MOSCSELS (1u << 16)

/* ---------------------------------------------------------------- EEFC: flash wait states (18.5) */
#define EFC0_FMR SAM_REG(EFC0_BASE + 0x0000u)
#define EFC1_FMR SAM_REG(EFC1_BASE + 0x0000u)
#define EFC0_FMR_FWS_Msk (0xFu << 8)
#define EFC0_FMR_FWS(v) (((uint32_t)(v) << 8) & EFC0_FMR_FWS_Msk)

/* ---------------------------------------------------------------- PIO: parallel I/O, one block per port (31.7) */
#define PIO_PER(base) SAM_REG((base) + 0x0000u)
#define PIO_PDR(base) SAM_REG((base) + 0x0004u)
#define PIO_OER(base) SAM_REG((base) + 0x0010u)
#define PIO_SODR(base) SAM_REG((base) + 0x0030u)
#define PIO_CODR(base) SAM_REG((base) + 0x0034u)
#define PIO_PUDR(base) SAM_REG((base) + 0x0060u)
#define PIO_PUER(base) SAM_REG((base) + 0x0064u)
#define PIO_ABSR(base) SAM_REG((base) + 0x0070u)

/* ---------------------------------------------------------------- UART (34.6) */
#define UART_CR SAM_REG(UART_BASE + 0x0000u)
#define UART_CR_RSTRX (1u << 2)
#define UART_CR_RSTTX (1u << 3)
#define UART_CR_RXEN (1u << 4)
#define UART_CR_RXDIS (1u << 5)
#define UART_CR_TXEN (1u << 6)
#define UART_CR_TXDIS (1u << 7)
#define UART_CR_RSTSTA (1u << 8)
#define UART_MR SAM_REG(UART_BASE + 0x0004u)
#define UART_MR_PAR_Msk (0x7u << 9)
#define UART_MR_PAR(v) (((uint32_t)(v) << 9) & UART_MR_PAR_Msk)
#define UART_MR_PAR_NO UART_MR_PAR(0x4u)
#define UART_MR_CHMODE_Msk (0x3u << 14)
#define UART_MR_CHMODE(v) (((uint32_t)(v) << 14) & UART_MR_CHMODE_Msk)
#define UART_MR_CHMODE_NORMAL UART_MR_CHMODE(0x0u)
#define UART_IER SAM_REG(UART_BASE + 0x0008u)
#define UART_IER_RXRDY (1u << 0)
#define UART_IER_TXRDY (1u << 1)
#define UART_IDR SAM_REG(UART_BASE + 0x000Cu)
#define UART_IDR_TXRDY (1u << 1)
#define UART_SR SAM_REG(UART_BASE + 0x0014u)
#define UART_SR_RXRDY (1u << 0)
#define UART_SR_TXRDY (1u << 1)
#define UART_SR_OVRE (1u << 5)
#define UART_RHR SAM_REG(UART_BASE + 0x0018u)
#define UART_THR SAM_REG(UART_BASE + 0x001Cu)
#define UART_BRGR SAM_REG(UART_BASE + 0x0020u)
#define UART_BRGR_CD_Msk (0xFFFFu << 0)
#define UART_BRGR_CD(v) (((uint32_t)(v) << 0) & UART_BRGR_CD_Msk)

/* ---------------------------------------------------------------- TWI1: two-wire interface, master mode (33.11) */
#define TWI1_CR SAM_REG(TWI1_BASE + 0x0000u)
#define TWI1_CR_START (1u << 0)
#define TWI1_CR_STOP (1u << 1)
#define TWI1_CR_MSEN (1u << 2)
#define TWI1_CR_MSDIS (1u << 3)
#define TWI1_CR_SVDIS (1u << 5)
#define TWI1_CR_SWRST (1u << 7)
#define TWI1_MMR SAM_REG(TWI1_BASE + 0x0004u)
#define TWI1_MMR_IADRSZ_Msk (0x3u << 8)
#define TWI1_MMR_IADRSZ(v) (((uint32_t)(v) << 8) & TWI1_MMR_IADRSZ_Msk)
#define TWI1_MMR_MREAD (1u << 12)
#define TWI1_MMR_DADR_Msk (0x7Fu << 16)
#define TWI1_MMR_DADR(v) (((uint32_t)(v) << 16) & TWI1_MMR_DADR_Msk)
#define TWI1_IADR SAM_REG(TWI1_BASE + 0x000Cu)
#define TWI1_IADR_IADR_Msk (0xFFFFFFu << 0)
#define TWI1_IADR_IADR(v) (((uint32_t)(v) << 0) & TWI1_IADR_IADR_Msk)
#define TWI1_CWGR SAM_REG(TWI1_BASE + 0x0010u)
#define TWI1_CWGR_CLDIV_Msk (0xFFu << 0)
#define TWI1_CWGR_CLDIV(v) (((uint32_t)(v) << 0) & TWI1_CWGR_CLDIV_Msk)
#define TWI1_CWGR_CHDIV_Msk (0xFFu << 8)
#define TWI1_CWGR_CHDIV(v) (((uint32_t)(v) << 8) & TWI1_CWGR_CHDIV_Msk)
#define TWI1_CWGR_CKDIV_Msk (0x7u << 16)
#define TWI1_CWGR_CKDIV(v) (((uint32_t)(v) << 16) & TWI1_CWGR_CKDIV_Msk)
#define TWI1_SR SAM_REG(TWI1_BASE + 0x0020u)
#define TWI1_SR_TXCOMP (1u << 0)
#define TWI1_SR_RXRDY (1u << 1)
#define TWI1_SR_TXRDY (1u << 2)
#define TWI1_SR_NACK (1u << 8)
#define TWI1_RHR SAM_REG(TWI1_BASE + 0x0030u)
#define TWI1_THR SAM_REG(TWI1_BASE + 0x0034u)

/* ---------------------------------------------------------------- PWM: one channel block every 0x20 (38.7) */
#define PWM_ENA SAM_REG(PWM_BASE + 0x0004u)
#define PWM_DIS SAM_REG(PWM_BASE + 0x0008u)
#define PWM_CMR(ch) SAM_REG(PWM_BASE + 0x0200u + 0x20u * (ch))
#define PWM_CMR_CPRE_Msk (0xFu << 0)
#define PWM_CMR_CPRE(v) (((uint32_t)(v) << 0) & PWM_CMR_CPRE_Msk)
#define PWM_CMR_CPRE_MCK_DIV_32 PWM_CMR_CPRE(0x5u)
#define PWM_CMR_CPOL (1u << 9)
#define PWM_CDTY(ch) SAM_REG(PWM_BASE + 0x0204u + 0x20u * (ch))
#define PWM_CDTYUPD(ch) SAM_REG(PWM_BASE + 0x0208u + 0x20u * (ch))
#define PWM_CPRD(ch) SAM_REG(PWM_BASE + 0x020Cu + 0x20u * (ch))

/* ---------------------------------------------------------------- WDT: watchdog timer (16.5) */
#define WDT_CR SAM_REG(WDT_BASE + 0x0000u)
#define WDT_CR_WDRSTT (1u << 0)
#define WDT_CR_KEY_Msk (0xFFu << 24)
#define WDT_CR_KEY(v) (((uint32_t)(v) << 24) & WDT_CR_KEY_Msk)
#define WDT_CR_KEY_PASSWD 0xA5u /* datasheet: 16.5.1, the write key of WDT_CR */
#define WDT_MR SAM_REG(WDT_BASE + 0x0004u)
#define WDT_MR_WDV_Msk (0xFFFu << 0)
#define WDT_MR_WDV(v) (((uint32_t)(v) << 0) & WDT_MR_WDV_Msk)
#define WDT_MR_WDRSTEN (1u << 13)
#define WDT_MR_WDDIS (1u << 15)
#define WDT_MR_WDD_Msk (0xFFFu << 16)
#define WDT_MR_WDD(v) (((uint32_t)(v) << 16) & WDT_MR_WDD_Msk)
#define WDT_MR_WDDBGHLT (1u << 28)
#define WDT_MR_WDIDLEHLT (1u << 29)

/* ---------------------------------------------------------------- SysTick and NVIC (ARMv7-M B3.3, B3.4) */
#define SYST_CSR SAM_REG(SYST_BASE + 0x0000u)
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2)
#define SYST_CSR_COUNTFLAG (1u << 16)
#define SYST_RVR SAM_REG(SYST_BASE + 0x0004u)
#define SYST_RVR_RELOAD_Msk (0xFFFFFFu << 0)
#define SYST_RVR_RELOAD(v) (((uint32_t)(v) << 0) & SYST_RVR_RELOAD_Msk)
#define SYST_CVR SAM_REG(SYST_BASE + 0x0008u)
#define NVIC_ISER0 SAM_REG(NVIC_BASE + 0x0000u)
#define NVIC_ISER1 SAM_REG(NVIC_BASE + 0x0004u)

#endif
