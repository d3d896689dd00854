/* LEDs and onsets. Every onset is switched by its LED's compare unit (toggle-on-match:
 * simavr forces a set-on-match output low at each overflow) at a whole-us tick, so the
 * ONSET time is that tick whatever the CPU is doing; the compare flags are polled. */
#include "leds.h"

#include <avr/io.h>

#include "pins.h"
#include "timebase.h"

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

void leds_init(void)
{
    DDRL |= LED_DDR_L;
    DDRH |= LED_DDR_H;
    PORTL &= (uint8_t)~LED_DDR_L;
    PORTH &= (uint8_t)~LED_DDR_H;
}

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

void leds_set(void *ctx, uint8_t mask)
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

void onset_cancel(void *ctx)
{
    (void)ctx;
    onset_stop();
}

void onset_arm(void *ctx, uint8_t target, uint32_t at_us)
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
void onset_poll(board_t *b)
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
