#include "frame.h"

#include "cobs.h"
#include "crc16.h"

void framer_init(framer_t *f)
{
    f->n = 0;
    f->overflow = 0;
    f->crc = 0;
}

int8_t framer_feed(framer_t *f, uint8_t byte, uint8_t *payload, uint8_t *len)
{
    if (byte != 0) {
        if (f->n < sizeof f->buf)
            f->buf[f->n++] = byte;
        else
            f->overflow = 1;
        return FRAME_NONE;
    }
    uint8_t n = f->n, overflow = f->overflow;
    f->n = 0;
    f->overflow = 0;
    if (n == 0 && !overflow)
        return FRAME_NONE; /* back-to-back delimiters: hosts send one to flush a line */
    if (overflow)
        return FRAME_BAD;
    int16_t raw = cobs_decode(f->buf, n, payload);
    if (raw < 3)
        return FRAME_BAD;
    uint8_t body = (uint8_t)(raw - 2);
    uint16_t got = (uint16_t)(payload[body] | ((uint16_t)payload[body + 1] << 8));
#ifndef NO_CRC_CHECK /* removed only in a test build (config.h) */
    if (crc16(payload, body) != got)
        return FRAME_BAD;
#endif
    f->crc = got;
    *len = body;
    return FRAME_OK;
}

uint8_t frame_encode(uint8_t *payload, uint8_t len, uint8_t *out)
{
    uint16_t crc = crc16(payload, len);
    payload[len] = (uint8_t)crc;
    payload[len + 1] = (uint8_t)(crc >> 8);
    uint8_t n = cobs_encode(payload, (uint8_t)(len + 2), out);
    out[n++] = 0;
    return n;
}
