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

/* LED i: its port and pin registers, bit, and the timer channel that drives it. */
#define LED_TABLE                                                                   \
    {                                                                               \
        {&PORTL, &PINL, PL3, &TCCR5A, &TCCR5C, &OCR5A, &TIFR5, 6, 1, 0},            \
        {&PORTL, &PINL, PL4, &TCCR5A, &TCCR5C, &OCR5B, &TIFR5, 4, 2, 0},            \
        {&PORTL, &PINL, PL5, &TCCR5A, &TCCR5C, &OCR5C, &TIFR5, 2, 3, 0},            \
        {&PORTH, &PINH, PH3, &TCCR4A, &TCCR4C, &OCR4A, &TIFR4, 6, 1, 1},            \
        {&PORTH, &PINH, PH4, &TCCR4A, &TCCR4C, &OCR4B, &TIFR4, 4, 2, 1},            \
        {&PORTH, &PINH, PH5, &TCCR4A, &TCCR4C, &OCR4C, &TIFR4, 2, 3, 1},            \
    }
#define LED_DDR_L (_BV(PL3) | _BV(PL4) | _BV(PL5))
#define LED_DDR_H (_BV(PH3) | _BV(PH4) | _BV(PH5))

/* Cycles from a pin edge to the Timer0 read in the pin-change ISR: the vector's
 * jmp (3), push (2) and sei (1), then the read, as simavr runs it (it takes no
 * cycles to enter an interrupt, and applies an input change at an instruction
 * boundary). Measured against the injected cycles (tests/firmware). The silicon
 * adds 5 cycles to enter, 2-3 of input synchroniser and up to 4 to finish the
 * current instruction (0.45-0.7 us in all): calibrate on the board with a scope or a
 * pulse from a second board before trusting absolute times below 1 us. */
#ifndef PCINT_LATENCY_CYCLES
#define PCINT_LATENCY_CYCLES 6
#endif
/* The longest an edge waits behind a section with interrupts off (an ISR's entry
 * or capture numbering, the UART receive ISR's entry): the estimate sits in the
 * middle. */
#define PCINT_WAIT_CYCLES 8

/* A compare unit switches its output as the count steps from OCRnx to OCRnx + 1 (the
 * datasheet's OCFnx timing); the onset's tick is OCRnx + this. */
#ifndef OC_MATCH_DELAY_TICKS
#define OC_MATCH_DELAY_TICKS 1
#endif

#define EEPROM_BOOT_COUNT 0   /* u16 */
#define EEPROM_BOARD_ID 4     /* u32; erased (0xFFFFFFFF) means BOARD_ID_DEFAULT */
#define BOARD_ID_DEFAULT 0x00002560UL
#endif
