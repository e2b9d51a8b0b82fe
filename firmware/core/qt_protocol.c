/* The wire format of docs/protocol.md: CRC, encoding, and the rescanning receiver (§2, §3, §6). */
#include "qt_protocol.h"

#include <string.h>

/* CRC-16/CCITT-FALSE a byte at a time: table[i] is the CRC register after shifting the byte i through the
 * polynomial 0x1021 alone (8 steps of the bitwise division from a register of i << 8); the register's low byte
 * moves up, and its high byte, xored with the data byte, indexes the table. 512 bytes of flash for 8 shifts and
 * up to 8 conditional xors per byte (docs/benchmarks.md: the tick on the Cortex-M3). */
static const uint16_t crc_table[256] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
    0x1231u, 0x0210u, 0x3273u, 0x2252u, 0x52B5u, 0x4294u, 0x72F7u, 0x62D6u,
    0x9339u, 0x8318u, 0xB37Bu, 0xA35Au, 0xD3BDu, 0xC39Cu, 0xF3FFu, 0xE3DEu,
    0x2462u, 0x3443u, 0x0420u, 0x1401u, 0x64E6u, 0x74C7u, 0x44A4u, 0x5485u,
    0xA56Au, 0xB54Bu, 0x8528u, 0x9509u, 0xE5EEu, 0xF5CFu, 0xC5ACu, 0xD58Du,
    0x3653u, 0x2672u, 0x1611u, 0x0630u, 0x76D7u, 0x66F6u, 0x5695u, 0x46B4u,
    0xB75Bu, 0xA77Au, 0x9719u, 0x8738u, 0xF7DFu, 0xE7FEu, 0xD79Du, 0xC7BCu,
    0x48C4u, 0x58E5u, 0x6886u, 0x78A7u, 0x0840u, 0x1861u, 0x2802u, 0x3823u,
    0xC9CCu, 0xD9EDu, 0xE98Eu, 0xF9AFu, 0x8948u, 0x9969u, 0xA90Au, 0xB92Bu,
    0x5AF5u, 0x4AD4u, 0x7AB7u, 0x6A96u, 0x1A71u, 0x0A50u, 0x3A33u, 0x2A12u,
    0xDBFDu, 0xCBDCu, 0xFBBFu, 0xEB9Eu, 0x9B79u, 0x8B58u, 0xBB3Bu, 0xAB1Au,
    0x6CA6u, 0x7C87u, 0x4CE4u, 0x5CC5u, 0x2C22u, 0x3C03u, 0x0C60u, 0x1C41u,
    0xEDAEu, 0xFD8Fu, 0xCDECu, 0xDDCDu, 0xAD2Au, 0xBD0Bu, 0x8D68u, 0x9D49u,
    0x7E97u, 0x6EB6u, 0x5ED5u, 0x4EF4u, 0x3E13u, 0x2E32u, 0x1E51u, 0x0E70u,
    0xFF9Fu, 0xEFBEu, 0xDFDDu, 0xCFFCu, 0xBF1Bu, 0xAF3Au, 0x9F59u, 0x8F78u,
    0x9188u, 0x81A9u, 0xB1CAu, 0xA1EBu, 0xD10Cu, 0xC12Du, 0xF14Eu, 0xE16Fu,
    0x1080u, 0x00A1u, 0x30C2u, 0x20E3u, 0x5004u, 0x4025u, 0x7046u, 0x6067u,
    0x83B9u, 0x9398u, 0xA3FBu, 0xB3DAu, 0xC33Du, 0xD31Cu, 0xE37Fu, 0xF35Eu,
    0x02B1u, 0x1290u, 0x22F3u, 0x32D2u, 0x4235u, 0x5214u, 0x6277u, 0x7256u,
    0xB5EAu, 0xA5CBu, 0x95A8u, 0x8589u, 0xF56Eu, 0xE54Fu, 0xD52Cu, 0xC50Du,
    0x34E2u, 0x24C3u, 0x14A0u, 0x0481u, 0x7466u, 0x6447u, 0x5424u, 0x4405u,
    0xA7DBu, 0xB7FAu, 0x8799u, 0x97B8u, 0xE75Fu, 0xF77Eu, 0xC71Du, 0xD73Cu,
    0x26D3u, 0x36F2u, 0x0691u, 0x16B0u, 0x6657u, 0x7676u, 0x4615u, 0x5634u,
    0xD94Cu, 0xC96Du, 0xF90Eu, 0xE92Fu, 0x99C8u, 0x89E9u, 0xB98Au, 0xA9ABu,
    0x5844u, 0x4865u, 0x7806u, 0x6827u, 0x18C0u, 0x08E1u, 0x3882u, 0x28A3u,
    0xCB7Du, 0xDB5Cu, 0xEB3Fu, 0xFB1Eu, 0x8BF9u, 0x9BD8u, 0xABBBu, 0xBB9Au,
    0x4A75u, 0x5A54u, 0x6A37u, 0x7A16u, 0x0AF1u, 0x1AD0u, 0x2AB3u, 0x3A92u,
    0xFD2Eu, 0xED0Fu, 0xDD6Cu, 0xCD4Du, 0xBDAAu, 0xAD8Bu, 0x9DE8u, 0x8DC9u,
    0x7C26u, 0x6C07u, 0x5C64u, 0x4C45u, 0x3CA2u, 0x2C83u, 0x1CE0u, 0x0CC1u,
    0xEF1Fu, 0xFF3Eu, 0xCF5Du, 0xDF7Cu, 0xAF9Bu, 0xBFBAu, 0x8FD9u, 0x9FF8u,
    0x6E17u, 0x7E36u, 0x4E55u, 0x5E74u, 0x2E93u, 0x3EB2u, 0x0ED1u, 0x1EF0u,
};

static inline uint16_t crc_step(uint16_t crc, uint8_t byte)
{
    return (uint16_t)((uint16_t)(crc << 8) ^ crc_table[(uint8_t)((crc >> 8) ^ byte)]);
}

uint16_t qt_crc16_update(uint16_t crc, uint8_t byte) { return crc_step(crc, byte); }

uint16_t qt_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 0; i < len; ++i) {
        crc = crc_step(crc, data[i]); /* inline: -Os would call qt_crc16_update for every byte */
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
    if (rx->need && rx->n + 1u < rx->need) {
        rx->raw[rx->n++] = byte; /* inside a frame's body, nothing to decide yet: most bytes of a frame */
        return;
    }
    step(rx, byte, &head); /* the byte itself, then what a rejected candidate left to rescan */
    while (rx->queued) {
        uint8_t b = rx->queue[head++];
        --rx->queued;
        step(rx, b, &head);
    }
}
