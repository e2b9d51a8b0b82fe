/* What the two HIL programs share: see hil_rig.h. */
#include "hil_rig.h"

#include <stdlib.h>
#include <string.h>

static int parse_list(const char *text, double *out, int n)
{
    char *end;
    for (int i = 0; i < n; ++i) {
        out[i] = strtod(text, &end);
        if (end == text || (i < n - 1 && *end != ',') || (i == n - 1 && *end != '\0')) return 0;
        text = end + 1;
    }
    return 1;
}

int hil_model_option(plant_models_t *m, const char *option, const char *value)
{
    double pair[2];
    if (!strcmp(option, "--pitch")) return parse_list(value, m->pitch, 3);
    if (!strcmp(option, "--roll")) return parse_list(value, m->roll, 3);
    if (!strcmp(option, "--yaw")) return parse_list(value, m->yaw, 2);
    if (!strcmp(option, "--arm")) { m->arm = atof(value); return 1; }
    if (!strcmp(option, "--arm-angle")) { m->alpha = atof(value); return 1; }
    if (!strcmp(option, "--hover")) { m->hover = atof(value); return 1; }
    if (!strcmp(option, "--thrust") && parse_list(value, pair, 2)) { m->kf = pair[0]; m->tauf = pair[1]; return 1; }
    if (!strcmp(option, "--torque") && parse_list(value, pair, 2)) { m->kq = pair[0]; m->tauq = pair[1]; return 1; }
    return 0;
}

void hil_imu_cal(const plant_params_t *p, qt_imu_cal_t *cal)
{
    const qt_imu_cal_t rig = {{0, 1, 2}, {1, -1, -1}, 8192.0f, 16.4f, {0, 0, 0}, (float)p->g}; /* as rig_config.h */
    *cal = rig;
}

void hil_imu_sample(const double x[PLANT_NX], const plant_params_t *p, plant_rng_t *rng, int noise,
                    const qt_imu_cal_t *cal, uint32_t now_us, qt_sample_t *sample)
{
    double accel[3], gyro[3];
    qt_sample_t truth;
    uint8_t raw[14];
    plant_imu(x, p, accel, gyro);
    truth.t_us = now_us;
    for (int i = 0; i < 3; ++i) {
        truth.accel[i] = (float)(accel[i] + (noise ? 0.026 * plant_normal(rng) : 0.0));
        truth.gyro[i] = (float)(gyro[i] + (noise ? 0.0006 * plant_normal(rng) : 0.0));
    }
    qt_mpu6050_unscale(&truth, cal, raw); /* the bytes the MPU-6050 would send */
    qt_mpu6050_scale(raw, cal, now_us, sample);
}
