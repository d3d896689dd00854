/* Host unit tests of the firmware's protocol logic (cobs, crc16, frames, proto). */
#include <stdint.h>
#include <string.h>
#include "tinytest.h"
#include "cobs.h"
#include "crc16.h"
#include "frame.h"
#include "proto.h"

static int hexbytes(const char *s, uint8_t *out)
{
    int n = 0;
    unsigned v;
    while (sscanf(s, "%2x", &v) == 1) {
        out[n++] = (uint8_t)v;
        s += 2;
        while (*s == ' ') s++;
    }
    return n;
}

/* PROTOCOL.md section 6: body, crc, wire. */
static const char *EXAMPLES[][3] = {
    {"01 01 00 01 e8 03 64 00", "fb4a", "03 01 01 05 01 e8 03 64 03 4a fb 00"},
    {"02 02 00 02", "278a", "03 02 02 04 02 8a 27 00"},
    {"03 03 00 01 01 b0 71 0b 00", "d0a1", "03 03 03 06 01 01 b0 71 0b 03 a1 d0 00"},
    {"04 04 00", "dc98", "03 04 04 03 98 dc 00"},
    {"05 05 00 3f", "14c9", "03 05 05 04 3f c9 14 00"},
    {"06 06 00 03 28 00", "986b", "03 06 06 03 03 28 03 6b 98 00"},
    {"07 07 00", "d09b", "03 07 07 03 9b d0 00"},
    {"08 08 00 ef be ad de", "9b4a", "03 08 08 07 ef be ad de 4a 9b 00"},
    {"09 09 00", "e895", "03 09 09 03 95 e8 00"},
    {"0a 0a 00 11 00 03", "8a8c", "03 0a 0a 02 11 04 03 8c 8a 00"},
    {"81 01 00 01 01 00 00 2a 00 00 00 06 40 42 0f 00 07 00 40 e2 01 00", "dc86",
     "03 81 01 03 01 01 01 02 2a 01 01 05 06 40 42 0f 02 07 04 40 e2 01 03 86 dc 00"},
    {"82 12 00 05 00", "7e65", "03 82 12 02 05 03 65 7e 00"},
    {"83 13 00 06 00 03", "7c9b", "03 83 13 02 06 04 03 9b 7c 00"},
    {"84 14 00 01 01 d8 fe ff ff", "2e9b", "03 84 14 09 01 01 d8 fe ff ff 9b 2e 00"},
    {"85 15 00 01 d0 12 13 00", "b3ac", "03 85 15 05 01 d0 12 13 03 ac b3 00"},
    {"86 16 00 80 84 1e 00 02 3f ff 00 00 00 00 00 00 78 00 01 00", "bfe2",
     "03 86 16 04 80 84 1e 04 02 3f ff 01 01 01 01 01 02 78 02 01 03 e2 bf 00"},
    {"87 16 00 ef be ad de e4 84 1e 00 02 85 1e 00", "87f1",
     "03 87 16 08 ef be ad de e4 84 1e 04 02 85 1e 03 f1 87 00"},
    {"88 16 00 20 0b 20 00", "9fa6", "03 88 16 04 20 0b 20 03 a6 9f 00"},
    {"89 17 00 01 04 c0 c6 2d 00", "045f", "03 89 17 06 01 04 c0 c6 2d 03 5f 04 00"},
};

static void test_crc_check_value(void) { CHECK_EQ(crc16((const uint8_t *)"123456789", 9), 0x29B1); }

static void test_protocol_examples(void)
{
    for (unsigned i = 0; i < sizeof EXAMPLES / sizeof EXAMPLES[0]; i++) {
        uint8_t body[64], wire[80], want[80], got[80];
        unsigned crc;
        int n = hexbytes(EXAMPLES[i][0], body), w = hexbytes(EXAMPLES[i][2], want);
        sscanf(EXAMPLES[i][1], "%x", &crc);
        CHECK_EQ(crc16(body, (uint8_t)n), crc);
        uint8_t len = frame_encode(body, (uint8_t)n, wire, sizeof wire);
        CHECK_EQ(len, w);
        CHECK(memcmp(wire, want, (size_t)w) == 0);
        frame_decoder_t d;
        frame_decoder_init(&d);
        uint8_t blen = 0, err = 0;
        int r = 0;
        for (int k = 0; k < w; k++)
            r = frame_decoder_feed(&d, want[k], &blen, &err);
        CHECK_EQ(r, 1);
        CHECK_EQ(blen, n);
        CHECK(memcmp(d.body, body, (size_t)n) == 0);
        (void)got;
    }
}

static void test_cobs_rejects(void)
{
    uint8_t out[8];
    const uint8_t bad1[] = {0x05, 0x01};  /* code runs past the end */
    const uint8_t bad2[] = {0x02, 0x00};  /* a zero inside */
    CHECK_EQ(cobs_decode(bad1, 2, out, 8), -1);
    CHECK_EQ(cobs_decode(bad2, 2, out, 8), -1);
    const uint8_t ok[] = {0x01, 0x01};
    CHECK_EQ(cobs_decode(ok, 2, out, 8), 1);
    CHECK_EQ(out[0], 0);
}

/* ---------------------------------------------------------- proto fixture */
static uint8_t out[8192];
static size_t out_len;
static uint8_t fake_leds, fake_room = 1;
static int fake_armed_target = -1;
static uint32_t fake_armed_at;
static void f_leds(void *c, uint8_t m) { (void)c; fake_leds = m; }
static void f_arm(void *c, uint8_t t, uint32_t at) { (void)c; fake_armed_target = t; fake_armed_at = at; }
static void f_cancel(void *c) { (void)c; fake_armed_target = -1; }
static uint8_t f_tx(void *c, const uint8_t *w, uint8_t n)
{
    (void)c;
    if (!fake_room || out_len + n > sizeof out) return 0;
    memcpy(out + out_len, w, n);
    out_len += n;
    return 1;
}
static board_t B;
static const board_hal_t HAL = {f_leds, f_arm, f_cancel, f_tx, 0};

typedef struct { uint8_t body[64]; uint8_t n; } rx_frame_t;
static rx_frame_t frames[256];
static int n_frames;

/* Decode everything the board sent since the last call. */
static void take(void)
{
    frame_decoder_t d;
    frame_decoder_init(&d);
    n_frames = 0;
    for (size_t i = 0; i < out_len; i++) {
        uint8_t n = 0, e = 0;
        if (frame_decoder_feed(&d, out[i], &n, &e) == 1 && n_frames < 256) {
            memcpy(frames[n_frames].body, d.body, n);
            frames[n_frames++].n = n;
        }
    }
    out_len = 0;
}
static uint16_t fseq(int i) { return (uint16_t)(frames[i].body[1] | frames[i].body[2] << 8); }
static uint32_t u32(const uint8_t *p) { return p[0] | p[1] << 8 | p[2] << 16 | (uint32_t)p[3] << 24; }

static void host_send(const uint8_t *body, uint8_t n, uint32_t now)
{
    uint8_t wire[80];
    uint8_t len = frame_encode(body, n, wire, sizeof wire);
    for (uint8_t i = 0; i < len; i++)
        board_rx_byte(&B, wire[i], now);
}
static void hello(uint16_t seq, uint16_t wd, uint16_t hb, uint32_t now)
{
    uint8_t b[] = {T_HELLO, (uint8_t)seq, (uint8_t)(seq >> 8), 1, (uint8_t)wd, (uint8_t)(wd >> 8),
                   (uint8_t)hb, (uint8_t)(hb >> 8)};
    host_send(b, sizeof b, now);
}
static void cmd1(uint8_t type, uint16_t seq, uint8_t arg, uint32_t now)
{
    uint8_t b[] = {type, (uint8_t)seq, (uint8_t)(seq >> 8), arg};
    host_send(b, sizeof b, now);
}
static void schedule(uint16_t seq, uint8_t target, uint8_t mode, uint32_t t, uint32_t now)
{
    uint8_t b[] = {T_SCHEDULE_ONSET, (uint8_t)seq, (uint8_t)(seq >> 8), target, mode,
                   (uint8_t)t, (uint8_t)(t >> 8), (uint8_t)(t >> 16), (uint8_t)(t >> 24)};
    host_send(b, sizeof b, now);
}
static void reset_board(uint16_t boots)
{
    out_len = 0;
    fake_room = 1;
    board_init(&B, &HAL, 42, boots);
}

static void test_hello_reply(void)
{
    reset_board(7);
    hello(1, 1000, 100, 123456);
    take();
    CHECK_EQ(n_frames, 2);  /* the boot heartbeat at 100 ms (seq 0), then the reply (seq 1) */
    CHECK_EQ(frames[0].body[0], T_HEARTBEAT);
    CHECK_EQ(fseq(0), 0);
    CHECK_EQ(frames[1].body[0], T_HELLO_REPLY);
    CHECK_EQ(fseq(1), 1);
    const uint8_t *p = frames[1].body + 3;
    CHECK_EQ(p[0], 1);
    CHECK_EQ(u32(p + 4), 42);
    CHECK_EQ(p[8], 6);
    CHECK_EQ(u32(p + 9), 1000000);
    CHECK_EQ(p[13] | p[14] << 8, 7);
    CHECK_EQ(u32(p + 15), 123456);
}

static void test_not_ready_and_dedup(void)
{
    reset_board(1);
    cmd1(T_SET_LEDS, 5, 1, 10);
    take();
    CHECK_EQ(frames[0].body[0], T_NACK);
    CHECK_EQ(frames[0].body[5], NACK_NOT_READY);
    hello(6, 0, 0, 20);
    cmd1(T_SET_LEDS, 7, 2, 30);
    CHECK_EQ(fake_leds, 2);
    cmd1(T_SET_LEDS, 8, 0x40, 30);  /* bit 6: no such target */
    cmd1(T_SET_LEDS, 8, 0x01, 30);  /* same seq: answered again, not executed */
    take();
    CHECK_EQ(n_frames, 4);
    CHECK_EQ(frames[1].body[0], T_ACK);
    CHECK_EQ(frames[2].body[0], T_NACK);
    CHECK_EQ(frames[2].body[5], NACK_BAD_TARGET);
    CHECK_EQ(frames[3].body[0], T_NACK);
    CHECK_EQ(fake_leds, 2);
    CHECK_EQ(fseq(3), 5);  /* the board sequence counts on: 1 was the NOT_READY */
}

static void test_onset_modes(void)
{
    reset_board(1);
    hello(1, 0, 0, 1000);
    schedule(2, 1, MODE_AFTER_NOW, 500000, 2000);
    CHECK_EQ(fake_armed_target, 1);
    CHECK_EQ(fake_armed_at, 502000);
    schedule(3, 2, MODE_AT, 100, 3000);  /* in the past: now */
    CHECK_EQ(fake_armed_at, 3000);
    schedule(4, 9, MODE_AT, 100, 3000);
    schedule(5, 1, 7, 100, 3000);
    board_onset_fired(&B, 2, 3001);
    CHECK_EQ(fake_leds, 4);
    /* AFTER_HIT: from the last hit of an armed target */
    cmd1(T_ARM, 6, 0x3F, 4000);
    board_switch(&B, 0, SRC_BUTTON, 1, 5000);
    schedule(7, 3, MODE_AFTER_HIT, 750000, 6000);
    CHECK_EQ(fake_armed_at, 755000);
    take();
    int onset = -1, hit = -1, nacks = 0;
    for (int i = 0; i < n_frames; i++) {
        if (frames[i].body[0] == T_ONSET) onset = i;
        if (frames[i].body[0] == T_HIT) hit = i;
        if (frames[i].body[0] == T_NACK) nacks++;
    }
    CHECK(onset >= 0 && u32(frames[onset].body + 4) == 3001);
    CHECK(hit >= 0 && u32(frames[hit].body + 5) == 5000);
    CHECK_EQ(nacks, 2);
}

static void test_hits_debounce_and_stuck(void)
{
    reset_board(1);
    hello(1, 0, 0, 0);
    cmd1(T_ARM, 2, 0x01, 0);
    board_switch(&B, 0, SRC_BUTTON, 1, 1000);
    board_switch(&B, 0, SRC_PROXIMITY, 1, 1500);  /* same hit */
    board_switch(&B, 0, SRC_BUTTON, 0, 1600);     /* bounce */
    board_switch(&B, 0, SRC_BUTTON, 1, 1700);
    board_switch(&B, 0, SRC_BUTTON, 0, 3000);
    board_switch(&B, 0, SRC_PROXIMITY, 0, 3000);
    board_switch(&B, 0, SRC_BUTTON, 1, 3000 + 19999);  /* within debounce */
    board_switch(&B, 0, SRC_BUTTON, 0, 3000 + 20000);
    board_switch(&B, 0, SRC_PROXIMITY, 1, 3000 + 40001);  /* open for 20 ms: a new hit */
    board_switch(&B, 1, SRC_BUTTON, 1, 50000);  /* disarmed */
    board_switch(&B, 1, SRC_BUTTON, 0, 60000);
    take();
    int hits = 0;
    for (int i = 0; i < n_frames; i++)
        if (frames[i].body[0] == T_HIT) {
            hits++;
            if (hits == 1) CHECK_EQ(u32(frames[i].body + 5), 1000);
            if (hits == 2) { CHECK_EQ(frames[i].body[4], SRC_PROXIMITY); CHECK_EQ(u32(frames[i].body + 5), 43001); }
        }
    CHECK_EQ(hits, 2);
    /* proximity held 5 s: stuck (at 5 s exactly, not before), suppressed, released */
    board_poll(&B, 43001 + 5000000 - 1);
    take();
    CHECK_EQ(n_frames, 0);
    board_poll(&B, 43001 + 5000000);
    board_switch(&B, 0, SRC_PROXIMITY, 0, 43001 + 6000000);
    take();
    CHECK_EQ(n_frames, 2);
    CHECK_EQ(frames[0].body[0], T_FAULT);
    CHECK_EQ(frames[0].body[3], FAULT_STUCK_SWITCH);
    CHECK_EQ(u32(frames[0].body + 5), 43001 + 5000000);
    CHECK_EQ(frames[1].body[3], FAULT_SWITCH_RELEASED);
}

static void test_watchdog_and_heartbeat(void)
{
    reset_board(1);
    hello(1, 200, 100, 0);
    cmd1(T_SET_LEDS, 2, 3, 0);
    cmd1(T_ARM, 3, 3, 0);
    schedule(4, 1, MODE_AFTER_NOW, 1000000, 0);
    take();
    board_poll(&B, 100000);
    board_poll(&B, 250000);
    take();
    CHECK_EQ(n_frames, 3);  /* heartbeat 100 ms, watchdog at 200 ms, heartbeat 200 ms */
    CHECK_EQ(frames[0].body[0], T_HEARTBEAT);
    CHECK_EQ(fseq(0), 4);   /* repeats the last sequenced seq */
    CHECK_EQ(frames[1].body[0], T_FAULT);
    CHECK_EQ(frames[1].body[3], FAULT_WATCHDOG);
    CHECK_EQ(u32(frames[1].body + 5), 200000);
    CHECK_EQ(u32(frames[2].body + 3), 250000);  /* stamped when sent, not when due */
    CHECK_EQ(fake_leds, 0);
    CHECK_EQ(fake_armed_target, -1);
    CHECK_EQ(B.armed, 0);
    uint8_t hb[] = {T_HOST_HEARTBEAT, 5, 0};
    host_send(hb, 3, 260000);
    uint8_t st[] = {T_STATUS_REQUEST, 6, 0};
    host_send(st, 3, 260000);
    take();
    CHECK_EQ(frames[0].body[3], FAULT_HOST_RETURNED);
    CHECK_EQ(frames[1].body[0], T_STATUS);
    CHECK_EQ(frames[1].body[3 + 11] & 1, 1);
}

static void test_resend_and_gone(void)
{
    reset_board(1);
    hello(1, 0, 0, 0);
    for (int i = 0; i < 70; i++)
        cmd1(T_ARM, (uint16_t)(2 + i), 0, 0);  /* board seqs 2..71 */
    take();
    uint8_t rs[] = {T_RESEND, 100, 0, 10, 0, 3};  /* seqs 10..12 */
    host_send(rs, sizeof rs, 0);
    take();
    CHECK_EQ(n_frames, 3);
    CHECK_EQ(fseq(0), 10);
    CHECK_EQ(fseq(2), 12);
    uint8_t gone[] = {T_RESEND, 101, 0, 2, 0, 1};  /* seq 2 left the 64-frame ring */
    host_send(gone, sizeof gone, 0);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(frames[0].body[0], T_NACK);
    CHECK_EQ(frames[0].body[5], NACK_GONE);
    /* a full TX buffer loses a frame on the wire, not from the ring */
    fake_room = 0;
    cmd1(T_ARM, 200, 0, 0);
    fake_room = 1;
    uint16_t lost = B.seq;
    uint8_t rs2[] = {T_RESEND, 201, 0, (uint8_t)lost, (uint8_t)(lost >> 8), 1};
    host_send(rs2, sizeof rs2, 0);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(fseq(0), lost);
    CHECK_EQ(frames[0].body[0], T_ACK);
}

/* PROTOCOL.md section 3: per frame, then one NACK(GONE); count outside 1..64 is BAD_ARG. */
static void test_resend_partly_gone_and_bad_counts(void)
{
    reset_board(1);
    hello(1, 0, 0, 0);
    for (int i = 0; i < 70; i++)
        cmd1(T_ARM, (uint16_t)(2 + i), 0, 0);  /* board seqs 2..71; the ring holds 8..71 */
    take();
    uint8_t rs[] = {T_RESEND, 100, 0, 4, 0, 8};  /* seqs 4..11: 4..7 gone, 8..11 held */
    host_send(rs, sizeof rs, 0);
    take();
    CHECK_EQ(n_frames, 5);
    CHECK_EQ(fseq(0), 8);
    CHECK_EQ(fseq(3), 11);
    CHECK_EQ(frames[4].body[0], T_NACK);
    CHECK_EQ(frames[4].body[3] | frames[4].body[4] << 8, 100);
    CHECK_EQ(frames[4].body[5], NACK_GONE);
    uint8_t zero[] = {T_RESEND, 101, 0, 10, 0, 0};
    uint8_t many[] = {T_RESEND, 102, 0, 10, 0, 65};
    host_send(zero, sizeof zero, 0);
    host_send(many, sizeof many, 0);
    take();
    CHECK_EQ(n_frames, 2);
    CHECK_EQ(frames[0].body[5], NACK_BAD_ARG);
    CHECK_EQ(frames[1].body[5], NACK_BAD_ARG);
}

/* Heartbeats from boot at the default period, before any HELLO. */
static void test_heartbeat_before_hello(void)
{
    reset_board(1);
    board_poll(&B, 99999);
    take();
    CHECK_EQ(n_frames, 0);
    board_poll(&B, 100003);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(frames[0].body[0], T_HEARTBEAT);
    CHECK_EQ(fseq(0), 0);  /* no sequenced frame yet: the first one will be seq 1 */
    CHECK_EQ(u32(frames[0].body + 3), 100003);
}

/* A board type sent to the board: NACK(BAD_TYPE), a valid frame (rx_frames, not
 * rx_errors) that feeds the watchdog; mask bits 6-7 are BAD_TARGET for ARM too. */
static void test_board_type_frame_and_mask_bits(void)
{
    reset_board(1);
    hello(1, 200, 0, 0);
    take();
    uint16_t frames0 = B.rx_frames, errors0 = B.rx_errors;
    uint8_t boardtype[] = {T_HEARTBEAT, 2, 0, 1, 2, 3, 4};
    host_send(boardtype, sizeof boardtype, 150000);
    CHECK_EQ(B.rx_frames, frames0 + 1);
    CHECK_EQ(B.rx_errors, errors0);
    board_poll(&B, 349999);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(frames[0].body[5], NACK_BAD_TYPE);
    board_poll(&B, 350000);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(frames[0].body[3], FAULT_WATCHDOG);
    hello(3, 0, 0, 360000);
    cmd1(T_ARM, 4, 0x80, 360000);
    take();
    CHECK_EQ(n_frames, 3);  /* HOST_RETURNED, HELLO_REPLY, the NACK */
    CHECK_EQ(frames[2].body[0], T_NACK);
    CHECK_EQ(frames[2].body[5], NACK_BAD_TARGET);
    CHECK_EQ(B.armed, 0);
}

static void test_malformed_counted(void)
{
    reset_board(1);
    const uint8_t noise[] = {0x00, 0x05, 0x11, 0x00, 0x03, 0x01, 0x00, 0x00};
    for (unsigned i = 0; i < sizeof noise; i++) board_rx_byte(&B, noise[i], 0);
    uint8_t wire[80];
    uint8_t body[] = {T_PING, 1, 0, 1, 2, 3, 4};
    uint8_t len = frame_encode(body, sizeof body, wire, sizeof wire);
    wire[5] ^= 0x40;  /* corrupt a payload byte: CRC fails */
    for (uint8_t i = 0; i < len; i++) board_rx_byte(&B, wire[i], 0);
    for (int i = 0; i < 200; i++) board_rx_byte(&B, 0x55, 0);  /* too long */
    board_rx_byte(&B, 0, 0);
    uint8_t unk[] = {0x3F, 2, 0};
    host_send(unk, 3, 0);
    uint8_t badlen[] = {T_PING, 3, 0, 1};
    host_send(badlen, 4, 0);
    uint8_t boardtype[] = {T_ACK, 4, 0, 1, 0};
    host_send(boardtype, 5, 0);
    CHECK_EQ(B.err_crc, 1);
    CHECK_EQ(B.err_overflow, 1);
    CHECK_EQ(B.err_type, 1);
    CHECK_EQ(B.err_length, 1);
    CHECK(B.rx_errors >= 5);
    take();
    CHECK_EQ(n_frames, 1);
    CHECK_EQ(frames[0].body[0], T_NACK);
    CHECK_EQ(frames[0].body[5], NACK_BAD_TYPE);
    host_send(body, sizeof body, 77);  /* the next good frame is not disturbed */
    take();
    CHECK_EQ(frames[0].body[0], T_PONG);
    CHECK_EQ(u32(frames[0].body + 7), 77);
}

int main(void)
{
    RUN(test_crc_check_value);
    RUN(test_protocol_examples);
    RUN(test_cobs_rejects);
    RUN(test_hello_reply);
    RUN(test_not_ready_and_dedup);
    RUN(test_onset_modes);
    RUN(test_hits_debounce_and_stuck);
    RUN(test_watchdog_and_heartbeat);
    RUN(test_resend_and_gone);
    RUN(test_malformed_counted);
    RUN(test_resend_partly_gone_and_bad_counts);
    RUN(test_heartbeat_before_hello);
    RUN(test_board_type_frame_and_mask_bits);
    return TT_DONE();
}
