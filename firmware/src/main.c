/* The batak board firmware (ATmega2560): the main loop, over the hardware modules
 * (timebase: Timer5 time base; uart: UART0 rings; capture: pin-change stamps;
 * leds: timer-driven onsets; persist: EEPROM) and the protocol (proto.c).
 *
 * Interrupt discipline: the main loop never disables interrupts, and the only
 * interrupts are the two pin-change ones and, only while a received frame is handled
 * or a frame is being sent, the UART receiver's. Every ISR keeps interrupts off for
 * at most 8 cycles at a time and lets the pin-change ISRs nest in it otherwise, so a
 * pin edge is stamped a fixed PCINT_LATENCY_CYCLES after it happens, up to
 * PCINT_WAIT_CYCLES later when it lands in one of those sections, whatever else is
 * going on. The UART is otherwise polled, onsets are switched by the timers'
 * compare units and their flags polled, and the overflow is counted by the main
 * loop. The ISRs stamp from 8-bit timer reads and touch no 16-bit timer register
 * that the main loop uses, so its Timer4/5 accesses need no critical section. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/wdt.h>
#include <stdint.h>

#include "capture.h"
#include "leds.h"
#include "persist.h"
#include "proto.h"
#include "timebase.h"
#include "uart.h"

/* ------------------------------------------------------------------ reset */
/* After a watchdog reset the WDT stays on with its shortest timeout: turn it off
 * before the C runtime spends time clearing RAM. */
uint8_t mcusr_at_boot __attribute__((section(".noinit")));
void early_wdt_off(void) __attribute__((naked, used, section(".init3")));
void early_wdt_off(void)
{
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

/* ------------------------------------------------------------------- main */
static board_t board;

int main(void)
{
    leds_init();
    uint16_t boots = persist_count_boot();
    uint32_t id = persist_board_id();

    timebase_init();
    uart_init();
    capture_init();
    const board_hal_t hal = {leds_set, onset_arm, onset_cancel, uart_tx, 0};
    board_init(&board, &hal, id, boots);
    wdt_enable(WDTO_250MS);  /* a hang resets the board; the host sees a new boot count */
    sei();

    for (;;) {
        wdt_reset();
        uart_poll();
        uint8_t c;
        while (uart_rx_pop(&c)) {
            if (c == 0)
                uart_rx_irq(1);  /* a frame's end: decoding and answering it takes a while */
            board_rx_byte(&board, c, now_us());
            uart_rx_irq(0);
            uart_poll();
        }
        board_rx_overflow(&board, uart_rx_lost(), now_us());
        capture_poll(&board);
        uart_rx_irq(0);
        onset_poll(&board);
        uart_rx_irq(0);
        board_poll(&board, now_us());
        uart_rx_irq(0);
    }
}
