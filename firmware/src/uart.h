/* UART0 (115200 8N1): a receive ring filled by polling or, while a frame is handled
 * or sent, by an interrupt; transmit polled from a ring. */
#ifndef BATAK_UART_H
#define BATAK_UART_H
#include <stdint.h>

void uart_init(void);
/* Move received bytes to the ring (unless the interrupt does) and one byte out. */
void uart_poll(void);
/* The receive interrupt on (the protocol layer is busy for a while) or off. */
void uart_rx_irq(uint8_t on);
/* The next received byte into *c: 0 when the ring is empty. */
uint8_t uart_rx_pop(uint8_t *c);
/* Bytes lost so far (receiver overrun or full ring), to report as FAULT(RX_OVERFLOW). */
uint16_t uart_rx_lost(void);
/* The protocol layer's tx hook: queue a whole frame or nothing (0: no room). */
uint8_t uart_tx(void *ctx, const uint8_t *wire, uint8_t n);
#endif
