/* Frame codec of the magcarrier rig protocol; see frame.h. */
#include "frame.h"

#ifdef __AVR__
#include <util/crc16.h>
#define crc_update _crc_xmodem_update
#else
/* The same polynomial as avr-libc's _crc_xmodem_update (its documented C equivalent). */
static uint16_t crc_update(uint16_t crc, uint8_t data) {
    crc ^= (uint16_t)data << 8;
    for (uint8_t i = 0; i < 8; i++)
        crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    return crc;
}
#endif

uint16_t frame_crc(const uint8_t *data, uint8_t n) {
    uint16_t crc = 0xFFFF;
    for (uint8_t i = 0; i < n; i++)
        crc = crc_update(crc, data[i]);
    return crc;
}

/* (d + 128) / 257 for every d in 0..65535: with y = d + 128 < 65536 + 257,
 * y / 257 = (y - y / 256) / 256 exactly (tests/test_protocol.py checks all 65536 values against
 * the division). The 32-bit division it replaces took ~600 cycles on the AVR, four per SET. */
_Static_assert(LIMIT_DUTY_FULL_SCALE == 65535U && LIMIT_PWM_FULL_SCALE == 255U,
               "frame_pwm_count assumes duty 0..65535 -> pwm 0..255");
uint8_t frame_pwm_count(uint16_t duty) {
    uint32_t y = (uint32_t)duty + 128U;
    return (uint8_t)((y - (y >> 8)) >> 8);
}

int16_t frame_command_len(uint8_t type) {
    switch (type) {
    case MSG_PING: return MSG_PING_LEN;
    case MSG_SET: return MSG_SET_LEN;
    case MSG_STOP: return MSG_STOP_LEN;
    case MSG_STATUS: return MSG_STATUS_LEN;
    case MSG_CONFIG: return MSG_CONFIG_LEN;
    case MSG_SET_DIRECTIONS: return MSG_SET_DIRECTIONS_LEN;
    default: return -1;
    }
}

/* Standard COBS decoding; returns the decoded length or -1 when the chunk is not valid COBS. */
static int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out) {
    uint8_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0 || (uint16_t)i + code - 1 > n)
            return -1;
        for (uint8_t k = 1; k < code; k++)
            out[o++] = in[i++];
        if (code != 0xFF && i < n)
            out[o++] = 0;
    }
    return o;
}

uint8_t frame_parse(const uint8_t *chunk, uint8_t n, uint8_t *decoded, frame_t *out) {
    out->type = 0;
    out->seq = 0;
    out->payload = decoded;
    out->len = 0;
    if (n > PROTO_MAX_ENCODED)
        return ERR_FRAMING;
    int16_t m = cobs_decode(chunk, n, decoded);
    if (m < PROTO_HEADER_BYTES + PROTO_CRC_BYTES)
        return ERR_FRAMING;
    uint8_t body = (uint8_t)m - PROTO_CRC_BYTES;
    out->type = decoded[0];
    out->seq = decoded[1];
    uint16_t crc = (uint16_t)decoded[body] | ((uint16_t)decoded[body + 1] << 8);
    if (frame_crc(decoded, body) != crc)
        return ERR_CRC;
    int16_t want = frame_command_len(decoded[0]);
    if (want < 0)
        return ERR_UNKNOWN_COMMAND;
    out->payload = decoded + PROTO_HEADER_BYTES;
    out->len = body - PROTO_HEADER_BYTES;
    if (out->len != want)
        return ERR_LENGTH;
    return 0;
}

uint8_t frame_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out) {
    uint8_t raw[PROTO_MAX_DECODED];
    uint8_t n = 0;
    raw[n++] = type;
    raw[n++] = seq;
    for (uint8_t i = 0; i < len; i++)
        raw[n++] = payload[i];
    uint16_t crc = frame_crc(raw, n);
    raw[n++] = (uint8_t)(crc & 0xFF);
    raw[n++] = (uint8_t)(crc >> 8);
    /* COBS encode (frames are shorter than 254 bytes, so one code byte per zero run). */
    uint8_t o = 1, code_at = 0, code = 1;
    for (uint8_t i = 0; i < n; i++) {
        if (raw[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = raw[i];
            code++;
        }
    }
    out[code_at] = code;
    out[o++] = 0;
    return o;
}
