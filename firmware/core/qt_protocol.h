/* The wire format of docs/protocol.md (version 2): constants, CRC-16/CCITT-FALSE, frame encoding and
 * a byte-at-a-time receiver that rescans the bytes of a rejected frame (protocol §6).
 * Portable C99: no Arduino headers, no dynamic memory, no libc beyond <string.h>. */
#ifndef QT_PROTOCOL_H
#define QT_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define QT_PROTOCOL_VERSION 2u
#define QT_SYNC1 0xA5u
#define QT_SYNC2 0x5Au
#define QT_HEADER_SIZE 6u   /* sync 2, type 1, seq 2, length 1 */
#define QT_CRC_SIZE 2u
#define QT_MAX_PAYLOAD 64u
#define QT_MAX_FRAME (QT_HEADER_SIZE + QT_MAX_PAYLOAD + QT_CRC_SIZE) /* 72 bytes */

/* Message types (protocol §4). */
enum qt_type {
    QT_SENSOR = 0x01,    /* rig -> PC, 28 or 40 bytes */
    QT_MOTORS = 0x02,    /* PC -> rig, 16 bytes */
    QT_ARM = 0x03,       /* PC -> rig, 0 bytes */
    QT_DISARM = 0x04,    /* PC -> rig, 0 bytes */
    QT_HEARTBEAT = 0x05, /* both, 4 bytes */
    QT_STATUS = 0x06,    /* rig -> PC, 4 bytes */
    QT_HELLO = 0x07      /* PC -> rig 0 bytes (a request), rig -> PC 28 bytes (version 2) */
};

#define QT_SENSOR_RAW_LEN 28u
#define QT_SENSOR_FULL_LEN 40u
#define QT_MOTORS_LEN 16u
#define QT_HEARTBEAT_LEN 4u
#define QT_STATUS_LEN 4u
#define QT_HELLO_LEN 28u
#define QT_RIG_NAME_LEN 12u /* HELLO offsets 16..27 (protocol §4.6) */
/* the name is the last field of HELLO: a compile-time check that the two lengths agree */
typedef char qt_hello_name_fits[(QT_HELLO_LEN == 16u + QT_RIG_NAME_LEN) ? 1 : -1];

/* Rig states and fault codes (protocol §4.5, §7). */
enum qt_state { QT_DISARMED = 0, QT_ARMED = 1, QT_FAILSAFE = 2 };
enum qt_fault {
    QT_FAULT_NONE = 0,
    QT_FAULT_WATCHDOG = 1,
    QT_FAULT_IMU = 2,
    QT_FAULT_BAD_COMMAND = 3,
    QT_FAULT_BOOT = 4,
    QT_FAULT_ENVELOPE = 128 /* rig-specific: the rig's own attitude limit (wider than the PC's) */
};

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, no final xor; "123456789" -> 0x29B1. */
uint16_t qt_crc16(const uint8_t *data, size_t len);
uint16_t qt_crc16_update(uint16_t crc, uint8_t byte);

/* Whether `len` is a valid payload length for message `type` (either direction). */
int qt_length_ok(uint8_t type, uint8_t len);

/* Writes the frame into out (at least 8 + len bytes); returns its size, or 0 if len > 64. */
size_t qt_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len, uint8_t *out);

/* Little-endian field access (the payload is not aligned: never cast a pointer into it). */
void qt_put_u16(uint8_t *p, uint16_t v);
void qt_put_u32(uint8_t *p, uint32_t v);
void qt_put_f32(uint8_t *p, float v);
uint16_t qt_get_u16(const uint8_t *p);
uint32_t qt_get_u32(const uint8_t *p);
float qt_get_f32(const uint8_t *p);

/* A valid frame as the receiver hands it over; payload points into the receiver's buffer. */
typedef struct {
    uint8_t type;
    uint16_t seq;
    uint8_t length;
    const uint8_t *payload;
} qt_frame_t;

typedef void (*qt_frame_fn)(void *ctx, const qt_frame_t *frame);

/* The receiver. Bytes of a frame rejected (length > 64 or a bad CRC) are fed through again from the
 * byte after its 0xA5, so a good frame behind a false sync is not lost (protocol §6). Memory is
 * bounded: the frame under construction plus the rescan queue never exceed 73 bytes. */
typedef struct {
    uint8_t raw[QT_MAX_FRAME];        /* the candidate frame, sync included */
    uint8_t queue[QT_MAX_FRAME + 8];  /* bytes waiting to be (re)scanned */
    uint16_t n;                       /* bytes in raw */
    uint16_t need;                    /* frame size once the length byte is known, else 0 */
    uint16_t queued;
    uint16_t crc_errors;              /* frames rejected for a bad CRC (reported in STATUS; wraps) */
    uint32_t frames;                  /* valid frames */
    uint32_t bad_length;              /* candidates with a length byte above 64 */
    qt_frame_fn on_frame;
    void *ctx;
} qt_rx_t;

void qt_rx_init(qt_rx_t *rx, qt_frame_fn on_frame, void *ctx);
void qt_rx_byte(qt_rx_t *rx, uint8_t byte);

#endif
