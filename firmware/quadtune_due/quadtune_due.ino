/* quadtune rig firmware for the Arduino Due: docs/protocol.md version 2 over the native USB port.
 *
 * A thin shell around the portable core in firmware/core (copied next to this sketch by
 * `make firmware-sketch`, or see firmware/README.md): this file only touches hardware. Every 10 ms it
 * reads the MPU-6050, ticks the core (which latches the latest MOTORS, runs the watchdog and the
 * envelope, and sends SENSOR and STATUS), and drives the four ESCs from the core's outputs; between
 * ticks it hands every received byte to the core. Pins and calibration: rig_config.h. */
#include <Servo.h>
#include <Wire.h>

#include "rig_config.h"
extern "C" {
#include "qt_imu.h"
#include "qt_protocol.h"
#include "qt_rig.h"
}

static qt_rig_t rig;
static qt_imu_cal_t cal = {RIG_IMU_AXES, RIG_IMU_SIGNS, RIG_ACCEL_LSB_PER_G, RIG_GYRO_LSB_PER_DPS, RIG_GYRO_OFFSETS, RIG_GRAVITY};
static Servo esc[4];
static const uint8_t esc_pins[4] = {RIG_ESC_PIN_1, RIG_ESC_PIN_2, RIG_ESC_PIN_3, RIG_ESC_PIN_4};
static uint32_t next_tick;

/* The Arduino SAM core calls this before setup(); its default disables the watchdog for good. */
void watchdogSetup(void) { watchdogEnable(RIG_HW_WATCHDOG_MS); }

static void usb_write(void *ctx, const uint8_t *bytes, size_t n)
{
    (void)ctx;
    if (SerialUSB) { /* nobody has the port open (no DTR): drop, never block the loop */
        SerialUSB.write(bytes, n);
    }
}

static void imu_write(uint8_t reg, uint8_t value)
{
    Wire.beginTransmission(RIG_IMU_ADDRESS);
    Wire.write(reg);
    Wire.write(value);
    Wire.endTransmission();
}

static void imu_begin(void)
{
    Wire.begin();
    Wire.setClock(RIG_I2C_CLOCK);
    imu_write(0x6B, 0x01); /* PWR_MGMT_1: awake, PLL on the gyro x clock */
    imu_write(0x19, 0x00); /* SMPLRT_DIV: 1 kHz internal rate */
    imu_write(0x1A, 0x03); /* CONFIG: DLPF 44 Hz */
    imu_write(0x1B, 0x18); /* GYRO_CONFIG: +-2000 deg/s */
    imu_write(0x1C, 0x08); /* ACCEL_CONFIG: +-4 g */
}

/* 14 bytes from ACCEL_XOUT_H; false if the sensor did not deliver them. */
static bool imu_read(uint8_t raw[14])
{
    Wire.beginTransmission(RIG_IMU_ADDRESS);
    Wire.write(0x3B);
    if (Wire.endTransmission(false) != 0) return false;
    if (Wire.requestFrom(RIG_IMU_ADDRESS, 14) != 14) return false;
    for (int i = 0; i < 14; ++i) raw[i] = (uint8_t)Wire.read();
    return true;
}

static void drive_escs(void)
{
    for (int i = 0; i < 4; ++i) esc[i].writeMicroseconds(qt_pwm_to_us(rig.output[i], RIG_ESC_MIN_US, RIG_ESC_MAX_US));
}

/* DISARMED: a slow blink (1 Hz); ARMED: on; FAILSAFE: a fast blink (5 Hz). */
static void led(uint32_t now)
{
    uint32_t ms = now / 1000u;
    bool on = rig.state == QT_ARMED || (rig.state == QT_DISARMED ? (ms % 1000u) < 500u : (ms % 200u) < 100u);
    digitalWrite(RIG_LED_PIN, on ? HIGH : LOW);
}

void setup(void)
{
    pinMode(RIG_LED_PIN, OUTPUT);
    for (int i = 0; i < 4; ++i) {
        esc[i].attach(esc_pins[i], RIG_ESC_MIN_US, RIG_ESC_MAX_US);
        esc[i].writeMicroseconds(RIG_ESC_MIN_US); /* off from the first pulse */
    }
    SerialUSB.begin(115200); /* USB speed whatever the number says */
    imu_begin();
    qt_config_t cfg;
    qt_config_default(&cfg);
    cfg.idle_pwm = RIG_IDLE_PWM;
    cfg.watchdog_us = RIG_WATCHDOG_US;
    cfg.idle_hold_us = RIG_IDLE_HOLD_US;
    memset(cfg.name, 0, sizeof cfg.name);
    strncpy(cfg.name, RIG_NAME, sizeof cfg.name);
    next_tick = micros();
    qt_rig_init(&rig, &cfg, usb_write, NULL, next_tick);
}

void loop(void)
{
    uint8_t buf[64];
    int n = 0;
    while (SerialUSB.available() && n < (int)sizeof buf) buf[n++] = (uint8_t)SerialUSB.read();
    if (n) {
        qt_rig_receive(&rig, buf, (size_t)n, micros());
        drive_escs(); /* DISARM and faults act at once */
    }
    uint32_t now = micros();
    if ((int32_t)(now - next_tick) >= 0) {
        next_tick += rig.cfg.sample_period_us;
        if ((int32_t)(now - next_tick) > 0) next_tick = now + rig.cfg.sample_period_us; /* late: no burst of ticks */
        uint8_t raw[14];
        qt_sample_t sample;
        bool ok = imu_read(raw);
        uint32_t t = micros();
        if (ok) qt_mpu6050_scale(raw, &cal, t, &sample);
        qt_rig_tick(&rig, ok ? &sample : NULL, t);
        drive_escs();
    }
    led(now);
    watchdogReset();
}
