/* Hardware layer of the batak board firmware (ATmega2560): time base, UART,
 * pin-change capture, timer-driven onsets, EEPROM. The protocol is in proto.c.
 *
 * Time base: Timer5 at clk/8 (0.5 us ticks), extended to 48 bits by the main loop
 * (it comes by far more often than the 32.8 ms the 16-bit count takes to wrap);
 * reported times are microseconds (ticks / 2), low 32 bits.
 *
 * Interrupt discipline: the main loop never disables interrupts, and the only
 * interrupts are the two pin-change ones and, only while a received frame is handled
 * or a frame is being sent, the UART receiver's. Every ISR keeps interrupts off for
 * at most 8 cycles at a time and lets the pin-change ISRs nest in it otherwise, so a
 * pin edge is stamped a fixed PCINT_LATENCY_CYCLES after it happens, up to
 * PCINT_WAIT_CYCLES later when it lands in one of those sections, whatever else is
 * going on. The UART is otherwise polled, onsets are switched by the timers'
 * compare units and their flags polled, and the overflow is counted by the main
 * loop. The ISRs stamp from 8-bit timer reads and touch no 16-bit timer register
 * that the main loop uses, so its Timer4/5 accesses need no critical section. */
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
typedef union {
    uint64_t v;
    struct { uint16_t lo; uint32_t mid; uint16_t hi; } __attribute__((packed)) p;
} ticks_t;

static uint16_t tb_last;   /* TCNT5 at the last ticks_now() */
static uint32_t tb_wraps;  /* overflows counted so far */

/* The 48-bit tick count. Main loop only (the ISRs never extend time): it has to be
 * called at least once a timer period (32.8 ms), and the main loop calls it
 * thousands of times as often. Composed by bytes: 64-bit shifts are library loops. */
static uint64_t ticks_now(void)
{
    uint16_t c = TCNT5;  /* no cli: no ISR uses Timer5's TEMP register */
    if (c < tb_last)
        tb_wraps++;
    tb_last = c;
    ticks_t t;
    t.p.lo = c;
    t.p.mid = tb_wraps;
    t.p.hi = 0;
    return t.v;
}

static uint32_t now_us(void) { return (uint32_t)(ticks_now() >> 1); }

/* The pin-change ISRs stamp edges with two 8-bit reads that need no critical
 * section: Timer0 (clk/8, the same 0.5 us ticks as Timer5) for the fine stamp and
 * the low byte of Timer1 (clk/1024, 64 us) for the coarse one. Nothing else reads
 * Timer0 or Timer1 after boot, and no ISR touches a 16-bit timer register that
 * the main loop uses (Timer4/5's TEMP registers), so the main loop needs no cli.
 * Offsets against Timer5, measured at boot (0 on the silicon, where the shared
 * prescaler is reset for all of them at once; simavr ignores TSM/PSRSYNC and starts
 * each timer at its TCCRnB write): */
static uint16_t t4_offset;  /* TCNT4 - TCNT5 */
static uint8_t t0_offset;   /* TCNT0 - TCNT5 (mod 256) */
static uint16_t t1_phase;   /* Timer1 counts (Timer5 ticks + t1_phase) / 128 */

static void timebase_init(void)
{
    /* Hold the prescaler (TSM), configure, zero, release: on the silicon Timer0, 1, 4
     * and 5 then tick in lockstep. In simavr the three clk/8 timers are started
     * exactly one tick (8 cycles) apart, so their ticks begin on the same cycles too
     * and the measured offsets absorb the counts. */
    GTCCR = _BV(TSM) | _BV(PSRSYNC);
    TCCR0A = 0;
    TCCR1A = 0;
    TCCR4A = 0;
    TCCR5A = 0;
    TCNT0 = 0;
    TCNT1 = 0;
    TCNT4 = 0;
    TCNT5 = 0;
    TCCR1B = _BV(CS12) | _BV(CS10);  /* clk/1024 */
    __asm__ __volatile__("sts %[t5], %[cs]\n\t"
                         "nop\n\tnop\n\tnop\n\tnop\n\tnop\n\tnop\n\t"
                         "sts %[t4], %[cs]\n\t"
                         "nop\n\tnop\n\tnop\n\tnop\n\tnop\n\tnop\n\t"
                         "out %[t0], %[cs]\n\t"
                         ::[t5] "i"(_SFR_MEM_ADDR(TCCR5B)), [t4] "i"(_SFR_MEM_ADDR(TCCR4B)),
                           [t0] "I"(_SFR_IO_ADDR(TCCR0B)),
                           [cs] "r"((uint8_t)_BV(CS51)));  /* clk/8 (CS01 == CS41 == CS51) */
    GTCCR = 0;
    /* Two Timer5 reads around the other timer's, retried until no tick boundary fell
     * between them (the loop's length varies its phase). */
    for (uint8_t i = 0;; i++) {
        uint8_t a = TCNT5L;
        uint8_t b = TCNT4L;
        uint8_t b0 = TCNT0;
        uint8_t c = TCNT5L;
        if (a == c) {
            t4_offset = (uint16_t)(int8_t)(uint8_t)(b - a);
            t0_offset = (uint8_t)(b0 - a);
            break;
        }
        for (volatile uint8_t k = 0; k < (uint8_t)(i & 7); k++)
            ;
    }
    /* Timer1's phase: wait for it to step, then read Timer5 (a few ticks late at
     * most; the coarse count only has to pick the right 128 us window). */
    uint8_t c1 = TCNT1L;
    while (TCNT1L == c1)
        ;
    uint16_t t5 = TCNT5;
    t1_phase = (uint16_t)(((uint16_t)(uint8_t)(c1 + 1) << 7) - t5) & 0x7FFF;
    tb_last = TCNT5;
}

/* ------------------------------------------------------------------- UART */
/* Transmit is polled. Receive is polled too while the main loop idles, as an
 * interrupt handler would hold a pin-change interrupt up. The receiver only holds 2
 * bytes behind its shift register (~250 us at 115200 baud), and decoding a frame,
 * dispatching it and encoding the answer takes up to ~420 us: for that work (the
 * delimiter's board_rx_byte, and whatever sends a frame) the receive interrupt is
 * enabled, and disabled again when the protocol layer returns. So a pin edge can
 * only be held up (by at most ~40 cycles) when a host byte lands while a frame is
 * being handled. A lost byte (DOR0, or a full ring) is counted and reported as
 * FAULT(RX_OVERFLOW). */
#define RX_SIZE 128
#define TX_SIZE 256
volatile uint8_t rx_buf[RX_SIZE];  /* not static: the ISR is assembly */
volatile uint8_t rx_head;  /* written by rx_take(): the ISR, or uart_poll() when it is off */
volatile uint8_t rx_tail;
volatile uint16_t rx_lost;
static uint8_t tx_buf[TX_SIZE];
static uint8_t tx_head, tx_tail;  /* TX_SIZE 256: uint8 indices wrap by themselves */

static inline void rx_take(void)
{
    uint8_t a = UCSR0A;
    uint8_t c = UDR0;  /* after UCSR0A: DOR0 belongs to this byte */
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (a & _BV(DOR0))
        rx_lost++;  /* bytes before this one were lost in the receiver */
    if (next == rx_tail) {
        rx_lost++;  /* the decoder resyncs at the next 0x00 */
    } else {
        rx_buf[rx_head] = c;
        rx_head = next;
    }
}

/* Interrupts off for 8 cycles (jmp, push, sei, and the UDR0 read in sei's shadow):
 * then pin-change ISRs may nest. Reading UDR0 clears RXC0 (the interrupt is level
 * triggered) as long as no second byte waits in the receiver, and rx_irq() empties
 * it before it enables the interrupt, bytes being 1360 cycles apart. The receiver
 * cannot overrun while the interrupt is on, so DOR0 is not looked at here. */
ISR(USART0_RX_vect, ISR_NAKED)
{
    __asm__ __volatile__("push r24\n\t"
                         "sei\n\t"
                         "lds r24, %[udr]\n\t"
                         "push r25\n\t"
                         "push r30\n\t"
                         "push r31\n\t"
                         "in r31, __SREG__\n\t"
                         "push r31\n\t"
                         "lds r30, rx_head\n\t"
                         "mov r25, r30\n\t"
                         "inc r25\n\t"
                         "andi r25, %[mask]\n\t"
                         "lds r31, rx_tail\n\t"
                         "cp r25, r31\n\t"
                         "breq 1f\n\t"
                         "ldi r31, 0\n\t"
                         "subi r30, lo8(-(rx_buf))\n\t"
                         "sbci r31, hi8(-(rx_buf))\n\t"
                         "st Z, r24\n\t"
                         "sts rx_head, r25\n\t"
                         "rjmp 2f\n"
                         "1:\n\t"
                         "lds r24, rx_lost\n\t"
                         "lds r25, rx_lost+1\n\t"
                         "adiw r24, 1\n\t"
                         "sts rx_lost, r24\n\t"
                         "sts rx_lost+1, r25\n"
                         "2:\n\t"
                         "pop r31\n\t"
                         "out __SREG__, r31\n\t"
                         "pop r31\n\t"
                         "pop r30\n\t"
                         "pop r25\n\t"
                         "pop r24\n\t"
                         "reti\n\t"
                         ::[udr] "i"(_SFR_MEM_ADDR(UDR0)), [mask] "M"(RX_SIZE - 1));
}

static void rx_irq(uint8_t on)
{
    if (on) {
        if (UCSR0B & _BV(RXCIE0))
            return;
        while (UCSR0A & _BV(RXC0))
            rx_take();  /* at most one byte left for the ISR when it comes on */
        UCSR0B |= _BV(RXCIE0);
    } else {
        UCSR0B &= (uint8_t)~_BV(RXCIE0);  /* a byte that comes now waits for uart_poll() */
    }
}

static void uart_poll(void)
{
    if (!(UCSR0B & _BV(RXCIE0)))
        while (UCSR0A & _BV(RXC0))
            rx_take();
    if (tx_tail != tx_head && (UCSR0A & _BV(UDRE0)))
        UDR0 = tx_buf[tx_tail++];
}

static void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU_HZ / (8UL * BAUD)) - 1); /* 16: 117647 baud, -2.1 %, as Arduino */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);                 /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0);
}

/* Called by the protocol layer as it sends: it is busy, so the receiver gets its
 * interrupt until the main loop is back. */
static uint8_t hal_tx(void *ctx, const uint8_t *wire, uint8_t n)
{
    (void)ctx;
    rx_irq(1);
    uint8_t used = (uint8_t)(tx_head - tx_tail);
    if ((uint16_t)used + n > TX_SIZE - 1)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        tx_buf[(uint8_t)(tx_head + i)] = wire[i];
    tx_head = (uint8_t)(tx_head + n);
    uart_poll();
    return 1;
}

/* ------------------------------------------------------ pin-change capture */
/* The pin-change ISRs nest: each keeps interrupts off only for its first 7 cycles
 * (vector jmp, push, sei and the stamp read, which sei's one-instruction shadow
 * covers) and for 6-7 cycles where it reads its port's pins and takes the next
 * capture number, together, so the captures are numbered in the order their pins
 * were read. An edge is so stamped a fixed PCINT_LATENCY_CYCLES after it happens,
 * and at most PCINT_WAIT_CYCLES later when it lands in one of those sections (of
 * the other port's ISR, of the same one re-entered, or of the UART receive ISR),
 * however many edges come together. */
typedef struct {
    uint8_t fine;    /* TCNT0 (0.5 us ticks) read first thing in the ISR */
    uint8_t coarse;  /* TCNT1L (64 us) read a little later */
    uint8_t port;    /* 0 free, 1 buttons, 2 proximity: written last */
    uint8_t pins;
} capture_t;         /* 4 bytes: the ISR below indexes it so */
#define CAP_SIZE 64  /* a power of two, at most 64 */
/* Slot (n & (CAP_SIZE - 1)) holds capture number n; CAP_SEQ counts the numbers
 * taken (in GPIOR1: in/out take one cycle each, which keeps the section short).
 * Not static: the ISRs are assembly. */
volatile capture_t cap_buf[CAP_SIZE];
volatile uint8_t cap_lost;
#define CAP_SEQ GPIOR1
static uint8_t cap_done;  /* capture numbers handled by the main loop */

#define CAPTURE_ISR(pins_reg, port_id)                               \
    __asm__ __volatile__("push r24\n\t"                              \
                         "sei\n\t"                                    \
                         "in r24, %[tcnt0]\n\t" /* the stamp */      \
                         "push r25\n\t"                              \
                         "push r26\n\t"                              \
                         "push r30\n\t"                              \
                         "push r31\n\t"                              \
                         "in r31, __SREG__\n\t"                      \
                         "push r31\n\t"                              \
                         "cli\n\t"                                    \
                         "lds r25, %[pins]\n\t"                    \
                         "in r30, %[seq]\n\t"                        \
                         "inc r30\n\t"                               \
                         "out %[seq], r30\n\t"                       \
                         "sei\n\t"                                    \
                         "andi r30, %[mask]\n\t"                     \
                         "lsl r30\n\t"                               \
                         "lsl r30\n\t"                               \
                         "ldi r31, 0\n\t"                            \
                         "subi r30, lo8(-(cap_buf))\n\t"             \
                         "sbci r31, hi8(-(cap_buf))\n\t"             \
                         "ldd r26, Z+2\n\t"                          \
                         "tst r26\n\t"                               \
                         "brne 1f\n\t"                               \
                         "st Z, r24\n\t"                             \
                         "lds r24, %[tcnt1l]\n\t"                    \
                         "std Z+1, r24\n\t"                          \
                         "std Z+3, r25\n\t"                          \
                         "ldi r24, %[port]\n\t"                      \
                         "std Z+2, r24\n\t"                          \
                         "rjmp 2f\n"                                  \
                         "1:\n\t"                                     \
                         "ldi r24, 1\n\t" /* full: a bounce storm, the main loop resyncs */ \
                         "sts cap_lost, r24\n"                        \
                         "2:\n\t"                                     \
                         "pop r31\n\t"                               \
                         "out __SREG__, r31\n\t"                     \
                         "pop r31\n\t"                               \
                         "pop r30\n\t"                               \
                         "pop r26\n\t"                               \
                         "pop r25\n\t"                               \
                         "pop r24\n\t"                               \
                         "reti\n\t"                                  \
                         ::[tcnt0] "I"(_SFR_IO_ADDR(TCNT0)), [tcnt1l] "i"(_SFR_MEM_ADDR(TCNT1L)), \
                           [seq] "I"(_SFR_IO_ADDR(CAP_SEQ)), [mask] "M"(CAP_SIZE - 1),          \
                           [port] "M"(port_id), [pins] "i"(_SFR_MEM_ADDR(pins_reg)))

ISR(PCINT0_vect, ISR_NAKED) { CAPTURE_ISR(BUTTON_PIN, 1); }
ISR(PCINT2_vect, ISR_NAKED) { CAPTURE_ISR(PROX_PIN, 2); }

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
    CAP_SEQ = 0;
    cap_done = 0;
    PCIFR = _BV(BUTTON_PCIE) | _BV(PROX_PCIE);
    PCICR = _BV(BUTTON_PCIE) | _BV(PROX_PCIE);
}

/* A capture's stamp in Timer5 ticks. The fine stamp gives the tick mod 256; the
 * coarse count, read at most a few hundred cycles after it, picks which 128 us
 * window (the stamp lies up to 96 ticks before the coarse read's window or 32 ticks
 * after: room for nested ISRs and for t1_phase's measurement); the current time
 * extends that (captures are handled well within 16 ms). */
static uint64_t capture_ticks(const volatile capture_t *c, uint64_t now)
{
    uint8_t lo = (uint8_t)(c->fine - t0_offset);
    uint16_t from = (uint16_t)(((uint16_t)c->coarse << 7) - t1_phase - 96);
    uint16_t s = (uint16_t)((from + (uint8_t)(lo - (uint8_t)from)) & 0x7FFF);
    return now - ((uint16_t)((uint16_t)now - s) & 0x7FFF);
}

/* Edge time in us from the sum of two stamps (ticks * 2: one stamp twice, or the
 * two ends of a merged pair). The edge lies in [s * 8 - latency - wait, s * 8 + 8 -
 * latency) cycles, wait being 0..PCINT_WAIT_CYCLES: the estimate is placed so that
 * rounding to the nearest microsecond errs least over that range (mod 2^64
 * arithmetic: the low 32 bits of the us are right even when this wraps just after
 * boot). */
static uint32_t stamp_us(uint64_t ticks2)
{
    uint64_t cycles = ticks2 * 4 + 4 - PCINT_LATENCY_CYCLES - PCINT_WAIT_CYCLES / 2;
    return (uint32_t)((cycles + 8) >> 4);
}

/* Two edges on one port a few cycles apart can share a pin read: one capture shows
 * both changes under one of their stamps, and the other capture of the pair shows
 * no change under the other stamp (the ISR the second edge raised nested into the
 * first one's, before or after it read the pins). Which pin went first cannot be
 * told, so both take the middle of the two stamps: off by half their distance
 * (<= ~10 cycles) rather than all of it. */
#define MERGE_TICKS 6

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

/* Captures in number order, which is the order their pins were read. The main loop
 * only runs when every ISR it interrupted has finished, so a number taken is a slot
 * written, or skipped because the ring was full (cap_lost). */
static void inputs_poll(board_t *b)
{
    while (cap_done != CAP_SEQ) {
        cap_done++;
        volatile capture_t *c = &cap_buf[cap_done & (CAP_SIZE - 1)];
        uint8_t port = c->port;
        if (!port)
            continue;  /* skipped: the ring was full */
        uint8_t pins = c->pins;
        uint64_t now = ticks_now();
        uint64_t t = capture_ticks(c, now), lo = t, hi = t;
        /* a later capture of this port with the same pins and a near stamp: a merge */
        for (uint8_t n = (uint8_t)(cap_done + 1); n != (uint8_t)(CAP_SEQ + 1); n++) {
            volatile capture_t *d = &cap_buf[n & (CAP_SIZE - 1)];
            if (d->port != port)
                continue;
            if (d->pins != pins)
                break;
            uint64_t u = capture_ticks(d, now);
            if ((int64_t)(u - t) > MERGE_TICKS || (int64_t)(t - u) > MERGE_TICKS)
                break;
            if ((int64_t)(u - lo) < 0)
                lo = u;
            if ((int64_t)(u - hi) > 0)
                hi = u;
        }
        c->port = 0;
        edges(b, (uint8_t)(port - 1), pins, stamp_us(lo + hi));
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
    volatile uint8_t *port, *pin;
    uint8_t bit;
    volatile uint8_t *tccra, *tccrc;
    volatile uint16_t *ocr;
    volatile uint8_t *tifr;
    uint8_t com_shift;  /* COMnx1:0 position in TCCRnA */
    uint8_t ch;         /* OCFnx bit, FOCnx is bit 7 - (ch - 1) */
    uint8_t timer4;
} led_hw_t;
static const led_hw_t LED[N_TARGETS] = LED_TABLE;

/* Every onset is switched by its compare unit, at a tick on a whole microsecond:
 * the ONSET time is that tick, whatever the CPU is doing. The pending onset is
 * handed to the compare unit once under half a timer period away; one due sooner
 * than ENGAGE_MIN_TICKS after the hand-over (or already past) is moved to the first
 * whole microsecond that far ahead, and the ONSET reports the time it really went
 * on. */
enum { ON_IDLE, ON_WAITING, ON_ENGAGED };
static uint8_t on_target = NO_TARGET, on_state = ON_IDLE;
static uint64_t on_at;                 /* ticks, even (a whole microsecond) */
static uint8_t led_mask;               /* what proto asked for */
#define ENGAGE_MIN_TICKS 40            /* 20 us: the hand-over, with ISRs in between */
/* simavr (not the silicon) drives a clear-on-match output high at every overflow
 * (the PWM rule) in normal mode too: the hand-over passes through clear-on-match
 * for a few cycles, so it keeps clear of the overflow. */
#define WRAP_GUARD_TICKS 64

static void com_release(const led_hw_t *h) { *h->tccra &= (uint8_t)~(3 << h->com_shift); }

/* Hand the pin to the compare unit, toggle-on-match, with the OC latch forced low
 * first (it is still high from the previous onset). Toggle, not set: simavr drives
 * a set-on-match output low at each overflow, and does nothing to a toggling one. */
static void com_engage(const led_hw_t *h)
{
    uint8_t a = (uint8_t)(*h->tccra & ~(3 << h->com_shift));
    *h->tccra = (uint8_t)(a | (2 << h->com_shift));      /* clear on match */
    *h->tccrc = (uint8_t)_BV(8 - h->ch);                  /* FOCnx: latch <- 0 */
    *h->tccra = (uint8_t)(a | (1 << h->com_shift));      /* toggle on match */
}

/* The LED's timer count now (Timer5's or Timer4's, whose TEMP registers no ISR
 * touches), and the count at the onset tick. */
static uint16_t led_count(const led_hw_t *h) { return h->timer4 ? TCNT4 : TCNT5; }
static uint16_t led_count_at(const led_hw_t *h, uint64_t ticks)
{
    return (uint16_t)((uint16_t)ticks + (h->timer4 ? t4_offset : 0));
}

/* Give the waiting onset to its compare unit; it must be under half a period away.
 * 16-bit arithmetic on the LED's own count from the time check to the OCR write and
 * back (64-bit arithmetic is library calls of tens to hundreds of cycles). */
static void onset_engage(void)
{
    const led_hw_t *h = &LED[on_target];
    uint16_t margin = ENGAGE_MIN_TICKS;
    for (;;) {
        uint64_t now = ticks_now();
        int16_t ahead = (int16_t)(led_count_at(h, on_at) - led_count_at(h, now));
        if (ahead < (int16_t)margin)  /* too near or past: the soonest whole us far enough */
            on_at += (uint16_t)((uint16_t)(margin - ahead + 1) & ~1u);
        uint16_t at = led_count_at(h, on_at);
        uint16_t c = led_count(h);
        if (c >= (uint16_t)(0x10000UL - WRAP_GUARD_TICKS) || (int16_t)(at - c) < (int16_t)(margin / 2))
            continue;  /* wait out the overflow (at most 32 us), or late already: again */
        /* the output switches as the count steps to OCR + OC_MATCH_DELAY_TICKS */
        *h->ocr = (uint16_t)(at - OC_MATCH_DELAY_TICKS);
        *h->tifr = _BV(h->ch);
        com_engage(h);
        /* In time if the count had not reached the onset tick with the compare unit
         * set up; otherwise the pin tells whether the match came after that. */
        int16_t left;
        while ((left = (int16_t)(at - led_count(h))) <= 0 && left > -2)
            ;  /* let the switching tick pass */
        if (left > 0 || (*h->pin & _BV(h->bit))) {
            on_state = ON_ENGAGED;
            return;
        }
        com_release(h);  /* missed (held up by ISRs): again, further out */
        if (margin < 0x1000)
            margin = (uint16_t)(margin * 2);
    }
}

static void onset_stop(void)
{
    if (on_target != NO_TARGET && on_state == ON_ENGAGED) {
        const led_hw_t *h = &LED[on_target];
        com_release(h);
        if (!(led_mask >> on_target & 1))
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
        if (on)
            *h->port |= _BV(h->bit);
        else
            *h->port &= (uint8_t)~_BV(h->bit);
        if (i == on_target && on_state == ON_ENGAGED && !(*h->tifr & _BV(h->ch))) {
            com_release(h);  /* on: the onset only has to be reported; off: hand over again */
            if (!on)
                on_state = ON_WAITING;
        }
    }
}

static void hal_onset_cancel(void *ctx)
{
    (void)ctx;
    onset_stop();
}

static void hal_onset_arm(void *ctx, uint8_t target, uint32_t at_us)
{
    (void)ctx;
    onset_stop();
    uint64_t now = ticks_now();
    int32_t d = (int32_t)(at_us - (uint32_t)(now >> 1));
    if (d < 0)
        d = 0;
    on_at = ((now >> 1) + (uint64_t)d) << 1;
    on_target = target;
    on_state = ON_WAITING;
}

/* Hand the onset over once it is less than half a timer period away (the main
 * loop comes by far more often than every 16 ms); report it once its compare flag
 * is up, and give the pin back to PORT control (on). */
static void onset_poll(board_t *b)
{
    if (on_state == ON_WAITING && (int64_t)(on_at - ticks_now()) < 0x8000)
        onset_engage();
    if (on_state == ON_ENGAGED) {
        const led_hw_t *h = &LED[on_target];
        if (*h->tifr & _BV(h->ch)) {
            *h->port |= _BV(h->bit);  /* the pin stays on when the compare unit lets go */
            com_release(h);
            *h->tifr = _BV(h->ch);
            uint8_t t = on_target;
            on_target = NO_TARGET;
            on_state = ON_IDLE;
            board_onset_fired(b, t, (uint32_t)(on_at >> 1));
        }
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
        uart_poll();
        while (rx_tail != rx_head) {
            uint8_t c = rx_buf[rx_tail];
            rx_tail = (uint8_t)((rx_tail + 1) & (RX_SIZE - 1));
            if (c == 0)
                rx_irq(1);  /* a frame's end: decoding and answering it takes a while */
            board_rx_byte(&board, c, now_us());
            rx_irq(0);
            uart_poll();
        }
        board_rx_overflow(&board, rx_lost, now_us());
        inputs_poll(&board);
        rx_irq(0);
        onset_poll(&board);
        rx_irq(0);
        board_poll(&board, now_us());
        rx_irq(0);
    }
}
