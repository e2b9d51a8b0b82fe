/* One worst-case tick of the core, repeated (docs/benchmarks.md): a MOTORS and a HEARTBEAT received
 * (36 bytes through the receiver and its CRC), then a tick that updates the attitude, latches the
 * command and sends SENSOR with attitude (48 bytes), the heartbeat echo and a STATUS. */
#include <stdio.h>
#include <stdlib.h>

#include "../core/qt_rig.h"

/* Marks around each tick: no-ops on the host; the Cortex-M3 build (firmware/m3/bench_icount.c, QT_BENCH_MARKS)
 * counts the instructions between them under QEMU -icount. */
#ifdef QT_BENCH_MARKS
void qt_bench_begin(void);
void qt_bench_end(void);
#else
static void qt_bench_begin(void) {}
static void qt_bench_end(void) {}
#endif

static void sink(void *ctx, const uint8_t *bytes, size_t n) { (void)ctx; (void)bytes; (void)n; }

int main(int argc, char **argv)
{
    int ticks = argc > 1 ? atoi(argv[1]) : 1000;
    qt_config_t cfg;
    qt_rig_t rig;
    uint8_t motors[24], heartbeat[12], p[16], arm[8];
    qt_config_default(&cfg);
    cfg.status_period_us = 0; /* a STATUS on every tick: the worst case */
    qt_rig_init(&rig, &cfg, sink, NULL, 0);
    qt_rig_receive(&rig, arm, qt_encode(QT_ARM, 0, NULL, 0, arm), 0);
    for (int i = 0; i < 4; ++i) qt_put_f32(p + 4 * i, 90.0f + (float)i);
    for (int k = 1; k <= ticks; ++k) {
        uint32_t t = (uint32_t)k * 10000u;
        qt_sample_t s = {t, {0.1f, -0.2f, -9.8f}, {0.01f, -0.02f, 0.03f}};
        qt_bench_begin();
        qt_rig_receive(&rig, motors, qt_encode(QT_MOTORS, (uint16_t)k, p, 16, motors), t - 5000u);
        qt_rig_receive(&rig, heartbeat, qt_encode(QT_HEARTBEAT, (uint16_t)k, p, 4, heartbeat), t - 4000u);
        qt_rig_tick(&rig, &s, t);
        qt_bench_end();
    }
    printf("%d ticks, state %u\n", ticks, rig.state);
    return 0;
}
