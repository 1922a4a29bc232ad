/* Consistent Overhead Byte Stuffing: a frame never contains 0x00, so 0x00 delimits frames
 * and a receiver resynchronises at the next delimiter after any corruption. */
#ifndef COBS_H
#define COBS_H

#include <stdint.h>

/* Encodes len bytes of src into dst (room for len + len / 254 + 1 bytes); no delimiter is
 * appended. Returns the encoded length. */
uint8_t cobs_encode(const uint8_t *src, uint8_t len, uint8_t *dst);

/* Decodes len encoded bytes (no delimiter) into dst (room for len bytes). Returns the decoded
 * length, or -1 when the input is not valid COBS (a 0x00 inside, or a code past the end). */
int16_t cobs_decode(const uint8_t *src, uint8_t len, uint8_t *dst);

#endif
