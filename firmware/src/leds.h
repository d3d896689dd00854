/* The six LEDs and the pending onset, switched by the timers' compare units
 * (Timer5 OC5A-C, Timer4 OC4A-C) at a whole-microsecond tick. */
#ifndef BATAK_LEDS_H
#define BATAK_LEDS_H
#include <stdint.h>

#include "proto.h"

/* The LED pins as outputs, all off. */
void leds_init(void);
/* The protocol layer's hooks (board_hal_t): LEDs on/off, an onset armed or cancelled. */
void leds_set(void *ctx, uint8_t mask);
void onset_arm(void *ctx, uint8_t target, uint32_t at_us);
void onset_cancel(void *ctx);
/* Hand the pending onset to its compare unit when near; report it once it fired. */
void onset_poll(board_t *b);
#endif
