#include "cobs.h"

uint8_t cobs_encode(const uint8_t *src, uint8_t len, uint8_t *dst)
{
    uint8_t out = 1, code_at = 0, code = 1;
    for (uint8_t i = 0; i < len; i++) {
        if (src[i] == 0) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
        } else {
            dst[out++] = src[i];
            if (++code == 0xFF) {
                dst[code_at] = code;
                code_at = out++;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    return out;
}

int16_t cobs_decode(const uint8_t *src, uint8_t len, uint8_t *dst)
{
    uint8_t in = 0, out = 0;
    while (in < len) {
        uint8_t code = src[in++];
        if (code == 0 || (uint16_t)in + code - 1 > len)
            return -1;
        for (uint8_t k = 1; k < code; k++) {
            if (src[in] == 0)
                return -1;
            dst[out++] = src[in++];
        }
        /* A code below 0xFF stands for a zero, except at the very end of the frame. */
        if (code != 0xFF && in < len)
            dst[out++] = 0;
    }
    return out;
}
