/* Wire framing: payload + CRC-16 (little endian), COBS encoded, 0x00 delimited. */
#ifndef FRAME_H
#define FRAME_H

#include <stdint.h>

#define FRAME_MAX_RAW 64 /* payload + CRC: the longest frame either side sends */
#define FRAME_MAX_ENC (FRAME_MAX_RAW + FRAME_MAX_RAW / 254 + 2)

enum { FRAME_NONE = 0, FRAME_OK = 1, FRAME_BAD = -1 };

typedef struct {
    uint8_t buf[FRAME_MAX_ENC];
    uint8_t n;
    uint8_t overflow; /* the frame in progress outgrew buf: drop it at its delimiter */
    uint16_t crc;     /* CRC field of the last good frame: identifies a retransmission */
} framer_t;

void framer_init(framer_t *f);

/* Feeds one received byte. At a delimiter that ends a good frame returns FRAME_OK and puts
 * the payload (CRC stripped) in payload / *len; a bad one (not COBS, too long or short, CRC
 * mismatch) returns FRAME_BAD; anything else FRAME_NONE. Empty frames are ignored. */
int8_t framer_feed(framer_t *f, uint8_t byte, uint8_t *payload, uint8_t *len);

/* Appends the CRC to payload[0..len) (payload needs len + 2 bytes of room), COBS-encodes it
 * into out with the trailing delimiter, and returns the number of bytes to send. */
uint8_t frame_encode(uint8_t *payload, uint8_t len, uint8_t *out);

#endif
