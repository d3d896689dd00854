#include "frame.h"
#include "cobs.h"
#include "crc16.h"

uint8_t frame_encode(const uint8_t *body, uint8_t n, uint8_t *wire, uint8_t cap)
{
    uint8_t raw[FRAME_MAX_RAW];
    if (n < 3 || n > FRAME_MAX_BODY || cap < 2)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        raw[i] = body[i];
    uint16_t crc = crc16(body, n);
    raw[n] = (uint8_t)crc;
    raw[n + 1] = (uint8_t)(crc >> 8);
    uint8_t len = cobs_encode(raw, (uint8_t)(n + 2), wire, (uint8_t)(cap - 1));
    if (len == 0)
        return 0;
    wire[len] = 0;
    return (uint8_t)(len + 1);
}

void frame_decoder_init(frame_decoder_t *d)
{
    d->len = 0;
    d->overflow = 0;
}

int8_t frame_decoder_feed(frame_decoder_t *d, uint8_t byte, uint8_t *body_len, uint8_t *err)
{
    if (byte != 0) {
        if (d->overflow)
            return 0;
        if (d->len >= sizeof d->buf) {
            d->overflow = 1;  /* counted once, at the delimiter that ends it */
            return 0;
        }
        d->buf[d->len++] = byte;
        return 0;
    }
    uint8_t n = d->len, ovf = d->overflow;
    d->len = 0;
    d->overflow = 0;
    if (ovf) {
        *err = FERR_OVERFLOW;
        return -1;
    }
    if (n == 0)
        return 0;  /* back-to-back delimiters: idle line or resync */
    int16_t raw = cobs_decode(d->buf, n, d->body, sizeof d->body);
    if (raw < 0) {
        *err = FERR_COBS;
        return -1;
    }
    if (raw < FRAME_MIN_RAW) {
        *err = FERR_SHORT;
        return -1;
    }
    if (raw > FRAME_MAX_RAW) {
        *err = FERR_LONG;
        return -1;
    }
    uint8_t blen = (uint8_t)(raw - 2);
    uint16_t got = (uint16_t)(d->body[blen] | (d->body[blen + 1] << 8));
    if (crc16(d->body, blen) != got) {
        *err = FERR_CRC;
        return -1;
    }
    *body_len = blen;
    return 1;
}
