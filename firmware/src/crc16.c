#include "crc16.h"

/* Bitwise: 8 iterations a byte is ~100 cycles on the AVR, cheaper in flash than a
 * 512-byte table and fast enough for 60-byte frames at 115200 baud. */
uint16_t crc16_update(uint16_t crc, uint8_t byte)
{
    crc ^= (uint16_t)byte << 8;
    for (uint8_t i = 0; i < 8; i++)
        crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    return crc;
}

uint16_t crc16(const uint8_t *data, uint8_t len)
{
    uint16_t crc = 0xFFFF;
    while (len--)
        crc = crc16_update(crc, *data++);
    return crc;
}
