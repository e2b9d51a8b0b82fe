/* The wire format of docs/protocol.md: CRC, encoding, and the rescanning receiver (§2, §3, §6). */
#include "qt_protocol.h"

#include <string.h>

uint16_t qt_crc16_update(uint16_t crc, uint8_t byte)
{
    crc ^= (uint16_t)((uint16_t)byte << 8);
    for (int bit = 0; bit < 8; ++bit) {
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

uint16_t qt_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc = qt_crc16_update(crc, data[i]);
    }
    return crc;
}

int qt_length_ok(uint8_t type, uint8_t len)
{
    switch (type) {
    case QT_SENSOR: return len == QT_SENSOR_RAW_LEN || len == QT_SENSOR_FULL_LEN;
    case QT_MOTORS: return len == QT_MOTORS_LEN;
    case QT_ARM:
    case QT_DISARM: return len == 0;
    case QT_HEARTBEAT: return len == QT_HEARTBEAT_LEN;
    case QT_STATUS: return len == QT_STATUS_LEN;
    case QT_HELLO: return len == 0 || len == QT_HELLO_LEN;
    default: return 0;
    }
}

void qt_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

void qt_put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; ++i) {
        p[i] = (uint8_t)(v >> (8 * i));
    }
}

void qt_put_f32(uint8_t *p, float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits); /* IEEE-754 binary32 on both the Due and the host */
    qt_put_u32(p, bits);
}

uint16_t qt_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

uint32_t qt_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

float qt_get_f32(const uint8_t *p)
{
    uint32_t bits = qt_get_u32(p);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

size_t qt_encode(uint8_t type, uint16_t seq, const uint8_t *payload, uint8_t len, uint8_t *out)
{
    if (len > QT_MAX_PAYLOAD) {
        return 0;
    }
    out[0] = QT_SYNC1;
    out[1] = QT_SYNC2;
    out[2] = type;
    qt_put_u16(out + 3, seq);
    out[5] = len;
    if (len) {
        memcpy(out + QT_HEADER_SIZE, payload, len);
    }
    qt_put_u16(out + QT_HEADER_SIZE + len, qt_crc16(out + 2, 4u + len));
    return QT_HEADER_SIZE + len + QT_CRC_SIZE;
}

/* ------------------------------------------------------------------ receiver */

void qt_rx_init(qt_rx_t *rx, qt_frame_fn on_frame, void *ctx)
{
    memset(rx, 0, sizeof *rx);
    rx->on_frame = on_frame;
    rx->ctx = ctx;
}

/* The candidate in raw was not a frame: scan its bytes again from the one after its 0xA5. */
static void reject(qt_rx_t *rx, uint16_t *head)
{
    uint8_t rest[sizeof rx->queue];
    uint16_t back = (uint16_t)(rx->n - 1u);
    memcpy(rest, rx->queue + *head, rx->queued);
    memcpy(rx->queue, rx->raw + 1, back);
    memcpy(rx->queue + back, rest, rx->queued);
    rx->queued = (uint16_t)(rx->queued + back);
    *head = 0;
    rx->n = 0;
    rx->need = 0;
}

static void step(qt_rx_t *rx, uint8_t b, uint16_t *head)
{
    if (rx->n == 0) {
        if (b == QT_SYNC1) {
            rx->raw[rx->n++] = b;
        }
        return;
    }
    if (rx->n == 1) {
        if (b == QT_SYNC2) {
            rx->raw[rx->n++] = b;
        } else if (b != QT_SYNC1) {
            rx->n = 0; /* a repeated 0xA5 stays a candidate first sync byte */
        }
        return;
    }
    rx->raw[rx->n++] = b;
    if (rx->n == QT_HEADER_SIZE) {
        if (rx->raw[5] > QT_MAX_PAYLOAD) {
            ++rx->bad_length;
            reject(rx, head);
            return;
        }
        rx->need = (uint16_t)(QT_HEADER_SIZE + rx->raw[5] + QT_CRC_SIZE);
    }
    if (rx->need && rx->n == rx->need) {
        uint16_t len = rx->raw[5];
        uint16_t crc = qt_get_u16(rx->raw + QT_HEADER_SIZE + len);
        if (qt_crc16(rx->raw + 2, 4u + len) != crc) {
            ++rx->crc_errors;
            reject(rx, head);
            return;
        }
        qt_frame_t frame = {rx->raw[2], qt_get_u16(rx->raw + 3), rx->raw[5], rx->raw + QT_HEADER_SIZE};
        ++rx->frames;
        rx->n = 0;
        rx->need = 0;
        if (rx->on_frame) {
            rx->on_frame(rx->ctx, &frame);
        }
    }
}

void qt_rx_byte(qt_rx_t *rx, uint8_t byte)
{
    uint16_t head = 0;
    rx->queue[0] = byte;
    rx->queued = 1;
    while (rx->queued) {
        uint8_t b = rx->queue[head++];
        --rx->queued;
        step(rx, b, &head);
    }
}
