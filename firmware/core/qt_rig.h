/* The rig side of docs/protocol.md (version 2): the DISARMED/ARMED/FAILSAFE state machine, the
 * command watchdog, the rig's attitude envelope, STATUS/HELLO/heartbeat replies, and the mapping of
 * motor commands to ESC pulse widths. Portable C99; time is a free-running uint32 microsecond clock
 * passed in by the caller (micros() on the Due), and every difference is taken modulo 2^32.
 *
 * Use: qt_rig_init once; qt_rig_receive with every byte that arrives; qt_rig_tick once per sample
 * period with the IMU sample (NULL if the read failed); drive the ESCs from rig.output after every
 * call (qt_pwm_to_us). */
#ifndef QT_RIG_H
#define QT_RIG_H

#include <stddef.h>
#include <stdint.h>

#include "qt_imu.h"
#include "qt_protocol.h"

typedef struct {
    uint32_t sample_period_us; /* 10000: the 100 Hz loop */
    uint32_t watchdog_us;      /* 50000: armed, no MOTORS or HEARTBEAT for longer -> FAILSAFE WATCHDOG */
    uint32_t idle_hold_us;     /* 500000: FAILSAFE holds min(output, idle) this long, then 0 */
    uint32_t status_period_us; /* 100000: STATUS at least this often, whatever the IMU does */
    float idle_pwm;            /* 10: lowest command at which the motors still turn [PWM] */
    float envelope_rad;        /* 0.785 (45 deg): armed and |roll| or |pitch| beyond -> FAILSAFE ENVELOPE */
    float time_constant;       /* 0.5: complementary filter t_c [s] (Eq. 2) */
    uint8_t imu_fail_limit;    /* 3: consecutive failed IMU reads that enter FAILSAFE IMU */
    uint8_t send_attitude;     /* 1: SENSOR frames carry the rig's attitude (40 bytes) */
    char name[QT_RIG_NAME_LEN]; /* rig identity in HELLO, NUL-padded */
} qt_config_t;

/* The defaults above (the values docs/protocol.md v2 states). */
void qt_config_default(qt_config_t *cfg);

typedef void (*qt_write_fn)(void *ctx, const uint8_t *bytes, size_t n);

typedef struct {
    qt_config_t cfg;
    qt_rx_t rx;
    qt_write_fn write;
    void *write_ctx;
    uint8_t state;           /* enum qt_state */
    uint8_t fault;           /* enum qt_fault: why the rig is in its state */
    uint16_t tx_seq;
    float command[4];        /* latest MOTORS since the ARM, clamped [PWM]; applied at the next sample */
    uint8_t has_command;
    float output[4];         /* what the ESCs are driven with now [PWM, 0..180] */
    uint32_t now_us;
    uint32_t last_feed_us;   /* last valid MOTORS, HEARTBEAT or ARM */
    uint32_t tripped_us;     /* entry into FAILSAFE */
    uint32_t last_status_us;
    uint8_t imu_failures;    /* consecutive failed reads */
    qt_attitude_t attitude;
    uint32_t ticks;
} qt_rig_t;

void qt_rig_init(qt_rig_t *rig, const qt_config_t *cfg, qt_write_fn write, void *write_ctx, uint32_t now_us);
void qt_rig_receive(qt_rig_t *rig, const uint8_t *bytes, size_t n, uint32_t now_us);
void qt_rig_tick(qt_rig_t *rig, const qt_sample_t *sample, uint32_t now_us);

/* A command [servo PWM, 0..180, clamped; NaN -> 0] as an ESC pulse [us] between min_us (0 PWM)
 * and max_us (180 PWM), rounded to the nearest microsecond. */
uint16_t qt_pwm_to_us(float pwm, uint16_t min_us, uint16_t max_us);

#endif
