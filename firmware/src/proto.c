#include "proto.h"

#define ELAPSED(now, since) ((int32_t)((uint32_t)(now) - (uint32_t)(since)))

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void tx_body(board_t *b, const uint8_t *body, uint8_t n)
{
    uint8_t wire[FRAME_MAX_WIRE];
    uint8_t len = frame_encode(body, n, wire, sizeof wire);
    if (len == 0 || !b->hal.tx(b->hal.ctx, wire, len))
        b->tx_dropped++;  /* a sequenced frame stays in the ring: the host's RESEND gets it */
}

/* Send a board message; sequenced ones take the next seq and enter the ring. */
static void send(board_t *b, uint8_t type, const uint8_t *payload, uint8_t n)
{
    uint8_t body[RING_BODY_MAX];
    uint8_t sequenced = !(type == T_PONG || type == T_HEARTBEAT);
    if (sequenced)
        b->seq++;
    body[0] = type;
    put16(body + 1, b->seq);
    for (uint8_t i = 0; i < n; i++)
        body[3 + i] = payload[i];
    n = (uint8_t)(n + 3);
    if (sequenced) {
        uint8_t slot = (uint8_t)(b->seq & (RING_SIZE - 1));
        for (uint8_t i = 0; i < n; i++)
            b->ring[slot][i] = body[i];
        b->ring_len[slot] = n;
        if (b->ring_count < RING_SIZE)
            b->ring_count++;
        else
            b->ring_wrapped = 1;
    }
    tx_body(b, body, n);
}

static void send_ack(board_t *b, uint16_t host_seq, uint8_t code)
{
    uint8_t p[3];
    put16(p, host_seq);
    if (code == 0) {
        send(b, T_ACK, p, 2);
    } else {
        p[2] = code;
        send(b, T_NACK, p, 3);
    }
}

static void send_fault(board_t *b, uint8_t code, uint8_t target, uint32_t t)
{
    uint8_t p[6] = {code, target};
    put32(p + 2, t);
    send(b, T_FAULT, p, 6);
}

void board_init(board_t *b, const board_hal_t *hal, uint32_t board_id, uint16_t boot_count)
{
    uint8_t *raw = (uint8_t *)b;
    for (uint16_t i = 0; i < sizeof *b; i++)
        raw[i] = 0;
    b->hal = *hal;
    b->board_id = board_id;
    b->boot_count = boot_count;
    b->heartbeat_ms = DEFAULT_HEARTBEAT_MS;  /* from boot: a reset shows as a seq going back */
    b->next_heartbeat_us = DEFAULT_HEARTBEAT_MS * 1000UL;
    b->pending_target = NO_TARGET;
    for (uint8_t i = 0; i < N_TARGETS; i++)
        b->t[i].proximity_mm = DEFAULT_PROXIMITY_MM;
    frame_decoder_init(&b->dec);
    b->hal.leds(b->hal.ctx, 0);
    b->hal.onset_cancel(b->hal.ctx);
}

/* ------------------------------------------------------------------ resend */
static uint8_t in_ring(const board_t *b, uint16_t s)
{
    return (uint16_t)(b->seq - s) < b->ring_count;
}

static void pump_resend(board_t *b)
{
    while (b->resend_left) {
        uint16_t s = b->resend_next;
        if (in_ring(b, s)) {
            uint8_t slot = (uint8_t)(s & (RING_SIZE - 1));
            uint8_t wire[FRAME_MAX_WIRE];
            uint8_t len = frame_encode(b->ring[slot], b->ring_len[slot], wire, sizeof wire);
            if (!b->hal.tx(b->hal.ctx, wire, len))
                return;  /* no room now: continue from here at the next poll */
        } else {
            b->resend_gone = 1;
        }
        b->resend_next++;
        b->resend_left--;
    }
    if (b->resend_gone) {  /* after the frames still held, one NACK for those gone */
        b->resend_gone = 0;
        send_ack(b, b->resend_host_seq, NACK_GONE);
    }
}

static void do_resend(board_t *b, uint16_t host_seq, uint16_t first, uint8_t count)
{
    if (count == 0 || count > RING_SIZE) {
        send_ack(b, host_seq, NACK_BAD_ARG);
        return;
    }
    /* Byte for byte as before: the stored body re-encodes to the same wire bytes. */
    b->resend_next = first;
    b->resend_left = count;
    b->resend_gone = 0;
    b->resend_host_seq = host_seq;
    pump_resend(b);
}

/* ---------------------------------------------------------------- commands */
static uint32_t debounce_us(const target_state_t *t)
{
    /* Digital IR switches chatter while the fist leaves the edge of their range, and
     * the farther the switching point the longer that takes: the re-arm hold-off
     * grows with the set distance (never below the 20 ms of the buttons). It only
     * delays re-arming; it never moves a timestamp. */
    uint32_t us = (uint32_t)t->proximity_mm * 400UL;
    return us > DEBOUNCE_US ? us : DEBOUNCE_US;
}

static uint8_t command(board_t *b, uint8_t type, const uint8_t *p, uint32_t now)
{
    if (!b->ready)
        return NACK_NOT_READY;
    switch (type) {
    case T_SET_LEDS:
        if (p[0] >> N_TARGETS)
            return NACK_BAD_TARGET;
        b->leds = p[0];
        b->hal.leds(b->hal.ctx, b->leds);
        return 0;
    case T_SCHEDULE_ONSET: {
        uint8_t target = p[0], mode = p[1];
        uint32_t v = get32(p + 2), due;
        if (target >= N_TARGETS)
            return NACK_BAD_TARGET;
        if (mode == MODE_AT)
            due = v;
        else if (mode == MODE_AFTER_HIT)
            due = b->last_hit_us + v;
        else if (mode == MODE_AFTER_NOW)
            due = now + v;
        else
            return NACK_BAD_ARG;
        if (ELAPSED(due, now) < 0)
            due = now;  /* in the past (up to 2^31 us) means now */
        b->pending_target = target;
        b->pending_us = due;
        b->hal.onset_arm(b->hal.ctx, target, due);
        return 0;
    }
    case T_CANCEL_ONSET:
        b->pending_target = NO_TARGET;
        b->hal.onset_cancel(b->hal.ctx);
        return 0;
    case T_ARM:
        if (p[0] >> N_TARGETS)
            return NACK_BAD_TARGET;
        b->armed = p[0];
        return 0;
    case T_SET_PROXIMITY: {
        uint16_t mm = get16(p + 1);
        if (p[0] >= N_TARGETS)
            return NACK_BAD_TARGET;
        if (mm < 1 || mm > 1000)
            return NACK_BAD_ARG;
        b->t[p[0]].proximity_mm = mm;
        return 0;
    }
    }
    return NACK_BAD_TYPE;  /* not reached: dispatch only passes commands */
}

static void send_status(board_t *b, uint32_t now)
{
    uint8_t p[21], stuck = 0;
    for (uint8_t i = 0; i < N_TARGETS; i++)
        if (b->t[i].stuck)
            stuck |= (uint8_t)(1 << i);
    put32(p, now);
    p[4] = b->leds;
    p[5] = b->armed;
    p[6] = b->pending_target;
    put32(p + 7, b->pending_target == NO_TARGET ? 0 : b->pending_us);
    p[11] = (uint8_t)((b->watchdog_tripped ? STATUS_WATCHDOG_TRIPPED : 0)
                      | (b->ring_wrapped ? STATUS_RING_WRAPPED : 0));
    p[12] = stuck;
    put16(p + 13, b->rx_frames);
    put16(p + 15, b->rx_errors);
    send(b, T_STATUS, p, 17);
}

static void hello(board_t *b, const uint8_t *p, uint32_t now)
{
    uint8_t r[19];
    b->ready = 1;
    b->watchdog_ms = get16(p + 1);
    b->heartbeat_ms = get16(p + 3);
    b->next_heartbeat_us = now + (uint32_t)b->heartbeat_ms * 1000UL;
    b->watchdog_tripped = 0;
    b->have_last_cmd = 0;
    r[0] = PROTOCOL_VERSION;
    r[1] = FW_MAJOR;
    r[2] = FW_MINOR;
    r[3] = FW_PATCH;
    put32(r + 4, b->board_id);
    r[8] = N_TARGETS;
    put32(r + 9, 1000000UL);
    put16(r + 13, b->boot_count);
    put32(r + 15, now);
    send(b, T_HELLO_REPLY, r, 19);
}

/* Payload length of each type; -1 for a type this protocol does not define. */
static int8_t payload_len(uint8_t type)
{
    static const int8_t host[] = {-1, 5, 1, 6, 0, 1, 3, 0, 4, 0, 3};
    static const int8_t board[] = {-1, 19, 2, 3, 6, 5, 17, 12, 4, 6};
    if (type <= T_RESEND)
        return host[type];
    if (type >= T_HELLO_REPLY && type <= T_FAULT)
        return board[type - 0x80];
    return -1;
}

static void dispatch(board_t *b, const uint8_t *body, uint8_t n, uint32_t now)
{
    uint8_t type = body[0];
    uint16_t seq = get16(body + 1);
    const uint8_t *p = body + 3;
    int8_t want = payload_len(type);
    if (want < 0) {
        b->err_type++;
        b->rx_errors++;
        return;
    }
    if (n != 3 + want) {
        b->err_length++;
        b->rx_errors++;
        return;
    }
    b->rx_frames++;
    b->last_host_us = now;
    if (b->awaiting_host) {
        b->awaiting_host = 0;
        send_fault(b, FAULT_HOST_RETURNED, NO_TARGET, now);
    }
    switch (type) {
    case T_HELLO:
        hello(b, p, now);
        return;
    case T_PING: {
        uint8_t r[12];
        for (uint8_t i = 0; i < 4; i++)
            r[i] = p[i];
        put32(r + 4, now);
        put32(r + 8, now);
        send(b, T_PONG, r, 12);
        return;
    }
    case T_HOST_HEARTBEAT:
        return;
    case T_STATUS_REQUEST:
        send_status(b, now);
        return;
    case T_RESEND:
        do_resend(b, seq, get16(p), p[2]);
        return;
    case T_SET_LEDS:
    case T_SCHEDULE_ONSET:
    case T_CANCEL_ONSET:
    case T_ARM:
    case T_SET_PROXIMITY: {
        if (b->have_last_cmd && b->last_cmd_seq == seq) {
            send_ack(b, seq, b->last_cmd_code);  /* a resent command: answer again, do not redo */
            return;
        }
        uint8_t code = command(b, type, p, now);
        b->have_last_cmd = 1;
        b->last_cmd_seq = seq;
        b->last_cmd_code = code;
        send_ack(b, seq, code);
        return;
    }
    default:
        send_ack(b, seq, NACK_BAD_TYPE);  /* a board type sent to the board */
    }
}

void board_rx_byte(board_t *b, uint8_t byte, uint32_t now)
{
    uint8_t n = 0, err = 0;
    int8_t r = frame_decoder_feed(&b->dec, byte, &n, &err);
    if (r > 0) {
        board_poll(b, now);
        dispatch(b, b->dec.body, n, now);
    } else if (r < 0) {
        b->rx_errors++;
        switch (err) {
        case FERR_COBS: b->err_cobs++; break;
        case FERR_SHORT: b->err_short++; break;
        case FERR_LONG: b->err_long++; break;
        case FERR_CRC: b->err_crc++; break;
        default: b->err_overflow++; break;
        }
    }
}

void board_rx_overflow(board_t *b, uint16_t total_lost, uint32_t now)
{
    if (total_lost != b->rx_overflow_reported) {
        b->rx_overflow_reported = total_lost;
        b->rx_errors++;
        send_fault(b, FAULT_RX_OVERFLOW, NO_TARGET, now);
    }
}

/* ---------------------------------------------------------------- switches */
void board_switch(board_t *b, uint8_t target, uint8_t source, uint8_t closed, uint32_t t)
{
    if (target >= N_TARGETS || (source != SRC_BUTTON && source != SRC_PROXIMITY))
        return;
    board_poll(b, t);
    target_state_t *s = &b->t[target];
    uint8_t bit = (uint8_t)(1 << (source - 1));
    if (closed) {
        if (s->closed & bit)
            return;
        s->closed |= bit;
        s->closed_since[source - 1] = t;
        if ((b->armed >> target & 1) && !s->in_hit && !s->stuck) {
            uint8_t p[6] = {target, source};
            s->in_hit = 1;
            b->last_hit_us = t;
            put32(p + 2, t);
            send(b, T_HIT, p, 6);
        } else if (!s->in_hit) {
            s->in_hit = 1;  /* a press on a disarmed target still needs a release */
        }
    } else {
        if (!(s->closed & bit))
            return;
        s->closed &= (uint8_t)~bit;
        if (!s->closed) {
            s->open_since = t;
            if (s->stuck) {
                s->stuck = 0;
                send_fault(b, FAULT_SWITCH_RELEASED, target, t);
            }
        }
    }
}

void board_onset_fired(board_t *b, uint8_t target, uint32_t t)
{
    uint8_t p[5] = {target};
    if (target != b->pending_target)
        return;  /* cancelled or replaced while the report was in flight */
    b->pending_target = NO_TARGET;
    b->leds |= (uint8_t)(1 << target);
    b->hal.leds(b->hal.ctx, b->leds);
    put32(p + 1, t);
    send(b, T_ONSET, p, 5);
}

/* ------------------------------------------------------------------- timers */
void board_poll(board_t *b, uint32_t now)
{
    if (b->ready && b->watchdog_ms && !b->awaiting_host) {
        uint32_t due = b->last_host_us + (uint32_t)b->watchdog_ms * 1000UL;
        if (ELAPSED(now, due) >= 0) {
            b->leds = 0;
            b->hal.leds(b->hal.ctx, 0);
            b->armed = 0;
            b->pending_target = NO_TARGET;
            b->hal.onset_cancel(b->hal.ctx);
            b->watchdog_tripped = 1;
            b->awaiting_host = 1;
            send_fault(b, FAULT_WATCHDOG, NO_TARGET, due);
        }
    }
    for (uint8_t i = 0; i < N_TARGETS; i++) {
        target_state_t *s = &b->t[i];
        if (s->closed && !s->stuck) {
            uint32_t since;
            if (s->closed == 3)
                since = ELAPSED(s->closed_since[0], s->closed_since[1]) < 0 ? s->closed_since[0]
                                                                            : s->closed_since[1];
            else
                since = s->closed_since[s->closed == 1 ? 0 : 1];
            if (ELAPSED(now, since) >= (int32_t)STUCK_US) {
                s->stuck = 1;
                send_fault(b, FAULT_STUCK_SWITCH, i, since + STUCK_US);
            }
        } else if (s->in_hit && !s->closed && ELAPSED(now, s->open_since) >= (int32_t)debounce_us(s)) {
            s->in_hit = 0;
        }
    }
    if (b->heartbeat_ms && ELAPSED(now, b->next_heartbeat_us) >= 0) {  /* from boot on */
        uint8_t p[4];
        uint32_t period = (uint32_t)b->heartbeat_ms * 1000UL;
        put32(p, now);  /* the board time it is sent, not the time it was due */
        send(b, T_HEARTBEAT, p, 4);
        b->next_heartbeat_us += period;
        if (ELAPSED(now, b->next_heartbeat_us) >= 0)
            b->next_heartbeat_us = now + period;  /* fell behind: do not burst */
    }
    pump_resend(b);
}
