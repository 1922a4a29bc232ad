#include "crc16.h"

uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    /* Byte-wise form of the 0x1021 polynomial division (no table: flash is small and this
     * is as fast as a table on an 8-bit core). */
    crc = (uint16_t)((crc >> 8) | (crc << 8));
    crc ^= byte;
    crc ^= (uint8_t)(crc & 0xFF) >> 4;
    crc ^= (uint16_t)(crc << 12);
    crc ^= (uint16_t)((crc & 0xFF) << 5);
    return crc;
}

uint16_t crc16(const uint8_t *data, uint8_t len)
{
    uint16_t crc = CRC16_INIT;
    while (len--)
        crc = crc16_update(crc, *data++);
    return crc;
}
