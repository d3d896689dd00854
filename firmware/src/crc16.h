/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout). */
#ifndef BATAK_CRC16_H
#define BATAK_CRC16_H
#include <stdint.h>
uint16_t crc16_update(uint16_t crc, uint8_t byte);
uint16_t crc16(const uint8_t *data, uint8_t len);
#endif
