/* Consistent overhead byte stuffing, bounded: no call writes past `cap`. */
#ifndef BATAK_COBS_H
#define BATAK_COBS_H
#include <stdint.h>
/* Encode n bytes; returns the encoded length (no delimiter) or 0 if cap is too small. */
uint8_t cobs_encode(const uint8_t *in, uint8_t n, uint8_t *out, uint8_t cap);
/* Decode n bytes; returns the decoded length, or -1 for input no encoder produces
 * (a zero byte, a code running past the end) or output longer than cap. */
int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out, uint8_t cap);
#endif
