/* IMU scaling: an MPU-6050's 14 data bytes to SI specific force and body rates in FRD axes, and the
 * complementary filter of the paper's Eq. 1-2 (the rig's own attitude, for its envelope and SENSOR).
 * Portable C99. */
#ifndef QT_IMU_H
#define QT_IMU_H

#include <stdint.h>

/* One IMU sample in body FRD axes (protocol §4.1). */
typedef struct {
    uint32_t t_us;   /* rig clock when the IMU was read [us], wraps */
    float accel[3];  /* specific force [m/s^2]; level at rest (0, 0, -g) */
    float gyro[3];   /* body rates p, q, r [rad/s] (not Euler-angle rates) */
} qt_sample_t;

/* How the sensor sits on the rig and what its LSBs are worth. body[i] = sign[i] * sensor[axis[i]]. */
typedef struct {
    uint8_t axis[3];         /* sensor axis (0 x, 1 y, 2 z) that is body x, y, z */
    int8_t sign[3];          /* +1 or -1 */
    float accel_lsb_per_g;   /* 8192 at +-4 g (ACCEL_CONFIG 0x08) */
    float gyro_lsb_per_dps;  /* 16.4 at +-2000 deg/s (GYRO_CONFIG 0x18) */
    int16_t gyro_offset[3];  /* sensor-axis gyro zero, raw LSB, measured at rest */
    float gravity;           /* [m/s^2] */
} qt_imu_cal_t;

/* The registers 0x3B..0x48 as read (big-endian accel x y z, temperature, gyro x y z) -> sample. */
void qt_mpu6050_scale(const uint8_t raw[14], const qt_imu_cal_t *cal, uint32_t t_us, qt_sample_t *out);

/* The inverse, for the host plant: a sample in body axes -> the 14 bytes the sensor would send
 * (rounded and saturated to int16). */
void qt_mpu6050_unscale(const qt_sample_t *s, const qt_imu_cal_t *cal, uint8_t raw[14]);

/* Roll and pitch by the complementary filter (Eq. 1-2, weights as in runtime/estimator.py) on the
 * Euler rates of the body rates at the last estimate (runtime/estimator.py filter_step), and yaw
 * integrated from the body yaw rate r (docs/protocol.md 4.1): zero at the first sample, wrapped to
 * (-pi, pi]. */
typedef struct {
    float roll, pitch, yaw; /* [rad] */
    uint32_t last_us;
    uint8_t started;
} qt_attitude_t;

void qt_attitude_reset(qt_attitude_t *a);
void qt_attitude_update(qt_attitude_t *a, const qt_sample_t *s, float time_constant);

#endif
