/* Frame layer: wire = COBS(body || crc16_le(body)) || 0x00, body = type seq:u16le payload. */
#ifndef BATAK_FRAME_H
#define BATAK_FRAME_H
#include <stdint.h>

#define FRAME_MAX_BODY 60
#define FRAME_MIN_RAW 5                      /* type + seq + crc */
#define FRAME_MAX_RAW (FRAME_MAX_BODY + 2)
#define FRAME_MAX_ENC (FRAME_MAX_RAW + 2)    /* COBS adds 1 byte per 254, plus one */
#define FRAME_MAX_WIRE (FRAME_MAX_ENC + 1)   /* and the delimiter */

/* Why a chunk between delimiters was rejected (the counters the board keeps). */
enum frame_err { FERR_NONE = 0, FERR_COBS, FERR_SHORT, FERR_LONG, FERR_CRC, FERR_OVERFLOW };

/* Encode a body into wire bytes (delimiter included); returns the length or 0. */
uint8_t frame_encode(const uint8_t *body, uint8_t n, uint8_t *wire, uint8_t cap);

/* Stream decoder with a bounded buffer: a chunk longer than any valid frame is
 * discarded up to the next delimiter and counted once, so noise never blocks the
 * frame that follows it. */
typedef struct {
    uint8_t buf[FRAME_MAX_ENC];
    uint8_t len;
    uint8_t overflow;
    uint8_t body[FRAME_MAX_ENC]; /* room for one byte too many, to tell "long" from "cobs" */
} frame_decoder_t;

void frame_decoder_init(frame_decoder_t *d);
/* Feed one byte. Returns 1 with *body_len set when a CRC-valid body is in d->body,
 * -1 with *err set when a chunk was rejected, 0 otherwise. */
int8_t frame_decoder_feed(frame_decoder_t *d, uint8_t byte, uint8_t *body_len, uint8_t *err);
#endif
