/* What the two HIL programs share (firmware/host/hil.c on the host, firmware/m3/hil_m3.c on the emulated
 * Cortex-M3): the simulated rig's model options, and the IMU sample the core reads each tick. */
#ifndef QT_HIL_RIG_H
#define QT_HIL_RIG_H

#include <stdint.h>

#include "../core/qt_imu.h"
#include "plant.h"

/* One model option (--pitch B0,A1,A0, --roll B0,A1,A0, --yaw B0,A0, --arm R, --arm-angle RAD, --hover PWM,
 * --thrust K,TAU, --torque K,TAU) with its value into m: 1 if it was one and its value parsed, else 0. */
int hil_model_option(plant_models_t *m, const char *option, const char *value);

/* The MPU-6050 calibration the rig's sketch uses (firmware/quadtune_due/rig_config.h), gravity the plant's. */
void hil_imu_cal(const plant_params_t *p, qt_imu_cal_t *cal);

/* The IMU sample at now_us of the plant in state x: its accelerometer and gyro, with seeded white noise
 * (0.026 m/s^2, 0.0006 rad/s) unless noise is 0, through the MPU-6050 bytes and the core's scaling. */
void hil_imu_sample(const double x[PLANT_NX], const plant_params_t *p, plant_rng_t *rng, int noise,
                    const qt_imu_cal_t *cal, uint32_t now_us, qt_sample_t *sample);

#endif
