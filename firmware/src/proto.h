/* The board's protocol state machine (PROTOCOL.md, version 1), hardware-free.
 *
 * Plain C with no allocation and fixed-size buffers; it compiles for the AVR and
 * for the host, where the unit tests drive it. The hardware layer feeds it bytes,
 * switch edges and onset reports, all stamped in board microseconds (uint32, wraps
 * every 71.6 min; every comparison is a signed 32-bit difference), and gets back
 * calls through board_hal_t. */
#ifndef BATAK_PROTO_H
#define BATAK_PROTO_H
#include <stdint.h>
#include "frame.h"

#define PROTOCOL_VERSION 1
#define FW_MAJOR 1
#define FW_MINOR 0
#define FW_PATCH 0
#define N_TARGETS 6
#define NO_TARGET 0xFF
#define RING_SIZE 64
#define RING_BODY_MAX 24        /* the largest board body (STATUS) */
#define DEBOUNCE_US 20000UL
#define STUCK_US 5000000UL
#define DEFAULT_HEARTBEAT_MS 100
#define DEFAULT_PROXIMITY_MM 50

enum { SRC_BUTTON = 1, SRC_PROXIMITY = 2 };
enum { MODE_AT = 0, MODE_AFTER_HIT = 1, MODE_AFTER_NOW = 2 };
enum { NACK_BAD_TYPE = 1, NACK_BAD_LENGTH, NACK_BAD_TARGET, NACK_BAD_ARG, NACK_GONE, NACK_NOT_READY };
enum { FAULT_STUCK_SWITCH = 1, FAULT_SWITCH_RELEASED, FAULT_WATCHDOG, FAULT_HOST_RETURNED,
       FAULT_RX_OVERFLOW };
enum { STATUS_WATCHDOG_TRIPPED = 0x01, STATUS_RING_WRAPPED = 0x02 };  /* STATUS.flags bits */
enum {
    T_HELLO = 0x01, T_SET_LEDS, T_SCHEDULE_ONSET, T_CANCEL_ONSET, T_ARM, T_SET_PROXIMITY,
    T_STATUS_REQUEST, T_PING, T_HOST_HEARTBEAT, T_RESEND,
    T_HELLO_REPLY = 0x81, T_ACK, T_NACK, T_HIT, T_ONSET, T_STATUS, T_PONG, T_HEARTBEAT, T_FAULT
};

typedef struct {
    /* LEDs on for the bits set, off for the rest. */
    void (*leds)(void *ctx, uint8_t mask);
    /* Switch target's LED on at board time at_us (a future time: the hardware
     * compare does it) and later report it with board_onset_fired. */
    void (*onset_arm)(void *ctx, uint8_t target, uint32_t at_us);
    void (*onset_cancel)(void *ctx);
    /* Queue a whole frame for the wire, or nothing (returns 0) when there is no room. */
    uint8_t (*tx)(void *ctx, const uint8_t *wire, uint8_t n);
    void *ctx;
} board_hal_t;

typedef struct {
    uint8_t closed;             /* bit 0 button, bit 1 proximity */
    uint8_t in_hit;             /* reported (or pressed while disarmed), not yet reopened */
    uint8_t stuck;
    uint32_t closed_since[2];
    uint32_t open_since;
    uint16_t proximity_mm;
} target_state_t;

typedef struct {
    board_hal_t hal;
    frame_decoder_t dec;
    uint32_t board_id;
    uint16_t boot_count;
    /* board -> host sequence and the resend ring of encoded bodies */
    uint16_t seq;               /* seq of the last sequenced frame (0 at boot) */
    uint8_t ring_len[RING_SIZE];
    uint8_t ring[RING_SIZE][RING_BODY_MAX];
    uint8_t ring_count;
    uint8_t ring_wrapped;
    /* a resend in progress, paced by the room in the transmit buffer */
    uint16_t resend_next;
    uint8_t resend_left;
    uint8_t resend_gone;        /* a requested frame was not in the ring: NACK(GONE) at the end */
    uint16_t resend_host_seq;
    /* host state */
    uint8_t ready;
    uint16_t watchdog_ms, heartbeat_ms;
    uint32_t last_host_us, next_heartbeat_us;
    uint8_t watchdog_tripped;   /* since the last HELLO (STATUS flag bit 0) */
    uint8_t awaiting_host;      /* tripped and no host frame since */
    uint8_t have_last_cmd;
    uint16_t last_cmd_seq;
    uint8_t last_cmd_code;      /* 0 ACK, else the NACK code */
    /* outputs */
    uint8_t leds, armed;
    uint8_t pending_target;     /* NO_TARGET when none */
    uint32_t pending_us;
    uint32_t last_hit_us;
    target_state_t t[N_TARGETS];
    /* counters */
    uint16_t rx_frames, rx_errors;
    uint16_t err_cobs, err_short, err_long, err_crc, err_overflow, err_type, err_length;
    uint16_t tx_dropped;        /* frames with no room in the TX buffer (sequenced ones stay resendable) */
    uint16_t rx_overflow_reported;
} board_t;

void board_init(board_t *b, const board_hal_t *hal, uint32_t board_id, uint16_t boot_count);
/* One received byte at board time now. */
void board_rx_byte(board_t *b, uint8_t byte, uint32_t now);
/* A switch edge: target 0..5, source SRC_*, closed 1/0, stamped at t (the edge). */
void board_switch(board_t *b, uint8_t target, uint8_t source, uint8_t closed, uint32_t t);
/* The hardware switched the pending onset's LED on at board time t. */
void board_onset_fired(board_t *b, uint8_t target, uint32_t t);
/* Bytes were lost in the UART receive buffer (count since boot). */
void board_rx_overflow(board_t *b, uint16_t total_lost, uint32_t now);
/* Timers: heartbeats, watchdog, debounce, stuck switches, paced resends. */
void board_poll(board_t *b, uint32_t now);
#endif
