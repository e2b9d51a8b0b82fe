/* Unit tests of the portable core on the host: the wire format against firmware/vectors.json (the
 * file the Python tests read too), and the state machine, watchdog, IMU scaling and output mapping
 * against docs/protocol.md §4-§7. Usage: test_core path/to/vectors.json; exit 0 when all pass. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/qt_protocol.h"
#include "../core/qt_rig.h"
#include "json_min.h"

static int checks, failures;

#define CHECK(cond, ...)                                                        \
    do {                                                                        \
        ++checks;                                                               \
        if (!(cond)) {                                                          \
            ++failures;                                                         \
            fprintf(stderr, "%s:%d: FAILED %s: ", __FILE__, __LINE__, #cond);  \
            fprintf(stderr, __VA_ARGS__);                                       \
            fputc('\n', stderr);                                                \
        }                                                                       \
    } while (0)

/* ------------------------------------------------------------------ helpers */

static size_t unhex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = 0;
    unsigned v;
    while (*hex && n < cap) {
        if (*hex == ' ') { ++hex; continue; }
        if (sscanf(hex, "%2x", &v) != 1) break;
        out[n++] = (uint8_t)v;
        hex += 2;
    }
    return n;
}

static int type_of(const jnode *root, const char *name)
{
    const jnode *msgs = json_get(root, "messages");
    for (int i = 0; i < json_len(msgs); ++i) {
        const jnode *m = json_at(msgs, i);
        if (!strcmp(json_get(m, "name")->str, name)) return (int)json_get(m, "type")->num;
    }
    return -1;
}

static double num(const jnode *fields, const char *key) { return json_get(fields, key)->num; }

static void put_vec(uint8_t *p, const jnode *arr, int n)
{
    for (int i = 0; i < n; ++i) qt_put_f32(p + 4 * i, (float)json_at(arr, i)->num);
}

/* The payload of a vector, built from its fields by the core's field writers. */
static uint8_t build_payload(const char *message, const jnode *f, uint8_t *p)
{
    if (!strcmp(message, "SENSOR")) {
        qt_put_u32(p, (uint32_t)num(f, "timestamp_us"));
        put_vec(p + 4, json_get(f, "accel"), 3);
        put_vec(p + 16, json_get(f, "gyro"), 3);
        if (json_get(f, "attitude")) { put_vec(p + 28, json_get(f, "attitude"), 3); return 40; }
        return 28;
    }
    if (!strcmp(message, "MOTORS")) { put_vec(p, json_get(f, "commands"), 4); return 16; }
    if (!strcmp(message, "HEARTBEAT")) { qt_put_u32(p, (uint32_t)num(f, "counter")); return 4; }
    if (!strcmp(message, "STATUS")) {
        p[0] = (uint8_t)num(f, "state");
        p[1] = (uint8_t)num(f, "fault");
        qt_put_u16(p + 2, (uint16_t)num(f, "rx_crc_errors"));
        return 4;
    }
    if (!strcmp(message, "HELLO") && json_get(f, "version")) {
        memset(p, 0, QT_HELLO_LEN);
        p[0] = (uint8_t)num(f, "version");
        p[1] = (uint8_t)num(f, "state");
        p[2] = (uint8_t)num(f, "fault");
        p[3] = (uint8_t)num(f, "attitude");
        qt_put_u16(p + 4, (uint16_t)num(f, "sample_period_us"));
        qt_put_u16(p + 6, (uint16_t)num(f, "watchdog_ms"));
        qt_put_u16(p + 8, (uint16_t)num(f, "idle_hold_ms"));
        qt_put_u16(p + 10, (uint16_t)num(f, "status_period_ms"));
        qt_put_f32(p + 12, (float)num(f, "idle"));
        memcpy(p + 16, json_get(f, "name")->str, strlen(json_get(f, "name")->str));
        return QT_HELLO_LEN;
    }
    return 0; /* ARM, DISARM, the HELLO request */
}

/* Frames a receiver handed over, re-encoded, so they compare byte for byte with the vectors. */
typedef struct {
    uint8_t bytes[64][QT_MAX_FRAME];
    size_t size[64];
    uint8_t type[64];
    uint8_t payload[64][QT_MAX_PAYLOAD];
    int count, malformed;
} capture_t;

static void on_frame(void *ctx, const qt_frame_t *f)
{
    capture_t *c = ctx;
    if (!qt_length_ok(f->type, f->length)) { ++c->malformed; return; }
    if (c->count == 64) return;
    c->size[c->count] = qt_encode(f->type, f->seq, f->payload, f->length, c->bytes[c->count]);
    c->type[c->count] = f->type;
    memcpy(c->payload[c->count], f->payload, f->length);
    ++c->count;
}

static const jnode *vector(const jnode *root, const char *id)
{
    const jnode *v = json_get(root, "vectors");
    for (int i = 0; i < json_len(v); ++i)
        if (!strcmp(json_get(json_at(v, i), "id")->str, id)) return json_at(v, i);
    return NULL;
}

/* ------------------------------------------------------------------ wire format */

static void test_crc(const jnode *root)
{
    const jnode *crc = json_get(root, "crc");
    const char *input = json_get(crc, "check_input")->str;
    CHECK(qt_crc16((const uint8_t *)input, strlen(input)) == (uint16_t)json_get(crc, "check")->num, "check value");
}

static void test_message_table(const jnode *root)
{
    const jnode *msgs = json_get(root, "messages");
    int known[256] = {0};
    for (int i = 0; i < json_len(msgs); ++i) {
        const jnode *m = json_at(msgs, i), *lengths = json_get(m, "lengths");
        int type = (int)json_get(m, "type")->num, ok[256] = {0};
        known[type] = 1;
        for (int k = 0; k < json_len(lengths); ++k) ok[(int)json_at(lengths, k)->num] = 1;
        for (int len = 0; len <= 255; ++len)
            CHECK(qt_length_ok((uint8_t)type, (uint8_t)len) == ok[len], "%s length %d", json_get(m, "name")->str, len);
    }
    for (int type = 0; type < 256; ++type)
        if (!known[type]) CHECK(!qt_length_ok((uint8_t)type, 0) && !qt_length_ok((uint8_t)type, 4), "reserved type %d", type);
    CHECK((int)json_get(root, "protocol_version")->num == QT_PROTOCOL_VERSION, "version");
    CHECK((int)json_get(root, "max_payload")->num == QT_MAX_PAYLOAD, "max payload");
}

static void test_vectors(const jnode *root)
{
    const jnode *vectors = json_get(root, "vectors");
    CHECK(json_len(vectors) >= 10, "vectors present");
    for (int i = 0; i < json_len(vectors); ++i) {
        const jnode *v = json_at(vectors, i);
        const char *id = json_get(v, "id")->str, *message = json_get(v, "message")->str;
        uint8_t expected[QT_MAX_FRAME], payload[QT_MAX_PAYLOAD], frame[QT_MAX_FRAME];
        size_t n = unhex(json_get(v, "frame")->str, expected, sizeof expected);
        uint8_t len = build_payload(message, json_get(v, "fields"), payload);
        int type = type_of(root, message);
        size_t size = qt_encode((uint8_t)type, (uint16_t)json_get(v, "seq")->num, payload, len, frame);
        CHECK(size == n && !memcmp(frame, expected, n), "%s encodes to its bytes", id);
        capture_t *c = calloc(1, sizeof *c);
        qt_rx_t rx;
        qt_rx_init(&rx, on_frame, c);
        for (size_t k = 0; k < n; ++k) qt_rx_byte(&rx, expected[k]);
        CHECK(c->count == 1 && c->type[0] == type && !memcmp(c->payload[0], payload, len), "%s decodes to its fields", id);
        CHECK(rx.crc_errors == 0, "%s: no CRC error", id);
        free(c);
    }
}

static void test_streams(const jnode *root)
{
    const jnode *streams = json_get(root, "streams");
    for (int i = 0; i < json_len(streams); ++i) {
        const jnode *s = json_at(streams, i), *frames = json_get(s, "frames");
        const char *id = json_get(s, "id")->str;
        uint8_t bytes[512];
        size_t n = unhex(json_get(s, "bytes")->str, bytes, sizeof bytes);
        capture_t *c = calloc(1, sizeof *c);
        qt_rx_t rx;
        qt_rx_init(&rx, on_frame, c);
        for (size_t k = 0; k < n; ++k) qt_rx_byte(&rx, bytes[k]);
        CHECK(c->count == json_len(frames), "%s: %d frames, expected %d", id, c->count, json_len(frames));
        for (int k = 0; k < json_len(frames) && k < c->count; ++k) {
            uint8_t want[QT_MAX_FRAME];
            size_t w = unhex(json_get(vector(root, json_at(frames, k)->str), "frame")->str, want, sizeof want);
            CHECK(c->size[k] == w && !memcmp(c->bytes[k], want, w), "%s: frame %d is %s", id, k, json_at(frames, k)->str);
        }
        if (json_get(s, "crc_errors"))
            CHECK(rx.crc_errors == (uint16_t)json_get(s, "crc_errors")->num, "%s: %u CRC errors", id, rx.crc_errors);
        if (json_get(s, "malformed"))
            CHECK(c->malformed == (int)json_get(s, "malformed")->num, "%s: %d malformed", id, c->malformed);
        free(c);
    }
}

/* ------------------------------------------------------------------ the rig */

typedef struct {
    qt_rx_t rx;
    capture_t c;
} link_t;

static void link_write(void *ctx, const uint8_t *bytes, size_t n)
{
    link_t *l = ctx;
    for (size_t i = 0; i < n; ++i) qt_rx_byte(&l->rx, bytes[i]);
}

static link_t *new_link(void)
{
    link_t *l = calloc(1, sizeof *l);
    qt_rx_init(&l->rx, on_frame, &l->c);
    return l;
}

/* The last STATUS the rig sent: state * 256 + fault, or -1. */
static int last_status(const link_t *l)
{
    for (int k = l->c.count - 1; k >= 0; --k)
        if (l->c.type[k] == QT_STATUS) return l->c.payload[k][0] * 256 + l->c.payload[k][1];
    return -1;
}

static int count_type(const link_t *l, uint8_t type)
{
    int n = 0;
    for (int k = 0; k < l->c.count; ++k) n += l->c.type[k] == type;
    return n;
}

static void pc_send(qt_rig_t *rig, uint8_t type, const uint8_t *payload, uint8_t len, uint32_t now)
{
    static uint16_t seq;
    uint8_t frame[QT_MAX_FRAME];
    size_t n = qt_encode(type, seq++, payload, len, frame);
    qt_rig_receive(rig, frame, n, now);
}

static void motors(qt_rig_t *rig, float m1, float m2, float m3, float m4, uint32_t now)
{
    uint8_t p[16];
    qt_put_f32(p, m1); qt_put_f32(p + 4, m2); qt_put_f32(p + 8, m3); qt_put_f32(p + 12, m4);
    pc_send(rig, QT_MOTORS, p, 16, now);
}

static qt_sample_t level(uint32_t t)
{
    qt_sample_t s = {t, {0.0f, 0.0f, -9.81f}, {0.0f, 0.0f, 0.0f}};
    return s;
}

#define ST(state, fault) ((state) * 256 + (fault))

static void test_boot_arm_motors_disarm(void)
{
    qt_config_t cfg;
    qt_rig_t rig;
    link_t *l = new_link();
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, link_write, l, 0);
    CHECK(last_status(l) == ST(QT_DISARMED, QT_FAULT_BOOT), "boots DISARMED, BOOT, and says so");
    CHECK(count_type(l, QT_HELLO) == 1 && l->c.payload[1][0] == 2, "and a HELLO of version 2");
    motors(&rig, 90, 90, 90, 90, 1000);
    qt_sample_t s = level(10000);
    qt_rig_tick(&rig, &s, 10000);
    CHECK(rig.output[0] == 0.0f, "MOTORS while DISARMED are ignored");
    pc_send(&rig, QT_ARM, NULL, 0, 15000);
    CHECK(last_status(l) == ST(QT_ARMED, QT_FAULT_NONE), "ARM acknowledged");
    s = level(20000);
    qt_rig_tick(&rig, &s, 20000);
    CHECK(rig.output[0] == 0.0f, "no motor spins before a MOTORS after the ARM");
    motors(&rig, 50, 60, 200, -5, 25000);
    CHECK(rig.output[2] == 0.0f, "MOTORS take effect at the next sample, not on receipt");
    s = level(30000);
    qt_rig_tick(&rig, &s, 30000);
    CHECK(rig.output[0] == 50.0f && rig.output[1] == 60.0f && rig.output[2] == 180.0f && rig.output[3] == 0.0f,
          "latched and clamped to 0..180: %g %g %g %g", rig.output[0], rig.output[1], rig.output[2], rig.output[3]);
    int statuses = count_type(l, QT_STATUS);
    pc_send(&rig, QT_ARM, NULL, 0, 31000);
    CHECK(rig.state == QT_ARMED && count_type(l, QT_STATUS) == statuses + 1, "ARM when armed: no change, a STATUS");
    pc_send(&rig, QT_DISARM, NULL, 0, 32000);
    CHECK(rig.output[0] == 0.0f && rig.output[1] == 0.0f && last_status(l) == ST(QT_DISARMED, QT_FAULT_NONE),
          "DISARM: off at once, acknowledged");
    uint8_t hb[4] = {4, 3, 2, 1};
    pc_send(&rig, QT_HEARTBEAT, hb, 4, 33000);
    CHECK(l->c.type[l->c.count - 1] == QT_HEARTBEAT && !memcmp(l->c.payload[l->c.count - 1], hb, 4), "heartbeat echoed");
    pc_send(&rig, QT_HELLO, NULL, 0, 34000);
    CHECK(l->c.type[l->c.count - 1] == QT_HELLO && l->c.payload[l->c.count - 1][1] == QT_DISARMED, "HELLO on request");
    free(l);
}

static void test_watchdog_idle_then_off(void)
{
    qt_config_t cfg;
    qt_rig_t rig;
    link_t *l = new_link();
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, link_write, l, 0);
    pc_send(&rig, QT_ARM, NULL, 0, 0);
    uint32_t t = 0;
    for (int k = 1; k <= 10; ++k) { /* fed every 10 ms for 100 ms */
        t = (uint32_t)k * 10000u;
        motors(&rig, 90, 5, 90, 90, t - 5000);
        qt_sample_t s = level(t);
        qt_rig_tick(&rig, &s, t);
    }
    CHECK(rig.state == QT_ARMED && rig.output[0] == 90.0f, "fed: armed at 90");
    /* last feed at 95 ms: still armed at 145 ms (50 ms), tripped by 155 ms */
    qt_sample_t s = level(145000);
    qt_rig_tick(&rig, &s, 145000);
    CHECK(rig.state == QT_ARMED, "50 ms without a command is still within the watchdog");
    s = level(155000);
    qt_rig_tick(&rig, &s, 155000);
    CHECK(last_status(l) == ST(QT_FAILSAFE, QT_FAULT_WATCHDOG), "more than 50 ms: FAILSAFE WATCHDOG");
    CHECK(rig.output[0] == 10.0f && rig.output[1] == 5.0f, "min(output, idle) at once: %g %g", rig.output[0], rig.output[1]);
    motors(&rig, 90, 90, 90, 90, 160000);
    pc_send(&rig, QT_ARM, NULL, 0, 161000);
    CHECK(rig.state == QT_FAILSAFE && rig.output[0] == 10.0f, "MOTORS and ARM ignored in FAILSAFE");
    s = level(654000);
    qt_rig_tick(&rig, &s, 654000);
    CHECK(rig.output[0] == 10.0f, "idle held 0.5 s");
    s = level(655000);
    qt_rig_tick(&rig, &s, 655000);
    CHECK(rig.output[0] == 0.0f && rig.output[1] == 0.0f && rig.output[2] == 0.0f, "then off");
    pc_send(&rig, QT_DISARM, NULL, 0, 660000);
    CHECK(last_status(l) == ST(QT_DISARMED, QT_FAULT_NONE), "DISARM is the way out of FAILSAFE");
    free(l);
}

static void test_watchdog_across_clock_wrap(void)
{
    qt_config_t cfg;
    qt_rig_t rig;
    uint32_t t0 = 0xFFFFFFFFu - 20000u;
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, NULL, NULL, t0);
    pc_send(&rig, QT_ARM, NULL, 0, t0);
    qt_sample_t s = level(t0 + 40000u);
    qt_rig_tick(&rig, &s, t0 + 40000u); /* 40 ms later, past the wrap */
    CHECK(rig.state == QT_ARMED, "micros() wrapping does not trip the watchdog");
    s = level(t0 + 60000u);
    qt_rig_tick(&rig, &s, t0 + 60000u);
    CHECK(rig.state == QT_FAILSAFE, "and 60 ms still does");
}

static void test_bad_command_imu_and_status_cadence(void)
{
    qt_config_t cfg;
    qt_rig_t rig;
    link_t *l = new_link();
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, link_write, l, 0);
    motors(&rig, NAN, 0, 0, 0, 1000);
    CHECK(rig.state == QT_DISARMED, "a NaN while DISARMED is ignored like any MOTORS");
    pc_send(&rig, QT_ARM, NULL, 0, 2000);
    motors(&rig, 40, 40, 40, 40, 3000);
    qt_sample_t s = level(10000);
    qt_rig_tick(&rig, &s, 10000);
    motors(&rig, 40, INFINITY, 40, 40, 12000);
    CHECK(last_status(l) == ST(QT_FAILSAFE, QT_FAULT_BAD_COMMAND) && rig.output[0] == 10.0f, "inf while ARMED: BAD_COMMAND");
    pc_send(&rig, QT_DISARM, NULL, 0, 13000);
    int sensors = count_type(l, QT_SENSOR);
    qt_rig_tick(&rig, NULL, 20000);
    qt_rig_tick(&rig, NULL, 30000);
    CHECK(rig.state == QT_DISARMED && count_type(l, QT_SENSOR) == sensors, "two failed reads: no SENSOR, no fault yet");
    s = level(40000);
    qt_rig_tick(&rig, &s, 40000);
    qt_rig_tick(&rig, NULL, 50000);
    qt_rig_tick(&rig, NULL, 60000);
    CHECK(rig.state == QT_DISARMED, "the count of failed reads restarts after a good one");
    qt_rig_tick(&rig, NULL, 70000);
    CHECK(last_status(l) == ST(QT_FAILSAFE, QT_FAULT_IMU), "three in a row: FAILSAFE IMU, even disarmed");
    int statuses = count_type(l, QT_STATUS);
    for (uint32_t t = 80000; t <= 580000; t += 10000) qt_rig_tick(&rig, NULL, t); /* 0.5 s of a dead IMU */
    CHECK(count_type(l, QT_STATUS) - statuses == 5, "STATUS every 100 ms without SENSOR frames: %d",
          count_type(l, QT_STATUS) - statuses);
    free(l);
}

static void test_envelope(void)
{
    qt_config_t cfg;
    qt_rig_t rig;
    qt_config_default(&cfg);
    qt_rig_init(&rig, &cfg, NULL, NULL, 0);
    pc_send(&rig, QT_ARM, NULL, 0, 0);
    qt_sample_t s = {10000, {9.81f * 0.7660f, 0.0f, -9.81f * 0.6428f}, {0, 0, 0}}; /* pitched 50 deg */
    motors(&rig, 60, 60, 60, 60, 5000);
    qt_rig_tick(&rig, &s, 10000);
    CHECK(rig.state == QT_FAILSAFE && rig.fault == QT_FAULT_ENVELOPE && rig.output[0] == 0.0f,
          "beyond 45 deg armed: FAILSAFE ENVELOPE before the command is latched");
}

static void test_imu_scaling_and_outputs(void)
{
    /* a sensor mounted x forward, y left, z up (FLU): body FRD = (x, -y, -z) */
    qt_imu_cal_t cal = {{0, 1, 2}, {1, -1, -1}, 8192.0f, 16.4f, {0, 0, 0}, 9.81f};
    uint8_t raw[14] = {0};
    raw[4] = 0x20; /* accel z = 8192 LSB = +1 g: the chip lying flat, face up */
    raw[8] = 0x00; raw[9] = 164; /* gyro x = 164 LSB = 10 deg/s */
    raw[10] = 0xFF; raw[11] = 0x5C; /* gyro y = -164 */
    qt_sample_t s;
    qt_mpu6050_scale(raw, &cal, 123u, &s);
    CHECK(fabsf(s.accel[2] + 9.81f) < 1e-5f && s.accel[0] == 0.0f, "level reads (0, 0, -g): %g", s.accel[2]);
    CHECK(fabsf(s.gyro[0] - 0.174533f) < 1e-5f && fabsf(s.gyro[1] - 0.174533f) < 1e-5f, "10 deg/s: %g %g", s.gyro[0], s.gyro[1]);
    uint8_t back[14];
    qt_mpu6050_unscale(&s, &cal, back);
    CHECK(!memcmp(back, raw, 14), "unscale is the inverse");
    CHECK(qt_pwm_to_us(0.0f, 1000, 2000) == 1000 && qt_pwm_to_us(90.0f, 1000, 2000) == 1500 &&
          qt_pwm_to_us(180.0f, 1000, 2000) == 2000, "0, 90, 180 PWM -> 1000, 1500, 2000 us");
    CHECK(qt_pwm_to_us(NAN, 1000, 2000) == 1000 && qt_pwm_to_us(500.0f, 1000, 2000) == 2000 &&
          qt_pwm_to_us(-3.0f, 1000, 2000) == 1000, "NaN off, clamped");
    CHECK(qt_pwm_to_us(10.0f, 1000, 2000) == 1056, "idle 10 PWM -> 1056 us");
}

static void test_attitude_filter(void)
{
    qt_attitude_t a;
    qt_attitude_reset(&a);
    qt_sample_t s = {0, {0.0f, 0.0f, -9.81f}, {0.0f, 0.0f, 3.0f}};
    for (int k = 0; k < 200; ++k) { /* 2 s at 3 rad/s yaw rate: 6 rad, wrapped */
        s.t_us = (uint32_t)k * 10000u;
        qt_attitude_update(&a, &s, 0.5f);
    }
    CHECK(fabsf(a.yaw - (5.97f - 6.283185f)) < 1e-3f, "yaw integrates and wraps to (-pi, pi]: %g", a.yaw);
    float pitch = 0.3f; /* the accelerometer alone at a steady tilt: Eq. 1 converges on it */
    s.accel[0] = 9.81f * sinf(pitch); s.accel[2] = -9.81f * cosf(pitch); s.gyro[2] = 0.0f;
    for (int k = 200; k < 800; ++k) { s.t_us = (uint32_t)k * 10000u; qt_attitude_update(&a, &s, 0.5f); }
    CHECK(fabsf(a.pitch - pitch) < 1e-4f && fabsf(a.roll) < 1e-6f, "pitch %g", a.pitch);
}

/* The filter in a steady yaw turn of the tilted body (firmware/vectors.json "filter", written from
 * runtime/estimator.py filter_step by firmware/tests/filter_vectors.py): from level, the estimate
 * converges on the true roll and pitch, and equals the Python filter's along the way. Integrating
 * the gyro's q as the pitch rate would settle t_c r tan(phi) off (5 deg at phi = 10 deg). */
static void test_attitude_filter_tilted_turn(const jnode *root)
{
    const jnode *filter = json_get(root, "filter"), *cases = filter ? json_get(filter, "cases") : NULL;
    CHECK(cases && json_len(cases) >= 2, "filter vectors present");
    if (!cases) return;
    float tc = (float)json_get(filter, "time_constant")->num;
    uint32_t dt_us = (uint32_t)json_get(filter, "dt_us")->num;
    for (int i = 0; i < json_len(cases); ++i) {
        const jnode *c = json_at(cases, i), *checkpoints = json_get(c, "checkpoints");
        const char *id = json_get(c, "id")->str;
        qt_sample_t s = {0, {0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f}};
        for (int k = 0; k < 3; ++k) s.accel[k] = (float)json_at(json_get(c, "start_accel"), k)->num;
        qt_attitude_t a;
        qt_attitude_reset(&a);
        qt_attitude_update(&a, &s, tc);
        for (int k = 0; k < 3; ++k) {
            s.accel[k] = (float)json_at(json_get(c, "accel"), k)->num;
            s.gyro[k] = (float)json_at(json_get(c, "gyro"), k)->num;
        }
        int steps = (int)json_get(c, "steps")->num, next = 0;
        double worst = 0.0;
        for (int k = 1; k <= steps; ++k) {
            s.t_us = (uint32_t)k * dt_us;
            qt_attitude_update(&a, &s, tc);
            const jnode *cp = next < json_len(checkpoints) ? json_at(checkpoints, next) : NULL;
            if (cp && (int)json_get(cp, "step")->num == k) {
                double e = fmax(fabs(a.roll - json_get(cp, "roll")->num), fabs(a.pitch - json_get(cp, "pitch")->num));
                worst = fmax(worst, e);
                ++next;
            }
        }
        CHECK(next == json_len(checkpoints), "%s: all %d checkpoints reached", id, json_len(checkpoints));
        CHECK(worst < 1e-5, "%s: equals runtime/estimator.py filter_step to float tolerance: worst %.3g rad", id, worst);
        double roll_err = fabs(a.roll - json_get(c, "true_roll")->num), pitch_err = fabs(a.pitch - json_get(c, "true_pitch")->num);
        CHECK(roll_err < 1e-5 && pitch_err < 1e-5, "%s: converges on the true angles: roll off %.3g, pitch off %.3g rad",
              id, roll_err, pitch_err);
    }
}

int main(int argc, char **argv)
{
    jnode *root = json_parse_file(argc > 1 ? argv[1] : "firmware/vectors.json");
    if (!root) return 2;
    test_crc(root);
    test_message_table(root);
    test_vectors(root);
    test_streams(root);
    test_boot_arm_motors_disarm();
    test_watchdog_idle_then_off();
    test_watchdog_across_clock_wrap();
    test_bad_command_imu_and_status_cadence();
    test_envelope();
    test_imu_scaling_and_outputs();
    test_attitude_filter();
    test_attitude_filter_tilted_turn(root);
    printf("firmware core: %d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
