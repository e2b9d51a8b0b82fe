/* The sketch gate's board layer (Arduino.h): reset, clocks, time, watchdog, pins, and SerialUSB on the UART.
 * Written from the SAM3X/A datasheet; register names and fields from sam3x8e.h. */
#include "Arduino.h"

#include "due_pins.h"
#include "sam3x8e.h"

extern "C" {
extern uint32_t __data_load[], __data_start[], __data_end[], __bss_start[], __bss_end[], __stack_top[];
void __libc_init_array(void);
void _init(void) {}
void _fini(void) {}
void Reset_Handler(void);
void Default_Handler(void);
void SysTick_Handler(void);
void UART_Handler(void);
}

/* ------------------------------------------------------------------ clocks (datasheet 28.2, 28.12) */

static void clocks_init(void)
{
    /* 84 MHz from flash needs 4 wait states (datasheet 46.2: FWS = 4 above 64 MHz at VDDCORE 1.8 V) */
    EFC0_FMR = EFC0_FMR_FWS(4u);
    EFC1_FMR = EFC0_FMR_FWS(4u);
    /* the 12 MHz crystal, with a start-up time of 8 x 8 slow-clock cycles, then switched to */
    CKGR_MOR = CKGR_MOR_KEY(CKGR_MOR_KEY_PASSWD) | CKGR_MOR_MOSCXTST(8u) | CKGR_MOR_MOSCRCEN | CKGR_MOR_MOSCXTEN;
    while (!(PMC_SR & PMC_SR_MOSCXTS)) {
    }
    CKGR_MOR = CKGR_MOR_KEY(CKGR_MOR_KEY_PASSWD) | CKGR_MOR_MOSCXTST(8u) | CKGR_MOR_MOSCRCEN | CKGR_MOR_MOSCXTEN |
               CKGR_MOR_MOSCSEL;
    while (!(PMC_SR & PMC_SR_MOSCSELS)) {
    }
    PMC_MCKR = (PMC_MCKR & ~PMC_MCKR_CSS_Msk) | PMC_MCKR_CSS_MAIN_CLK;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
    /* PLLA = 12 MHz x (MULA + 1) / DIVA = 168 MHz; master clock PLLA / 2 */
    CKGR_PLLAR = CKGR_PLLAR_ONE | CKGR_PLLAR_MULA(13u) | CKGR_PLLAR_PLLACOUNT(0x3Fu) | CKGR_PLLAR_DIVA(1u);
    while (!(PMC_SR & PMC_SR_LOCKA)) {
    }
    PMC_MCKR = PMC_MCKR_PRES_CLK_2 | PMC_MCKR_CSS_MAIN_CLK;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
    PMC_MCKR = PMC_MCKR_PRES_CLK_2 | PMC_MCKR_CSS_PLLA_CLK;
    while (!(PMC_SR & PMC_SR_MCKRDY)) {
    }
}

static void clock_enable(uint32_t id)
{
    if (id < 32u) PMC_PCER0 = 1u << id;
    else PMC_PCER1 = 1u << (id - 32u);
}

/* ------------------------------------------------------------------ time: SysTick every 1 ms */

static volatile uint32_t ticks_ms;

void SysTick_Handler(void) { ++ticks_ms; }

static void time_init(void)
{
    SYST_RVR = SYST_RVR_RELOAD(F_CPU / 1000u - 1u);
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

uint32_t millis(void) { return ticks_ms; }

uint32_t micros(void)
{
    uint32_t ms, count;
    do { /* a wrap between the two reads: read again */
        ms = ticks_ms;
        count = SYST_CVR;
    } while (ms != ticks_ms); /* interrupts enabled, as in the sketch: the wrap's interrupt is taken between */
    return ms * 1000u + (F_CPU / 1000u - 1u - count) / (F_CPU / 1000000u);
}

/* ------------------------------------------------------------------ watchdog (datasheet 16) */

/* WDT counts the slow clock / 128: 256 Hz, 12 bits (16 s at most). */
void watchdogEnable(uint32_t ms)
{
    uint32_t counts = ms * 256u / 1000u;
    if (counts == 0u) counts = 1u;
    if (counts > 0xFFFu) counts = 0xFFFu;
    WDT_MR = WDT_MR_WDV(counts) | WDT_MR_WDD(counts) | WDT_MR_WDRSTEN | WDT_MR_WDDBGHLT | WDT_MR_WDIDLEHLT;
}

void watchdogDisable(void) { WDT_MR = WDT_MR_WDDIS; }

void watchdogReset(void) { WDT_CR = WDT_CR_KEY(WDT_CR_KEY_PASSWD) | WDT_CR_WDRSTT; }

extern "C" void watchdogSetup(void) __attribute__((weak));
void watchdogSetup(void) { watchdogDisable(); }

/* ------------------------------------------------------------------ pins */

void pinMode(uint32_t pin, uint32_t mode)
{
    const due_pin_t *p = due_pin(pin);
    if (!p) return;
    clock_enable(p->port == PIOB_BASE ? ID_PIOB : ID_PIOC);
    PIO_PER(p->port) = 1u << p->bit;
    if (mode == OUTPUT) PIO_OER(p->port) = 1u << p->bit;
}

void digitalWrite(uint32_t pin, uint32_t value)
{
    const due_pin_t *p = due_pin(pin);
    if (!p) return;
    if (value) PIO_SODR(p->port) = 1u << p->bit;
    else PIO_CODR(p->port) = 1u << p->bit;
}

/* ------------------------------------------------------------------ SerialUSB on the UART (datasheet 34) */

#define RING 256u
static volatile uint8_t rx_ring[RING], tx_ring[RING];
static volatile uint16_t rx_head, rx_tail, tx_head, tx_tail; /* head: written next; tail: read next */

UartSerial SerialUSB;

void UartSerial::begin(unsigned long baud)
{
    clock_enable(ID_PIOA);
    clock_enable(ID_UART);
    PIO_PDR(DUE_UART_PORT) = (1u << DUE_UART_RX_BIT) | (1u << DUE_UART_TX_BIT);
    PIO_ABSR(DUE_UART_PORT) &= ~((1u << DUE_UART_RX_BIT) | (1u << DUE_UART_TX_BIT)); /* peripheral A */
    PIO_PUER(DUE_UART_PORT) = 1u << DUE_UART_RX_BIT;
    UART_CR = UART_CR_RSTRX | UART_CR_RSTTX | UART_CR_RXDIS | UART_CR_TXDIS;
    UART_MR = UART_MR_PAR_NO | UART_MR_CHMODE_NORMAL;
    UART_BRGR = UART_BRGR_CD((F_CPU + 8u * baud) / (16u * baud)); /* baud = MCK / (16 CD) */
    UART_IER = UART_IER_RXRDY;
    NVIC_ISER0 = 1u << ID_UART;
    UART_CR = UART_CR_RXEN | UART_CR_TXEN;
    ready = true;
}

void UART_Handler(void)
{
    uint32_t sr = UART_SR;
    if (sr & UART_SR_RXRDY) {
        uint8_t b = (uint8_t)UART_RHR;
        uint16_t next = (uint16_t)((rx_head + 1u) % RING);
        if (next != rx_tail) { /* full: the byte is lost, as on an overrun */
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
    if (sr & UART_SR_OVRE) UART_CR = UART_CR_RSTSTA;
    if (sr & UART_SR_TXRDY) {
        if (tx_tail != tx_head) {
            UART_THR = tx_ring[tx_tail];
            tx_tail = (uint16_t)((tx_tail + 1u) % RING);
        } else {
            UART_IDR = UART_IDR_TXRDY;
        }
    }
}

int UartSerial::available(void) { return (int)((rx_head + RING - rx_tail) % RING); }

int UartSerial::read(void)
{
    if (rx_tail == rx_head) return -1;
    uint8_t b = rx_ring[rx_tail];
    rx_tail = (uint16_t)((rx_tail + 1u) % RING);
    return b;
}

size_t UartSerial::write(const uint8_t *bytes, size_t n)
{
    size_t sent = 0;
    for (; sent < n; ++sent) {
        uint16_t next = (uint16_t)((tx_head + 1u) % RING);
        if (next == tx_tail) break;
        tx_ring[tx_head] = bytes[sent];
        tx_head = next;
    }
    UART_IER = UART_IER_TXRDY; /* the interrupt drains the ring */
    return sent;
}

/* ------------------------------------------------------------------ reset and the vector table */

void Reset_Handler(void)
{
    for (uint32_t *src = __data_load, *dst = __data_start; dst < __data_end;) *dst++ = *src++;
    for (uint32_t *dst = __bss_start; dst < __bss_end;) *dst++ = 0u;
    clocks_init();
    time_init();
    __libc_init_array(); /* C++ constructors of the sketch's and this layer's statics */
    watchdogSetup();
    setup();
    for (;;) loop();
}

void Default_Handler(void)
{
    for (;;) { /* a fault or an unexpected interrupt: the watchdog, if enabled, resets the board */
    }
}

typedef void (*vector_t)(void);

/* ARMv7-M: the initial stack pointer, the exceptions 1-15, then the SAM3X8E's peripheral interrupts 0-44
 * (one per peripheral ID, datasheet 9.1). */
__attribute__((section(".vectors"), used)) static const vector_t vectors[16 + 45] = {
    (vector_t)(uintptr_t)__stack_top, Reset_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, /* NMI .. UsageFault */
    0, 0, 0, 0,
    Default_Handler, Default_Handler, 0, Default_Handler, /* SVCall, DebugMonitor, -, PendSV */
    SysTick_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, /* 0-5 */
    Default_Handler, Default_Handler,                                                                     /* 6-7 */
    UART_Handler,                                                                                         /* 8 */
};
