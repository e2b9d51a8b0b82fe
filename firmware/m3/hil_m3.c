/* Hardware in the loop on the emulated Cortex-M3: the firmware's core (firmware/core) and the simulated rig
 * (firmware/host/plant.c) in one image for QEMU's mps2-an385, the link on UART0 (QEMU: -serial pty), which
 * `tune deploy --port` opens as it would the Due's port. The Cortex-M3 counterpart of firmware/host/hil.c, for
 * tests/firmware/test_hil_m3.py:
 *
 *   hil_m3 [--seed N] [--no-noise] [--watchdog-ms MS] [--pitch B0,A1,A0] [--roll B0,A1,A0] [--yaw B0,A0]
 *          [--arm R] [--arm-angle RAD] [--thrust K,TAU] [--torque K,TAU] [--hover PWM]
 *
 * (arguments by semihosting). Every 10 ms of SysTick time the plant advances with the outputs held since the last
 * tick, the IMU is read through the MPU-6050 byte format and the core's scaling, and the core ticks; bytes from
 * the PC arrive by the UART's receive interrupt and are handed to the core in the main loop, which sleeps (WFI)
 * between interrupts so that QEMU idles instead of spinning. Transmission never waits: with the port's buffer
 * full (nobody reading), the rest of a frame is dropped, as on a line. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "../core/qt_rig.h"
#include "../host/hil_rig.h"
#include "../host/plant.h"

/* ARM CMSDK APB UART (Cortex-M System Design Kit TRM, 4.2), UART0 of mps2-an385 at 0x40004000, its receive
 * interrupt IRQ 0 (AN385 application note, interrupt map). */
#define UART0_DATA (*(volatile uint32_t *)0x40004000u)
#define UART0_STATE (*(volatile uint32_t *)0x40004004u)
#define UART0_CTRL (*(volatile uint32_t *)0x40004008u)
#define UART0_INTCLEAR (*(volatile uint32_t *)0x4000400Cu)
#define UART0_BAUDDIV (*(volatile uint32_t *)0x40004010u)
#define UART_STATE_TXFULL (1u << 0)
#define UART_STATE_RXFULL (1u << 1)
#define UART_CTRL_TXEN (1u << 0)
#define UART_CTRL_RXEN (1u << 1)
#define UART_CTRL_RXINTEN (1u << 3)
#define UART_INT_RX (1u << 1)
/* ARMv7-M SysTick (B3.3) and NVIC (B3.4) */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define CPU_HZ 25000000u /* mps2-an385's SYSCLK */
#define COUNTS_PER_MS (CPU_HZ / 1000u)

#define RING 512u
static volatile uint8_t rx_ring[RING];
static volatile uint32_t rx_head, rx_tail;
static volatile uint32_t ms;

void SysTick_Handler(void);
void UART0_RX_Handler(void);
void SysTick_Handler(void) { ++ms; }

/* The interrupt is cleared before the holding register is emptied: a byte that lands after the last read raises
 * it again. (Cleared after, such a byte would sit in the register with no interrupt to fetch it, and the UART, full,
 * would take nothing more: the link dead one way.) */
void UART0_RX_Handler(void)
{
    UART0_INTCLEAR = UART_INT_RX;
    while (UART0_STATE & UART_STATE_RXFULL) {
        uint8_t b = (uint8_t)UART0_DATA;
        uint32_t next = (rx_head + 1u) % RING;
        if (next != rx_tail) {
            rx_ring[rx_head] = b;
            rx_head = next;
        }
    }
}

static uint32_t micros(void)
{
    uint32_t m, count;
    do {
        m = ms;
        count = SYST_CVR;
    } while (m != ms);
    return m * 1000u + (COUNTS_PER_MS - 1u - count) / (CPU_HZ / 1000000u);
}

static void uart_write(void *ctx, const uint8_t *bytes, size_t n)
{
    (void)ctx;
    for (size_t i = 0; i < n; ++i) {
        if (UART0_STATE & UART_STATE_TXFULL) return; /* the port's buffer is full: lost, never waited for */
        UART0_DATA = bytes[i];
    }
}

int main(int argc, char **argv)
{
    plant_models_t models;
    plant_params_t params;
    qt_config_t cfg;
    int noise = 1;
    unsigned long seed = 0;

    plant_models_paper(&models);
    qt_config_default(&cfg);
    memcpy(cfg.name, "quadtune-m3", 11);
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : "";
        if (!strcmp(a, "--no-noise")) { noise = 0; continue; }
        ++i;
        if (!strcmp(a, "--seed")) seed = strtoul(v, NULL, 10);
        else if (!strcmp(a, "--watchdog-ms")) cfg.watchdog_us = (uint32_t)(atof(v) * 1000.0);
        else if (hil_model_option(&models, a, v)) {}
        else return 2; /* an option it does not know: the run ends at once, visibly */
    }
    plant_params(&models, &params);

    UART0_BAUDDIV = 16u; /* the smallest divider the UART accepts; QEMU does not pace the pty by it */
    UART0_CTRL = UART_CTRL_TXEN | UART_CTRL_RXEN | UART_CTRL_RXINTEN;
    NVIC_ISER0 = 1u << 0;
    SYST_RVR = COUNTS_PER_MS - 1u;
    SYST_CVR = 0u;
    SYST_CSR = 0x7u; /* ENABLE, TICKINT, CLKSOURCE: the processor clock */

    qt_imu_cal_t cal;
    hil_imu_cal(&params, &cal);
    static qt_rig_t rig;
    plant_rng_t rng;
    double x[PLANT_NX];
    float applied[4] = {0, 0, 0, 0};
    plant_rng_seed(&rng, seed);
    plant_rest(&params, x);

    const uint32_t period = cfg.sample_period_us;
    uint32_t next_tick = micros(), last_tick = next_tick;
    qt_rig_init(&rig, &cfg, uart_write, NULL, next_tick);
    for (;;) {
        uint8_t buf[64];
        size_t n = 0;
        while (rx_tail != rx_head && n < sizeof buf) {
            buf[n++] = rx_ring[rx_tail];
            rx_tail = (rx_tail + 1u) % RING;
        }
        if (n) qt_rig_receive(&rig, buf, n, micros());
        uint32_t now = micros();
        if ((int32_t)(now - next_tick) >= 0) {
            next_tick += period;
            if ((int32_t)(now - next_tick) > 0) next_tick = now + period; /* late: no burst of ticks */
            /* the motors ran with the outputs held since the last tick */
            plant_advance(x, applied, &params, (double)(now - last_tick) * 1e-6);
            last_tick = now;
            qt_sample_t sample;
            hil_imu_sample(x, &params, &rng, noise, &cal, now, &sample);
            qt_rig_tick(&rig, &sample, now);
            memcpy(applied, rig.output, sizeof applied);
        }
        /* sleep until the next interrupt: SysTick every 1 ms, or a received byte (one that arrived since the
         * ring was drained waits for the next, at most 1 ms) */
        if (rx_tail == rx_head) __asm__ volatile("wfi" ::: "memory");
    }
}
