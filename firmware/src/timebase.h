/* Time base of the board (ATmega2560): Timer5 at clk/8 (0.5 us ticks) extended to 48
 * bits by the main loop; Timer0, 1 and 4 started with it, their offsets measured at
 * boot. Reported times are microseconds (ticks / 2), low 32 bits. */
#ifndef BATAK_TIMEBASE_H
#define BATAK_TIMEBASE_H
#include <stdint.h>

void timebase_init(void);
/* The 48-bit tick count; main loop only, at least once every 32.8 ms. */
uint64_t ticks_now(void);
uint32_t now_us(void);
/* Timer5 ticks of a pin-change stamp (TCNT0, then TCNT1L a little later), extended
 * by `now` (stamps are handled well within 16 ms). */
uint64_t ticks_of_stamp(uint8_t fine, uint8_t coarse, uint64_t now);

/* TCNT4 - TCNT5: written once by timebase_init (0 on the silicon), read by the LEDs,
 * whose onset hand-over cannot afford a call per count. */
extern uint16_t t4_offset;
#endif
