/* IMU scaling and the rig's attitude estimate (paper Eq. 1-2, on Euler rates). */
#include "qt_imu.h"

#include <math.h>

#define QT_PI 3.14159265f
#define QT_DEG 0.0174532925f

static int16_t be16(const uint8_t *p) { return (int16_t)(uint16_t)((p[0] << 8) | p[1]); }

void qt_mpu6050_scale(const uint8_t raw[14], const qt_imu_cal_t *cal, uint32_t t_us, qt_sample_t *out)
{
    float accel[3], gyro[3];
    for (int i = 0; i < 3; ++i) {
        accel[i] = (float)be16(raw + 2 * i) * (cal->gravity / cal->accel_lsb_per_g);
        gyro[i] = (float)(be16(raw + 8 + 2 * i) - cal->gyro_offset[i]) * (QT_DEG / cal->gyro_lsb_per_dps);
    }
    out->t_us = t_us;
    for (int i = 0; i < 3; ++i) {
        out->accel[i] = (float)cal->sign[i] * accel[cal->axis[i]];
        out->gyro[i] = (float)cal->sign[i] * gyro[cal->axis[i]];
    }
}

static void put_be16(uint8_t *p, float v)
{
    float r = v < 0.0f ? v - 0.5f : v + 0.5f;
    int32_t n = r > 32767.0f ? 32767 : (r < -32768.0f ? -32768 : (int32_t)r);
    p[0] = (uint8_t)((uint16_t)n >> 8);
    p[1] = (uint8_t)((uint16_t)n & 0xFFu);
}

void qt_mpu6050_unscale(const qt_sample_t *s, const qt_imu_cal_t *cal, uint8_t raw[14])
{
    float accel[3] = {0.0f, 0.0f, 0.0f}, gyro[3] = {0.0f, 0.0f, 0.0f};
    for (int i = 0; i < 3; ++i) {
        accel[cal->axis[i]] = (float)cal->sign[i] * s->accel[i];
        gyro[cal->axis[i]] = (float)cal->sign[i] * s->gyro[i];
    }
    for (int i = 0; i < 3; ++i) {
        put_be16(raw + 2 * i, accel[i] * (cal->accel_lsb_per_g / cal->gravity));
        put_be16(raw + 8 + 2 * i, gyro[i] * (cal->gyro_lsb_per_dps / QT_DEG) + (float)cal->gyro_offset[i]);
    }
    raw[6] = raw[7] = 0; /* temperature: unused */
}

void qt_attitude_reset(qt_attitude_t *a)
{
    a->roll = a->pitch = a->yaw = 0.0f;
    a->last_us = 0;
    a->started = 0;
}

static float wrap_pi(float angle)
{
    while (angle > QT_PI) angle -= 2.0f * QT_PI;
    while (angle <= -QT_PI) angle += 2.0f * QT_PI;
    return angle;
}

void qt_attitude_update(qt_attitude_t *a, const qt_sample_t *s, float time_constant)
{
    const float *f = s->accel;
    float roll_a = atan2f(-f[1], -f[2]);
    float pitch_a = atan2f(f[0], sqrtf(f[1] * f[1] + f[2] * f[2]));
    if (!a->started) {
        a->roll = roll_a;
        a->pitch = pitch_a;
        a->yaw = 0.0f;
        a->started = 1;
    } else {
        /* the rig's own timestamps, clamped as the PC clamps them: 0.5 to 5 sample periods of 10 ms */
        float dt = (float)(uint32_t)(s->t_us - a->last_us) * 1e-6f;
        dt = dt < 0.005f ? 0.005f : (dt > 0.05f ? 0.05f : dt);
        /* body rates (p, q, r) -> Euler rates at the last estimate, as runtime/estimator.py
         * euler_rates: the gyro's q is not the pitch rate once the body is tilted and turning */
        float sin_r = sinf(a->roll), cos_r = cosf(a->roll);
        float lateral = s->gyro[1] * sin_r + s->gyro[2] * cos_r;
        float roll_rate = s->gyro[0] + lateral * tanf(a->pitch);
        float pitch_rate = s->gyro[1] * cos_r - s->gyro[2] * sin_r;
        float w = time_constant / (time_constant + dt); /* Eq. 2 */
        a->roll = w * (a->roll + roll_rate * dt) + (1.0f - w) * roll_a; /* Eq. 1 */
        a->pitch = w * (a->pitch + pitch_rate * dt) + (1.0f - w) * pitch_a;
        a->yaw = wrap_pi(a->yaw + s->gyro[2] * dt);
    }
    a->last_us = s->t_us;
}
