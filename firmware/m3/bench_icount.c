/* Instructions per tick of firmware/tests/bench_tick.c on the Cortex-M3, counted under QEMU -icount shift=0:
 * the virtual clock advances 1 ns per executed instruction, and SysTick, on the processor clock (mps2-an385:
 * 25 MHz), counts down once every 40 ns of it, so 40 instructions per count. The marks read SysTick before
 * and after each tick; the mean over all ticks is then exact to 40/N instructions. The same marks around a
 * block of exactly 1000 NOPs measure the method itself (printed as "calibration"), and around nothing, its
 * own cost, which is subtracted. ARMv7-M SysTick: SYST_CSR 0xE000E010, SYST_RVR 0xE000E014, SYST_CVR
 * 0xE000E018 (ARMv7-M Architecture Reference Manual, B3.3). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_CLKSOURCE (1u << 2) /* the processor clock */
#define INSTRUCTIONS_PER_COUNT 40u   /* 25 MHz: 40 ns per count, 1 ns per instruction */
#define REPEATS 400
#ifndef QT_CAL_NOPS
#define QT_CAL_NOPS 1000
#endif
#define QT_STR_(x) #x
#define QT_STR(x) QT_STR_(x)

void qt_bench_begin(void);
void qt_bench_end(void);

static uint32_t mark;
static uint64_t total_counts;
static uint32_t ticks, min_counts = UINT32_MAX, max_counts;
static uint64_t overhead_x10; /* tenths of an instruction: an empty begin/end pair */

static inline uint32_t now(void) { return SYST_CVR; }
static inline uint32_t elapsed(uint32_t from, uint32_t to) { return (from - to) & 0xFFFFFFu; } /* counts down */

static __attribute__((noinline)) uint32_t empty(void)
{
    uint32_t t0 = now();
    return elapsed(t0, now());
}

static __attribute__((noinline)) uint32_t nops(void)
{
    uint32_t t0 = now();
    __asm__ volatile(".rept " QT_STR(QT_CAL_NOPS) "\n\tnop\n\t.endr");
    return elapsed(t0, now());
}

static void report(void)
{
    unsigned long per_tick_x10 = (unsigned long)(total_counts * INSTRUCTIONS_PER_COUNT * 10u / ticks - overhead_x10);
    printf("icount: %lu ticks, %lu.%lu instructions per tick (mean; single ticks %lu to %lu, +-%u each)\n",
           (unsigned long)ticks, per_tick_x10 / 10u, per_tick_x10 % 10u, (unsigned long)(min_counts * INSTRUCTIONS_PER_COUNT),
           (unsigned long)(max_counts * INSTRUCTIONS_PER_COUNT), INSTRUCTIONS_PER_COUNT);
}

static void start(void)
{
    uint64_t e = 0, n = 0;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_CLKSOURCE; /* no interrupt: nothing runs between the marks but the tick */
    for (int i = 0; i < REPEATS; ++i) {
        e += empty();
        n += nops();
    }
    overhead_x10 = e * INSTRUCTIONS_PER_COUNT * 10u / REPEATS;
    unsigned long nops_x10 = (unsigned long)(n * INSTRUCTIONS_PER_COUNT * 10u / REPEATS - overhead_x10);
    printf("calibration: 1000 nops measure %lu.%lu instructions (the marks' own %lu.%lu subtracted)\n",
           nops_x10 / 10u, nops_x10 % 10u, (unsigned long)(overhead_x10 / 10u), (unsigned long)(overhead_x10 % 10u));
    atexit(report);
}

void qt_bench_begin(void)
{
    if (!ticks && !total_counts && !max_counts) start();
    mark = now();
}

void qt_bench_end(void)
{
    uint32_t c = elapsed(mark, now());
    total_counts += c;
    ++ticks;
    if (c < min_counts) min_counts = c;
    if (c > max_counts) max_counts = c;
}
