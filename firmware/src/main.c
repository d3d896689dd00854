/* Hardware layer of the batak board firmware (ATmega2560): time base, UART,
 * pin-change capture, timer-driven onsets, EEPROM. The protocol is in proto.c.
 *
 * Time base: Timer5 at clk/8 (0.5 us ticks), extended to 48 bits by counting
 * overflows; reported times are microseconds (ticks / 2), low 32 bits.
 * Interrupt discipline: the pin-change ISRs read the timer in their first
 * instructions (naked entry); every other ISR re-enables interrupts within ~20
 * cycles and main-loop critical sections are ~6 cycles, so an edge is stamped
 * ~13 cycles after it happens (compensated, PCINT_LATENCY_CYCLES) and at most
 * ~1.3 us late when it collides with a received byte. */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <stdint.h>

#include "pins.h"
#include "proto.h"

/* ------------------------------------------------------------------ reset */
/* After a watchdog reset the WDT stays on with its shortest timeout: turn it off
 * before the C runtime spends time clearing RAM. */
uint8_t mcusr_at_boot __attribute__((section(".noinit")));
void early_wdt_off(void) __attribute__((naked, used, section(".init3")));
void early_wdt_off(void)
{
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* -------------------------------------------------------------- time base */
static volatile uint32_t ovf_count;

/* NOBLOCK: interrupts are re-enabled at once so a pin edge is not held up by the
 * 32-bit increment; nothing that preempts it reads ovf_count. */
ISR(TIMER5_OVF_vect, ISR_NOBLOCK) { ovf_count++; }

typedef union {
    uint64_t v;
    struct { uint16_t lo; uint32_t mid; uint16_t hi; } __attribute__((packed)) p;
} ticks_t;

/* Compose count | overflows << 16 by bytes: a 64-bit shift is a library loop of
 * hundreds of cycles, far too long to hold interrupts off for. */
static uint64_t ticks_compose(uint32_t o, uint16_t c, uint8_t tov)
{
    ticks_t t;
    if (tov && c < 0x8000)
        o++;  /* wrapped but the overflow ISR has not run yet */
    t.p.lo = c;
    t.p.mid = o;
    t.p.hi = 0;
    return t.v;
}

/* Interrupts must already be off. */
static uint64_t ticks_now_locked(void)
{
    uint32_t o = ovf_count;
    uint16_t c = TCNT5;
    uint8_t tov = TIFR5 & _BV(TOV5);
    return ticks_compose(o, c, tov);
}

/* Lock-free but for the 16-bit count (its high byte goes through the timer's TEMP
 * register, which the pin-change ISR also uses): interrupts are off for ~6 cycles.
 * A torn read of the overflow count shows as o1 != o2 and is retried. */
static uint64_t ticks_now(void)
{
    uint32_t o1, o2;
    uint16_t c;
    uint8_t tov;
    do {
        o1 = ovf_count;
        uint8_t s = SREG;
        cli();
        c = TCNT5;
        SREG = s;
        tov = TIFR5 & _BV(TOV5);
        o2 = ovf_count;
    } while (o1 != o2);
    return ticks_compose(o1, c, tov);
}

static uint32_t now_us(void) { return (uint32_t)(ticks_now() >> 1); }

static void timebase_init(void)
{
    /* Hold both prescalers, configure, zero, release: Timer4 and Timer5 tick in
     * lockstep, so Timer4's compare channels run on the same time base. */
    GTCCR = _BV(TSM) | _BV(PSRSYNC);
    TCCR4A = 0;
    TCCR5A = 0;
    TCNT4 = 0;
    TCNT5 = 0;
    TCCR4B = _BV(CS41);  /* clk/8 */
    TCCR5B = _BV(CS51);
    TIFR5 = _BV(TOV5);
    TIMSK5 = _BV(TOIE5);
    GTCCR = 0;
}

/* ------------------------------------------------------------------- UART */
#define RX_SIZE 128
#define TX_SIZE 256
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint16_t rx_lost;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;  /* TX_SIZE 256: uint8 indices wrap by themselves */

/* The receive interrupt is level-triggered, so it cannot simply re-enable
 * interrupts on entry: a naked head masks its own source (RXCIE0) and
 * jumps to a C tail that runs with interrupts on, so a pin edge waits at most
 * ~20 cycles behind a UART byte. The tail unmasks the source when done. */
#define MASK_AND_JUMP(bitmask, tail)                                  \
    __asm__ __volatile__("push r24\n\t"                              \
                         "in r24, __SREG__\n\t"                      \
                         "push r24\n\t"                              \
                         "lds r24, %[ucsrb]\n\t"                     \
                         "andi r24, %[keep]\n\t"                     \
                         "sts %[ucsrb], r24\n\t"                     \
                         "pop r24\n\t"                               \
                         "out __SREG__, r24\n\t"                     \
                         "pop r24\n\t"                               \
                         "jmp " #tail "\n\t"                         \
                         ::[ucsrb] "i"(_SFR_MEM_ADDR(UCSR0B)), [keep] "M"(0xFF & ~(bitmask)))

void __vector_usart0_rx_tail(void) __attribute__((interrupt, used));
void __vector_usart0_rx_tail(void)
{
    uint8_t c = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (next == rx_tail) {
        rx_lost++;  /* reported as FAULT(RX_OVERFLOW); the decoder resyncs at the next 0x00 */
    } else {
        rx_buf[rx_head] = c;
        rx_head = next;
    }
    cli();
    UCSR0B |= _BV(RXCIE0);
}

/* Transmit on TXC, not UDRE: the TXC flag clears itself when its vector runs, so
 * the handler can re-enable interrupts at once (NOBLOCK, ~9 cycles with interrupts
 * off) where a level-triggered UDRE handler must mask itself first (~20). The cost
 * is a gap of a few cycles between bytes. */
static volatile uint8_t tx_busy;
ISR(USART0_TX_vect, ISR_NOBLOCK)
{
    if (tx_tail == tx_head) {
        tx_busy = 0;
        return;
    }
    UDR0 = tx_buf[tx_tail++];
}

ISR(USART0_RX_vect, ISR_NAKED) { MASK_AND_JUMP(_BV(RXCIE0), __vector_usart0_rx_tail); }

static void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU_HZ / (8UL * BAUD)) - 1); /* 16: 117647 baud, -2.1 %, as Arduino */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);                 /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0) | _BV(TXCIE0);
}

static uint8_t hal_tx(void *ctx, const uint8_t *wire, uint8_t n)
{
    (void)ctx;
    uint8_t used = (uint8_t)(tx_head - tx_tail);
    if ((uint16_t)used + n > TX_SIZE - 1)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        tx_buf[(uint8_t)(tx_head + i)] = wire[i];
    uint8_t s = SREG;
    cli();
    tx_head = (uint8_t)(tx_head + n);
    if (!tx_busy) {  /* idle line: start it; TXC carries on from there */
        tx_busy = 1;
        UDR0 = tx_buf[tx_tail++];
    }
    SREG = s;
    return 1;
}

/* ------------------------------------------------------ pin-change capture */
typedef struct {
    uint16_t tcnt;   /* TCNT5 read first thing in the ISR */
    uint8_t port;    /* 0 buttons, 1 proximity */
    uint8_t pins;
} capture_t;
#define CAP_SIZE 32
static volatile capture_t cap_buf[CAP_SIZE];
static volatile uint8_t cap_head, cap_tail;
static volatile uint8_t cap_lost;

static inline void cap_push(uint16_t tcnt, uint8_t port, uint8_t pins)
{
    uint8_t next = (uint8_t)((cap_head + 1) & (CAP_SIZE - 1));
    if (next == cap_tail) {
        cap_lost = 1;  /* a bounce storm: the main loop resyncs from the pins */
        return;
    }
    cap_buf[cap_head].tcnt = tcnt;
    cap_buf[cap_head].port = port;
    cap_buf[cap_head].pins = pins;
    cap_head = next;
}

/* The stamp is the first thing done: a naked entry saves one register, reads
 * TCNT5 (low byte first: that latches the high byte) into cap_stamp and only then
 * jumps to the C part, whose prologue would otherwise delay the read by ~25 cycles.
 * The 16-bit count is extended to 48 bits by the main loop (within 32 ms), so these
 * ISRs never touch the overflow counter. */
volatile uint16_t cap_stamp;
#define STAMP_AND_JUMP(tail)                                          \
    __asm__ __volatile__("push r24\n\t"                              \
                         "lds r24, %[lo]\n\t"                        \
                         "sts cap_stamp, r24\n\t"                    \
                         "lds r24, %[hi]\n\t"                        \
                         "sts cap_stamp+1, r24\n\t"                  \
                         "pop r24\n\t"                               \
                         "jmp " #tail "\n\t"                         \
                         ::[lo] "i"(_SFR_MEM_ADDR(TCNT5L)), [hi] "i"(_SFR_MEM_ADDR(TCNT5H)))

/* The C halves: ordinary interrupt handlers (they end in reti), entered by jmp. */
void __vector_pcint0_tail(void) __attribute__((signal, used));
void __vector_pcint0_tail(void) { cap_push(cap_stamp, 0, BUTTON_PIN); }
void __vector_pcint2_tail(void) __attribute__((signal, used));
void __vector_pcint2_tail(void) { cap_push(cap_stamp, 1, PROX_PIN); }

ISR(PCINT0_vect, ISR_NAKED) { STAMP_AND_JUMP(__vector_pcint0_tail); }
ISR(PCINT2_vect, ISR_NAKED) { STAMP_AND_JUMP(__vector_pcint2_tail); }

static uint8_t last_pins[2];

static void inputs_init(void)
{
    BUTTON_DDR &= (uint8_t)~(INPUT_MASK << BUTTON_SHIFT);
    BUTTON_PORT |= (uint8_t)(INPUT_MASK << BUTTON_SHIFT);  /* pull-ups */
    PROX_DDR &= (uint8_t)~(INPUT_MASK << PROX_SHIFT);
    PROX_PORT |= (uint8_t)(INPUT_MASK << PROX_SHIFT);
    for (volatile uint8_t i = 0; i < 50; i++)
        ;  /* let the pull-ups charge the lines */
    last_pins[0] = BUTTON_PIN;
    last_pins[1] = PROX_PIN;
    BUTTON_PCMSK = (uint8_t)(INPUT_MASK << BUTTON_SHIFT);
    PROX_PCMSK = (uint8_t)(INPUT_MASK << PROX_SHIFT);
    PCIFR = _BV(BUTTON_PCIE) | _BV(PROX_PCIE);
    PCICR = _BV(BUTTON_PCIE) | _BV(PROX_PCIE);
}

/* Edge time in us from a capture: the best estimate of the edge's cycle (the
 * middle of the tick, minus the ISR latency), rounded to the nearest us. */
static uint32_t capture_us(uint16_t tcnt)
{
    uint64_t now = ticks_now();
    uint64_t t = now - (uint16_t)((uint16_t)now - tcnt);
    uint64_t cycles = t * 8 + 4 - PCINT_LATENCY_CYCLES;
    return (uint32_t)((cycles + 8) >> 4);
}

static void edges(board_t *b, uint8_t port, uint8_t pins, uint32_t t)
{
    uint8_t shift = port ? PROX_SHIFT : BUTTON_SHIFT;
    uint8_t changed = (uint8_t)((pins ^ last_pins[port]) >> shift) & INPUT_MASK;
    uint8_t now_closed = (uint8_t)(~pins >> shift) & INPUT_MASK;  /* active low */
    last_pins[port] = pins;
    for (uint8_t i = 0; i < N_TARGETS; i++)
        if (changed & (1 << i))
            board_switch(b, i, port ? SRC_PROXIMITY : SRC_BUTTON, (now_closed >> i) & 1, t);
}

static void inputs_poll(board_t *b)
{
    while (cap_tail != cap_head) {
        capture_t c;
        c.tcnt = cap_buf[cap_tail].tcnt;
        c.port = cap_buf[cap_tail].port;
        c.pins = cap_buf[cap_tail].pins;
        cap_tail = (uint8_t)((cap_tail + 1) & (CAP_SIZE - 1));
        edges(b, c.port, c.pins, capture_us(c.tcnt));
    }
    if (cap_lost) {
        cap_lost = 0;
        uint32_t t = now_us();  /* lost edges: take the pins as they are now */
        edges(b, 0, BUTTON_PIN, t);
        edges(b, 1, PROX_PIN, t);
    }
}

/* ------------------------------------------------------------ LEDs/onsets */
typedef struct {
    volatile uint8_t *port;
    uint8_t bit;
    volatile uint8_t *tccra, *tccrc;
    volatile uint16_t *ocr;
    volatile uint8_t *timsk, *tifr;
    uint8_t com_shift;  /* COMnx1:0 position in TCCRnA */
    uint8_t ch;         /* OCIEnx/OCFnx bit, FOCnx is bit 7 - (ch - 1) */
} led_hw_t;
static const led_hw_t LED[N_TARGETS] = LED_TABLE;

enum { ON_IDLE, ON_WAITING, ON_ENGAGED, ON_FIRED, ON_HW_FIRED };
static volatile uint8_t on_target = NO_TARGET, on_state = ON_IDLE;
static volatile uint64_t on_at;        /* ticks, on a whole microsecond */
static volatile uint64_t on_fired_at;
static uint8_t led_mask;               /* what proto asked for */
#define ENGAGE_MARGIN_TICKS 32         /* closer than 16 us: switch in software */

static void com_release(const led_hw_t *h) { *h->tccra &= (uint8_t)~(3 << h->com_shift); }

/* Hand the pin to the compare unit, set-on-match, with the OC latch forced low
 * first (it may still be high from the previous onset). */
static void com_engage(const led_hw_t *h)
{
    uint8_t a = (uint8_t)(*h->tccra & ~(3 << h->com_shift));
    *h->tccra = (uint8_t)(a | (2 << h->com_shift));      /* clear on match */
    *h->tccrc = (uint8_t)_BV(8 - h->ch);                  /* FOCnx: latch <- 0 */
    *h->tccra = (uint8_t)(a | (3 << h->com_shift));      /* set on match */
}

static inline void onset_isr(uint8_t i)
{
    const led_hw_t *h = &LED[i];
    *h->timsk &= (uint8_t)~_BV(h->ch);
    *h->port |= _BV(h->bit);  /* the pin stays on when the compare unit lets go */
    com_release(h);
    on_state = ON_HW_FIRED;   /* the hardware switched at exactly on_at */
}
ISR(TIMER5_COMPA_vect) { onset_isr(0); }
ISR(TIMER5_COMPB_vect) { onset_isr(1); }
ISR(TIMER5_COMPC_vect) { onset_isr(2); }
ISR(TIMER4_COMPA_vect) { onset_isr(3); }
ISR(TIMER4_COMPB_vect) { onset_isr(4); }
ISR(TIMER4_COMPC_vect) { onset_isr(5); }

static void onset_stop_locked(void)
{
    if (on_target != NO_TARGET) {
        const led_hw_t *h = &LED[on_target];
        *h->timsk &= (uint8_t)~_BV(h->ch);
        com_release(h);
        if ((on_state == ON_FIRED || on_state == ON_HW_FIRED) && !(led_mask >> on_target & 1))
            *h->port &= (uint8_t)~_BV(h->bit);  /* fired but never reported: undo */
    }
    on_target = NO_TARGET;
    on_state = ON_IDLE;
}

static void hal_leds(void *ctx, uint8_t mask)
{
    (void)ctx;
    led_mask = mask;
    for (uint8_t i = 0; i < N_TARGETS; i++) {
        const led_hw_t *h = &LED[i];
        uint8_t on = (mask >> i) & 1;
        uint8_t s = SREG;
        cli();  /* one LED at a time: the port read-modify-write races the compare ISR */
        if (on)
            *h->port |= _BV(h->bit);
        else
            *h->port &= (uint8_t)~_BV(h->bit);
        if (i == on_target && on_state == ON_ENGAGED) {
            if (on)
                com_release(h);  /* already on: the onset only has to be reported */
            else
                com_engage(h);
        }
        SREG = s;
    }
}

static void hal_onset_cancel(void *ctx)
{
    (void)ctx;
    uint8_t s = SREG;
    cli();
    onset_stop_locked();
    SREG = s;
}

static void hal_onset_arm(void *ctx, uint8_t target, uint32_t at_us)
{
    (void)ctx;
    hal_onset_cancel(ctx);
    uint64_t now = ticks_now();
    int32_t d = (int32_t)(at_us - (uint32_t)(now >> 1));
    if (d < 0)
        d = 0;
    uint64_t at = ((now >> 1) + (uint64_t)d) << 1;
    uint8_t s = SREG;
    cli();
    on_at = at;  /* nothing reads it until on_state says WAITING */
    on_target = target;
    on_state = ON_WAITING;
    SREG = s;
}

/* Give the onset to the compare unit once it is less than half a timer period away
 * (the main loop comes by far more often than every 16 ms). */
static void onset_poll(board_t *b)
{
    if (on_state == ON_WAITING) {
        uint64_t now = ticks_now();
        int64_t d = (int64_t)(on_at - now);
        if (d <= ENGAGE_MARGIN_TICKS) {
            while ((int64_t)(on_at - ticks_now()) > 0)
                ;  /* at most 16 us */
            cli();
            if (on_state == ON_WAITING) {
                const led_hw_t *h = &LED[on_target];
                *h->port |= _BV(h->bit);
                on_fired_at = ticks_now_locked();  /* late or immediate: the real time */
                on_state = ON_FIRED;
            }
            sei();
        } else if (d < 0x8000) {
            cli();
            const led_hw_t *h = &LED[on_target];
            *h->ocr = (uint16_t)on_at;
            *h->tifr = _BV(h->ch);
            if (!(*h->port & _BV(h->bit)))
                com_engage(h);
            *h->timsk |= _BV(h->ch);
            on_state = ON_ENGAGED;
            sei();
        }
    }
    if (on_state == ON_FIRED || on_state == ON_HW_FIRED) {
        cli();
        uint8_t t = on_target;
        uint64_t at = on_state == ON_HW_FIRED ? on_at : on_fired_at;
        on_target = NO_TARGET;
        on_state = ON_IDLE;
        sei();
        board_onset_fired(b, t, (uint32_t)(at >> 1));
    }
}

/* ------------------------------------------------------------------- main */
static board_t board;

int main(void)
{
    DDRL |= LED_DDR_L;
    DDRH |= LED_DDR_H;
    PORTL &= (uint8_t)~LED_DDR_L;
    PORTH &= (uint8_t)~LED_DDR_H;

    uint16_t boots = eeprom_read_word((const uint16_t *)EEPROM_BOOT_COUNT);
    if (boots == 0xFFFF)
        boots = 0;  /* erased EEPROM: first boot */
    boots++;
    eeprom_update_word((uint16_t *)EEPROM_BOOT_COUNT, boots);
    uint32_t id = eeprom_read_dword((const uint32_t *)EEPROM_BOARD_ID);
    if (id == 0xFFFFFFFFUL)
        id = BOARD_ID_DEFAULT;

    timebase_init();
    uart_init();
    inputs_init();
    const board_hal_t hal = {hal_leds, hal_onset_arm, hal_onset_cancel, hal_tx, 0};
    board_init(&board, &hal, id, boots);
    wdt_enable(WDTO_250MS);  /* a hang resets the board; the host sees a new boot count */
    sei();

    for (;;) {
        wdt_reset();
        while (rx_tail != rx_head) {
            uint8_t c = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) & (RX_SIZE - 1));
            board_rx_byte(&board, c, now_us());
        }
        cli();
        uint16_t lost = rx_lost;
        sei();
        board_rx_overflow(&board, lost, now_us());
        inputs_poll(&board);
        onset_poll(&board);
        board_poll(&board, now_us());
    }
}
