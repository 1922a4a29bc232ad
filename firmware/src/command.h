/* Command parser: one decoded frame in, its acknowledgement out (PROTOCOL.md). */
#ifndef COMMAND_H
#define COMMAND_H

#include <stdint.h>

#include "fw.h"

#define MAGIC_CMD 0xB1u
#define MAGIC_ACK 0xB2u
#define ACK_DUPLICATE 0x80u /* status bit: a retransmission, answered from the cache */
#define ACK_DELAY_CLAMPED 0x40u /* status bit: a FIRE's delay was raised to MIN_DELAY_TICKS */
#define ACK_HEADER 13u

enum {
    CMD_PING = 0x01,
    CMD_STATUS = 0x02,
    CMD_PRESS = 0x03,
    CMD_RELEASE = 0x04,
    CMD_FIRE = 0x05,
    CMD_CANCEL = 0x06,
    CMD_SET_LIMITS = 0x07,
    CMD_HOLD = 0x08,
};

#define STATUS_BODY 46u
#define ACK_MAX (ACK_HEADER + STATUS_BODY)

/* Handles one CRC-checked payload whose CRC field was `crc` (framer_t.crc: a retransmission
 * repeats it). Writes the ack payload (CRC not yet appended; the buffer needs ACK_MAX + 2
 * bytes) and returns its length, or 0 when the frame is not a command at all (wrong magic
 * or too short: counted as malformed, never answered). */
uint8_t cmd_handle_crc(fw_t *fw, const uint8_t *p, uint8_t len, uint16_t crc, uint8_t *ack);

#endif
