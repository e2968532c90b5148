/* Frame codec of the magcarrier rig protocol (COBS + CRC-16/CCITT-FALSE), plain C.
 *
 * The layout comes from rig/protocol/protocol.toml through the generated protocol.h. This file
 * has no Arduino dependency: it builds for the AVR and, for tests, natively on the host.
 */
#ifndef MAGCARRIER_FRAME_H
#define MAGCARRIER_FRAME_H

#include <stdint.h>
#include "protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Encoded size of the longest frame the board sends, delimiter included. */
#define FRAME_OUT_MAX (PROTO_MAX_DECODED + PROTO_MAX_DECODED / 254 + 2)

typedef struct {
    uint8_t type;            /* type byte (0 if unknown) */
    uint8_t seq;             /* sequence number (0 if unknown) */
    const uint8_t *payload;  /* points into the decode buffer */
    uint8_t len;             /* payload length */
} frame_t;

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of n bytes. */
uint16_t frame_crc(const uint8_t *data, uint8_t n);

/* Payload length expected for a host command type, or -1 if the type is not a command. */
int16_t frame_command_len(uint8_t type);

/* PWM count (0..LIMIT_PWM_FULL_SCALE) of a wire duty (0..LIMIT_DUTY_FULL_SCALE): the nearest
 * integer to d * 255 / 65535 = d / 257, computed without a division. */
uint8_t frame_pwm_count(uint16_t duty);

/* Decode and check one COBS chunk (delimiter excluded, n <= PROTO_MAX_ENCODED).
 * decoded must hold PROTO_MAX_ENCODED bytes. Returns 0 for a valid command frame (out filled),
 * otherwise an ERR_* code (out->type/seq hold what could be read, 0 otherwise). */
uint8_t frame_parse(const uint8_t *chunk, uint8_t n, uint8_t *decoded, frame_t *out);

/* Build type|seq|payload|crc, COBS-encode it and append the 0x00 delimiter into out
 * (FRAME_OUT_MAX bytes). Returns the number of bytes to send. */
uint8_t frame_encode(uint8_t type, uint8_t seq, const uint8_t *payload, uint8_t len, uint8_t *out);

#ifdef __cplusplus
}
#endif

#endif /* MAGCARRIER_FRAME_H */
