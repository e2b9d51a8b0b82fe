/* Everything board-specific for the Arduino Due sketch in one place: pins, ESC calibration, IMU
 * mounting and calibration, protocol constants. Edit this file, not the sketch. */
#ifndef RIG_CONFIG_H
#define RIG_CONFIG_H

/* ESC signal pins (any Due PWM-capable pin; Servo drives them at 50 Hz) for motors 1..4:
 * 1 front right, 2 front left, 3 rear left, 4 rear right (paper Fig. 2, docs/protocol.md §4). */
#define RIG_ESC_PIN_1 6
#define RIG_ESC_PIN_2 7
#define RIG_ESC_PIN_3 8
#define RIG_ESC_PIN_4 9

/* ESC pulse widths [us] for command 0 (off) and 180 (full throttle): calibrate your ESCs to these. */
#define RIG_ESC_MIN_US 1000
#define RIG_ESC_MAX_US 2000

/* Status LED: the Due's "L" LED. */
#define RIG_LED_PIN 13

/* MPU-6050 on the Due's SDA/SCL (pins 20, 21), address 0x68 (AD0 low), 400 kHz. */
#define RIG_IMU_ADDRESS 0x68
#define RIG_I2C_CLOCK 400000

/* IMU mounting: which sensor axis is body x (forward), y (right), z (down), and its sign.
 * Default: the breakout flat, components up, its printed x arrow pointing forward (sensor FLU). */
#define RIG_IMU_AXES {0, 1, 2}
#define RIG_IMU_SIGNS {1, -1, -1}
/* +-4 g (8192 LSB/g), +-2000 deg/s (16.4 LSB/(deg/s)), 44 Hz low-pass (DLPF_CFG 3). */
#define RIG_ACCEL_LSB_PER_G 8192.0f
#define RIG_GYRO_LSB_PER_DPS 16.4f
/* Gyro zero [raw LSB, sensor axes], measured at rest: the average of a few seconds of readings. */
#define RIG_GYRO_OFFSETS {0, 0, 0}
#define RIG_GRAVITY 9.81f

/* Protocol constants (docs/protocol.md §7); the PC reads them from HELLO. */
#define RIG_NAME "quadtune-due"     /* at most 12 characters */
#define RIG_IDLE_PWM 10.0f           /* lowest command at which your motors still turn */
#define RIG_WATCHDOG_US 50000u
#define RIG_IDLE_HOLD_US 500000u

/* SAM3X hardware watchdog [ms]: resets the board if loop() stops running (a hung I2C bus, a bug). */
#define RIG_HW_WATCHDOG_MS 250

#endif
