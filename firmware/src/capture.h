/* Pin-change capture of the buttons (PCINT0) and proximity switches (PCINT2): the
 * ISRs stamp each edge, the main loop turns the stamps into board_switch calls. */
#ifndef BATAK_CAPTURE_H
#define BATAK_CAPTURE_H
#include "proto.h"

/* Pull-ups on, pin-change interrupts on (call after timebase_init). */
void capture_init(void);
/* Hand the edges captured since the last call to the protocol layer, in order. */
void capture_poll(board_t *b);
#endif
