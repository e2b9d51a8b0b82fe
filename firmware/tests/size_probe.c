/* The cross-compiled core linked alone (make firmware): one call of each entry point the sketch uses,
 * so the linker keeps what the Due's flash will hold and the size report is the core's. Not run. */
#include "../core/qt_rig.h"

static qt_rig_t rig;

static void sink(void *ctx, const uint8_t *bytes, size_t n) { (void)ctx; (void)bytes; (void)n; }

void qt_firmware_size_probe(void);
void qt_firmware_size_probe(void)
{
    qt_config_t cfg;
    qt_imu_cal_t cal = {{0, 1, 2}, {1, -1, -1}, 8192.0f, 16.4f, {0, 0, 0}, 9.81f};
    uint8_t raw[14] = {0}, byte = 0;
    qt_sample_t s;
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, sink, 0, 0);
    for (;;) {
        qt_rig_receive(&rig, &byte, 1, 0);
        qt_mpu6050_scale(raw, &cal, 0, &s);
        qt_rig_tick(&rig, &s, 0);
        byte = (uint8_t)qt_pwm_to_us(rig.output[0], 1000, 2000);
    }
}
