/* The rig's state machine, watchdog and envelope (docs/protocol.md §4, §7). */
#include "qt_rig.h"

#include <string.h>

#define QT_PWM_MAX 180.0f

void qt_config_default(qt_config_t *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->sample_period_us = 10000u;
    cfg->watchdog_us = 50000u;
    cfg->idle_hold_us = 500000u;
    cfg->status_period_us = 100000u;
    cfg->idle_pwm = 10.0f;
    cfg->envelope_rad = 0.785398f;
    cfg->time_constant = 0.5f;
    cfg->imu_fail_limit = 3u;
    cfg->send_attitude = 1u;
    memcpy(cfg->name, "quadtune", 8);
}

static void send(qt_rig_t *rig, uint8_t type, const uint8_t *payload, uint8_t len)
{
    uint8_t frame[QT_MAX_FRAME];
    size_t n = qt_encode(type, rig->tx_seq++, payload, len, frame);
    if (rig->write) {
        rig->write(rig->write_ctx, frame, n);
    }
}

static void send_status(qt_rig_t *rig)
{
    uint8_t p[QT_STATUS_LEN];
    p[0] = rig->state;
    p[1] = rig->fault;
    qt_put_u16(p + 2, rig->rx.crc_errors);
    send(rig, QT_STATUS, p, sizeof p);
    rig->last_status_us = rig->now_us;
}

static uint16_t ms(uint32_t us) { return (uint16_t)(us / 1000u); }

static void send_hello(qt_rig_t *rig)
{
    uint8_t p[QT_HELLO_LEN];
    memset(p, 0, sizeof p);
    p[0] = QT_PROTOCOL_VERSION;
    p[1] = rig->state;
    p[2] = rig->fault;
    p[3] = rig->cfg.send_attitude ? 1u : 0u;
    qt_put_u16(p + 4, (uint16_t)rig->cfg.sample_period_us);
    qt_put_u16(p + 6, ms(rig->cfg.watchdog_us));
    qt_put_u16(p + 8, ms(rig->cfg.idle_hold_us));
    qt_put_u16(p + 10, ms(rig->cfg.status_period_us));
    qt_put_f32(p + 12, rig->cfg.idle_pwm);
    memcpy(p + 16, rig->cfg.name, sizeof rig->cfg.name);
    send(rig, QT_HELLO, p, sizeof p);
}

static void outputs_off(qt_rig_t *rig)
{
    for (int i = 0; i < 4; ++i) {
        rig->output[i] = 0.0f;
        rig->command[i] = 0.0f;
    }
    rig->has_command = 0;
}

static void trip(qt_rig_t *rig, uint8_t fault)
{
    rig->state = QT_FAILSAFE;
    rig->fault = fault;
    rig->tripped_us = rig->now_us;
    for (int i = 0; i < 4; ++i) {
        if (rig->output[i] > rig->cfg.idle_pwm) {
            rig->output[i] = rig->cfg.idle_pwm; /* min(current output, idle) at once */
        }
    }
    rig->has_command = 0;
    send_status(rig);
}

/* Neither NaN nor infinite: an exponent field below all ones (IEEE-754 binary32). A test of the bits, not float
 * arithmetic: on the Due's Cortex-M3 (no FPU) a float compare or subtract is a library call of 20-60 instructions. */
static int is_finite(float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return (bits & 0x7F800000u) != 0x7F800000u;
}

static float clamp_pwm(float v) { return v < 0.0f ? 0.0f : (v > QT_PWM_MAX ? QT_PWM_MAX : v); }

static void on_motors(qt_rig_t *rig, const uint8_t *payload)
{
    float m[4];
    if (rig->state != QT_ARMED) {
        return; /* ignored, never stored for later, NaN or not */
    }
    rig->last_feed_us = rig->now_us;
    for (int i = 0; i < 4; ++i) {
        m[i] = qt_get_f32(payload + 4 * i);
        if (!is_finite(m[i])) {
            trip(rig, QT_FAULT_BAD_COMMAND);
            return;
        }
    }
    for (int i = 0; i < 4; ++i) {
        rig->command[i] = clamp_pwm(m[i]);
    }
    rig->has_command = 1;
}

static void on_frame(void *ctx, const qt_frame_t *f)
{
    qt_rig_t *rig = (qt_rig_t *)ctx;
    if (!qt_length_ok(f->type, f->length)) {
        return; /* reserved type or a length wrong for the type: ignored (§4) */
    }
    switch (f->type) {
    case QT_ARM:
        if (rig->state == QT_DISARMED) {
            rig->state = QT_ARMED;
            rig->fault = QT_FAULT_NONE;
            outputs_off(rig);
            rig->last_feed_us = rig->now_us;
        }
        send_status(rig);
        break;
    case QT_DISARM:
        outputs_off(rig);
        rig->state = QT_DISARMED;
        rig->fault = QT_FAULT_NONE;
        send_status(rig);
        break;
    case QT_MOTORS:
        on_motors(rig, f->payload);
        break;
    case QT_HEARTBEAT:
        rig->last_feed_us = rig->now_us;
        send(rig, QT_HEARTBEAT, f->payload, QT_HEARTBEAT_LEN);
        break;
    case QT_HELLO:
        if (f->length == 0) {
            send_hello(rig);
        }
        break;
    default:
        break; /* SENSOR, STATUS: the PC never sends them */
    }
}

void qt_rig_init(qt_rig_t *rig, const qt_config_t *cfg, qt_write_fn write, void *write_ctx, uint32_t now_us)
{
    memset(rig, 0, sizeof *rig);
    rig->cfg = *cfg;
    rig->write = write;
    rig->write_ctx = write_ctx;
    qt_rx_init(&rig->rx, on_frame, rig);
    qt_attitude_reset(&rig->attitude);
    rig->now_us = now_us;
    rig->state = QT_DISARMED;
    rig->fault = QT_FAULT_BOOT;
    send_status(rig);
    send_hello(rig);
}

void qt_rig_receive(qt_rig_t *rig, const uint8_t *bytes, size_t n, uint32_t now_us)
{
    rig->now_us = now_us;
    for (size_t i = 0; i < n; ++i) {
        qt_rx_byte(&rig->rx, bytes[i]);
    }
}

static void send_sensor(qt_rig_t *rig, const qt_sample_t *s)
{
    uint8_t p[QT_SENSOR_FULL_LEN];
    qt_put_u32(p, s->t_us);
    for (int i = 0; i < 3; ++i) {
        qt_put_f32(p + 4 + 4 * i, s->accel[i]);
        qt_put_f32(p + 16 + 4 * i, s->gyro[i]);
    }
    qt_put_f32(p + 28, rig->attitude.roll);
    qt_put_f32(p + 32, rig->attitude.pitch);
    qt_put_f32(p + 36, rig->attitude.yaw);
    send(rig, QT_SENSOR, p, rig->cfg.send_attitude ? QT_SENSOR_FULL_LEN : QT_SENSOR_RAW_LEN);
}

/* Microseconds from `then` to `now` modulo 2^32; a `then` after `now` (a caller's clocks disagreeing by a
 * little) counts as 0, never as 71 minutes. */
static uint32_t since(uint32_t now, uint32_t then)
{
    uint32_t d = now - then;
    return d > 0x80000000u ? 0u : d;
}

static float fabs_(float v) { return v < 0.0f ? -v : v; }

void qt_rig_tick(qt_rig_t *rig, const qt_sample_t *sample, uint32_t now_us)
{
    rig->now_us = now_us;
    ++rig->ticks;
    if (sample) {
        rig->imu_failures = 0;
        qt_attitude_update(&rig->attitude, sample, rig->cfg.time_constant);
    } else if (rig->imu_failures < 255u) {
        ++rig->imu_failures;
    }
    if (rig->imu_failures >= rig->cfg.imu_fail_limit && rig->state != QT_FAILSAFE) {
        trip(rig, QT_FAULT_IMU); /* in any state: a rig without an IMU must not be armed */
    }
    if (rig->state == QT_ARMED && since(now_us, rig->last_feed_us) > rig->cfg.watchdog_us) {
        trip(rig, QT_FAULT_WATCHDOG);
    }
    if (rig->state == QT_ARMED && rig->attitude.started &&
        (fabs_(rig->attitude.roll) > rig->cfg.envelope_rad || fabs_(rig->attitude.pitch) > rig->cfg.envelope_rad)) {
        trip(rig, QT_FAULT_ENVELOPE);
    }
    if (rig->state == QT_ARMED && rig->has_command) {
        memcpy(rig->output, rig->command, sizeof rig->output); /* MOTORS act from the sample after receipt */
    }
    if (rig->state == QT_FAILSAFE && since(now_us, rig->tripped_us) >= rig->cfg.idle_hold_us) {
        for (int i = 0; i < 4; ++i) {
            rig->output[i] = 0.0f;
        }
    }
    if (rig->state == QT_DISARMED) {
        outputs_off(rig);
    }
    if (sample) {
        send_sensor(rig, sample);
    }
    if (since(now_us, rig->last_status_us) >= rig->cfg.status_period_us) {
        send_status(rig);
    }
}

uint16_t qt_pwm_to_us(float pwm, uint16_t min_us, uint16_t max_us)
{
    float p = is_finite(pwm) ? clamp_pwm(pwm) : 0.0f;
    return (uint16_t)((float)min_us + p * (float)(max_us - min_us) / QT_PWM_MAX + 0.5f);
}
