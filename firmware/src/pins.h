/* Pin map of the batak board on an Arduino Mega 2560 (ATmega2560, 16 MHz).
 *
 * LEDs sit on output-compare pins of Timer5 (TL TM TR) and Timer4 (BL BM BR): the
 * timer hardware switches the pending onset's LED at the scheduled tick, so an
 * onset's time is exact whatever the CPU is doing. The two timers are started
 * together (GTCCR TSM/PSRSYNC) and count in lockstep.
 * Buttons and proximity switches are active low (to GND, internal pull-ups: push
 * buttons and NPN IR switches such as the E18-D80NK) on the two fully broken-out
 * pin-change ports: buttons on PORTB (PCINT0..5), proximity on PORTK (PCINT16..21).
 *
 * target  LED (Mega pin)       button (Mega pin)   proximity (Mega pin)
 * 0 TL    PL3 OC5A (46)        PB0 (53)            PK0 (A8)
 * 1 TM    PL4 OC5B (45)        PB1 (52)            PK1 (A9)
 * 2 TR    PL5 OC5C (44)        PB2 (51)            PK2 (A10)
 * 3 BL    PH3 OC4A (6)         PB3 (50)            PK3 (A11)
 * 4 BM    PH4 OC4B (7)         PB4 (10)            PK4 (A12)
 * 5 BR    PH5 OC4C (8)         PB5 (11)            PK5 (A13)
 * UART0 (PE0/PE1, the USB serial bridge) carries the protocol.
 */
#ifndef BATAK_PINS_H
#define BATAK_PINS_H

#define F_CPU_HZ 16000000UL
#define BAUD 115200UL

#define BUTTON_PORT PORTB
#define BUTTON_PIN PINB
#define BUTTON_DDR DDRB
#define BUTTON_PCMSK PCMSK0
#define BUTTON_PCIE PCIE0
#define BUTTON_SHIFT 0      /* target i is bit BUTTON_SHIFT + i */

#define PROX_PORT PORTK
#define PROX_PIN PINK
#define PROX_DDR DDRK
#define PROX_PCMSK PCMSK2
#define PROX_PCIE PCIE2
#define PROX_SHIFT 0

#define INPUT_MASK 0x3F     /* six targets from bit SHIFT */

/* LED i: its port, bit, and the timer channel that drives it. */
#define LED_TABLE                                                            \
    {                                                                        \
        {&PORTL, PL3, &TCCR5A, &TCCR5C, &OCR5A, &TIMSK5, &TIFR5, 6, 1},      \
        {&PORTL, PL4, &TCCR5A, &TCCR5C, &OCR5B, &TIMSK5, &TIFR5, 4, 2},      \
        {&PORTL, PL5, &TCCR5A, &TCCR5C, &OCR5C, &TIMSK5, &TIFR5, 2, 3},      \
        {&PORTH, PH3, &TCCR4A, &TCCR4C, &OCR4A, &TIMSK4, &TIFR4, 6, 1},      \
        {&PORTH, PH4, &TCCR4A, &TCCR4C, &OCR4B, &TIMSK4, &TIFR4, 4, 2},      \
        {&PORTH, PH5, &TCCR4A, &TCCR4C, &OCR4C, &TIMSK4, &TIFR4, 2, 3},      \
    }
#define LED_DDR_L (_BV(PL3) | _BV(PL4) | _BV(PL5))
#define LED_DDR_H (_BV(PH3) | _BV(PH4) | _BV(PH5))

/* Cycles from a pin edge to the TCNT5 read in the pin-change ISR: 5 to push the
 * 3-byte PC and enter, 3 for the vector's jmp, the prologue, and the lds itself.
 * Measured in simavr against the injected cycle (tests/firmware); the silicon's
 * input synchroniser adds about 2 cycles more (0.13 us). */
#ifndef PCINT_LATENCY_CYCLES
#define PCINT_LATENCY_CYCLES 13
#endif

#define EEPROM_BOOT_COUNT 0   /* u16 */
#define EEPROM_BOARD_ID 4     /* u32; erased (0xFFFFFFFF) means BOARD_ID_DEFAULT */
#define BOARD_ID_DEFAULT 0x00002560UL
#endif
