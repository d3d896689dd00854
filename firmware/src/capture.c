/* Pin-change capture. The ISRs nest: each keeps interrupts off only for its first 7 cycles
 * (vector jmp, push, sei and the stamp read, which sei's one-instruction shadow
 * covers) and for 6-7 cycles where it reads its port's pins and takes the next
 * capture number, together, so the captures are numbered in the order their pins
 * were read. An edge is so stamped a fixed PCINT_LATENCY_CYCLES after it happens,
 * and at most PCINT_WAIT_CYCLES later when it lands in one of those sections (of
 * the other port's ISR, of the same one re-entered, or of the UART receive ISR),
 * however many edges come together. */
#include "capture.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <stddef.h>
#include <stdint.h>

#include "pins.h"
#include "timebase.h"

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

/* What CAPTURE_ISR's assembly relies on: a slot is 4 bytes (the index is shifted left
 * twice), the fields at the offsets it stores to (st Z, std Z+1..3), the whole ring
 * within 256 bytes of cap_buf (the index is computed in one register) and masked with
 * CAP_SIZE - 1. */
_Static_assert(sizeof(capture_t) == 4, "capture_t: 4 bytes, the ISR indexes by lsl, lsl");
_Static_assert(offsetof(capture_t, fine) == 0 && offsetof(capture_t, coarse) == 1 &&
               offsetof(capture_t, port) == 2 && offsetof(capture_t, pins) == 3,
               "capture_t: the ISR stores fine at Z, coarse Z+1, port Z+2, pins Z+3");
_Static_assert((CAP_SIZE & (CAP_SIZE - 1)) == 0 && CAP_SIZE * sizeof(capture_t) <= 256,
               "CAP_SIZE: a power of two, the ring within one 8-bit offset");
_Static_assert(sizeof(cap_lost) == 1, "the ISR stores cap_lost as one byte");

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

void capture_init(void)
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

/* A capture's stamp in Timer5 ticks (the time base knows the timers' offsets). */
static uint64_t capture_ticks(const volatile capture_t *c, uint64_t now)
{
    return ticks_of_stamp(c->fine, c->coarse, now);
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
void capture_poll(board_t *b)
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
