#include "cobs.h"

uint8_t cobs_encode(const uint8_t *in, uint8_t n, uint8_t *out, uint8_t cap)
{
    uint8_t o = 1, code_at = 0, code = 1;
    if (cap == 0)
        return 0;
    for (uint8_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            if (o >= cap)
                return 0;
            out[o++] = in[i];
            /* Frames are at most 62 bytes, so a 254-byte run (code 0xFF) never occurs;
             * handle it anyway so the function is a complete COBS encoder. */
            if (++code == 0xFF && i + 1 < n) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
        if (o > cap)
            return 0;
    }
    out[code_at] = code;
    return o;
}

int16_t cobs_decode(const uint8_t *in, uint8_t n, uint8_t *out, uint8_t cap)
{
    uint8_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || (uint16_t)i + code > n)
            return -1;
        for (uint8_t k = 1; k < code; k++) {
            uint8_t b = in[i + k];
            if (b == 0 || o >= cap)
                return -1;
            out[o++] = b;
        }
        i = (uint8_t)(i + code);
        if (code != 0xFF && i < n) {
            if (o >= cap)
                return -1;
            out[o++] = 0;
        }
    }
    return o;
}
