/* UART0, the protocol's line (115200 8N1). Transmit is polled. Receive is polled too while the main loop idles, as an
 * interrupt handler would hold a pin-change interrupt up. The receiver only holds 2
 * bytes behind its shift register (~250 us at 115200 baud), and decoding a frame,
 * dispatching it and encoding the answer takes up to ~420 us: for that work (the
 * delimiter's board_rx_byte, and whatever sends a frame) the receive interrupt is
 * enabled, and disabled again when the protocol layer returns. So a pin edge can
 * only be held up (by at most ~40 cycles) when a host byte lands while a frame is
 * being handled. A lost byte (DOR0, or a full ring) is counted and reported as
 * FAULT(RX_OVERFLOW). */
#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "pins.h"

#define RX_SIZE 128
#define TX_SIZE 256
volatile uint8_t rx_buf[RX_SIZE];  /* not static: the ISR is assembly */
volatile uint8_t rx_head;  /* written by rx_take(): the ISR, or uart_poll() when it is off */
volatile uint8_t rx_tail;
volatile uint16_t rx_lost;
static uint8_t tx_buf[TX_SIZE];
static uint8_t tx_head, tx_tail;  /* TX_SIZE 256: uint8 indices wrap by themselves */

/* What the receive ISR's assembly relies on: one-byte ring indices masked with
 * RX_SIZE - 1 (andi, an 8-bit immediate) into a byte array it indexes from its
 * address, and a 16-bit little-endian loss counter it increments with adiw. */
_Static_assert(RX_SIZE >= 2 && RX_SIZE <= 256 && (RX_SIZE & (RX_SIZE - 1)) == 0,
               "RX_SIZE: a power of two of at most 256");
_Static_assert(sizeof(rx_buf[0]) == 1 && sizeof(rx_buf) == RX_SIZE, "rx_buf holds bytes");
_Static_assert(sizeof(rx_head) == 1 && sizeof(rx_tail) == 1, "the ISR loads rx_head/rx_tail as bytes");
_Static_assert(sizeof(rx_lost) == 2, "the ISR increments rx_lost as two bytes");
_Static_assert(TX_SIZE == 256 && sizeof(tx_head) == 1, "tx indices wrap by themselves");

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
 * triggered) as long as no second byte waits in the receiver, and uart_rx_irq() empties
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

void uart_rx_irq(uint8_t on)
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

void uart_poll(void)
{
    if (!(UCSR0B & _BV(RXCIE0)))
        while (UCSR0A & _BV(RXC0))
            rx_take();
    if (tx_tail != tx_head && (UCSR0A & _BV(UDRE0)))
        UDR0 = tx_buf[tx_tail++];
}

void uart_init(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0 = (uint16_t)((F_CPU_HZ / (8UL * BAUD)) - 1); /* 16: 117647 baud, -2.1 %, as Arduino */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);                 /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0);
}

/* Called by the protocol layer as it sends: it is busy, so the receiver gets its
 * interrupt until the main loop is back. */
uint8_t uart_tx(void *ctx, const uint8_t *wire, uint8_t n)
{
    (void)ctx;
    uart_rx_irq(1);
    uint8_t used = (uint8_t)(tx_head - tx_tail);
    if ((uint16_t)used + n > TX_SIZE - 1)
        return 0;
    for (uint8_t i = 0; i < n; i++)
        tx_buf[(uint8_t)(tx_head + i)] = wire[i];
    tx_head = (uint8_t)(tx_head + n);
    uart_poll();
    return 1;
}

uint8_t uart_rx_pop(uint8_t *c)
{
    uint8_t t = rx_tail;
    if (t == rx_head)
        return 0;
    *c = rx_buf[t];
    rx_tail = (uint8_t)((t + 1) & (RX_SIZE - 1));
    return 1;
}

uint16_t uart_rx_lost(void) { return rx_lost; }
