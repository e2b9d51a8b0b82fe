/* The Cortex-M3 reset path for QEMU's mps2-an385 (and any ARMv7-M part whose vector table sits at address 0):
 * the vector table, .data copied from flash and .bss zeroed (the linker script's symbols), the arguments from
 * semihosting, main, and its status out through exit(). A fault ends the run with a status of its own (134),
 * so a crash is a failed test, never a hang. */
#include <stdint.h>
#include <stdlib.h>

#include "semihost.h"

extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[], __stack_top[];
int main(int argc, char **argv);
void __libc_init_array(void);

void qt_reset(void);
void qt_fault(void);
void qt_ignore(void);
void qt_reset(void)
{
    static char *argv[48];
    for (uint32_t *src = __data_load, *dst = __data_start; dst < __data_end;) *dst++ = *src++;
    for (uint32_t *dst = __bss_start; dst < __bss_end;) *dst++ = 0;
    int argc = semihost_args(argv, 48);
    __libc_init_array(); /* constructors (C++ statics): none in C, but cheap */
    exit(main(argc, argv));
}

void qt_fault(void)
{
    uint32_t block[2] = {SH_ADP_STOPPED_APPLICATION_EXIT, 134u};
    semihost(SH_EXIT_EXTENDED, block);
    for (;;) {
    }
}

void qt_ignore(void) {}

/* newlib's __libc_init_array and __libc_fini_array call these (crti.o's, absent with -nostartfiles). */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}

/* The handlers a program may define; unset, an interrupt is ignored and a fault ends the run. */
void NMI_Handler(void) __attribute__((weak, alias("qt_fault")));
void HardFault_Handler(void) __attribute__((weak, alias("qt_fault")));
void MemManage_Handler(void) __attribute__((weak, alias("qt_fault")));
void BusFault_Handler(void) __attribute__((weak, alias("qt_fault")));
void UsageFault_Handler(void) __attribute__((weak, alias("qt_fault")));
void SVC_Handler(void) __attribute__((weak, alias("qt_ignore")));
void PendSV_Handler(void) __attribute__((weak, alias("qt_ignore")));
void SysTick_Handler(void) __attribute__((weak, alias("qt_ignore")));
void UART0_RX_Handler(void) __attribute__((weak, alias("qt_ignore"))); /* mps2-an385: IRQ 0 */
void UART0_TX_Handler(void) __attribute__((weak, alias("qt_ignore"))); /* IRQ 1 */

typedef void (*vector_t)(void);

/* ARMv7-M: the initial stack pointer, then the exceptions 1-15, then the external interrupts. */
__attribute__((section(".vectors"), used)) static const vector_t vectors[16 + 2] = {
    (vector_t)(uintptr_t)__stack_top,
    qt_reset,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0, 0, 0, 0,
    SVC_Handler,
    0, 0,
    PendSV_Handler,
    SysTick_Handler,
    UART0_RX_Handler,
    UART0_TX_Handler,
};
