/* Time base: Timer5 at clk/8 (0.5 us ticks), extended to 48 bits by the main loop (it
 * comes by far more often than the 32.8 ms the 16-bit count takes to wrap).
 *
 * The pin-change ISRs stamp edges with two 8-bit reads that need no critical
 * section: Timer0 (clk/8, the same 0.5 us ticks as Timer5) for the fine stamp and
 * the low byte of Timer1 (clk/1024, 64 us) for the coarse one. Nothing else reads
 * Timer0 or Timer1 after boot, and no ISR touches a 16-bit timer register that
 * the main loop uses (Timer4/5's TEMP registers), so the main loop needs no cli.
 * Offsets against Timer5 are measured at boot (0 on the silicon, where the shared
 * prescaler is reset for all of them at once; simavr ignores TSM/PSRSYNC and starts
 * each timer at its TCCRnB write). */
#include "timebase.h"

#include <avr/io.h>
#include <stddef.h>

typedef union {
    uint64_t v;
    struct { uint16_t lo; uint32_t mid; uint16_t hi; } __attribute__((packed)) p;
} ticks_t;
/* ticks_now composes the count by bytes, little-endian: TCNT5, wraps, zero */
_Static_assert(sizeof(ticks_t) == 8 && sizeof(((ticks_t *)0)->p) == 8, "ticks_t is 8 bytes");
_Static_assert(offsetof(ticks_t, p.lo) == 0 && offsetof(ticks_t, p.mid) == 2 &&
               offsetof(ticks_t, p.hi) == 6, "ticks_t: count, wraps, zero, in that order");

static uint16_t tb_last;   /* TCNT5 at the last ticks_now() */
static uint32_t tb_wraps;  /* overflows counted so far */
uint16_t t4_offset;        /* TCNT4 - TCNT5 */
static uint8_t t0_offset;  /* TCNT0 - TCNT5 (mod 256) */
static uint16_t t1_phase;  /* Timer1 counts (Timer5 ticks + t1_phase) / 128 */

/* Main loop only (the ISRs never extend time): it has to be called at least once a
 * timer period (32.8 ms), and the main loop calls it thousands of times as often.
 * Composed by bytes: 64-bit shifts are library loops. */
uint64_t ticks_now(void)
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

uint32_t now_us(void) { return (uint32_t)(ticks_now() >> 1); }

void timebase_init(void)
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

/* The fine stamp gives the tick mod 256; the coarse count, read at most a few hundred
 * cycles after it, picks which 128 us window (the stamp lies up to 96 ticks before
 * the coarse read's window or 32 ticks after: room for nested ISRs and for t1_phase's
 * measurement); the current time extends that. */
uint64_t ticks_of_stamp(uint8_t fine, uint8_t coarse, uint64_t now)
{
    uint8_t lo = (uint8_t)(fine - t0_offset);
    uint16_t from = (uint16_t)(((uint16_t)coarse << 7) - t1_phase - 96);
    uint16_t s = (uint16_t)((from + (uint8_t)(lo - (uint8_t)from)) & 0x7FFF);
    return now - ((uint16_t)((uint16_t)now - s) & 0x7FFF);
}
