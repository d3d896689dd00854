/* batak_harness: run the board firmware in simavr (ATmega2560 @ 16 MHz) with UART0
 * bridged to a pty and a line-based control channel on stdin/stdout.
 *
 *   batak_harness [--free | --step] firmware.elf
 *
 * stdout, first line: "pty <path>". Then event lines:
 *   led <target> <0|1> <cycle>          an LED pin changed
 *   in <target> <button|prox> <0|1> <cycle>   an input was driven (1 = closed)
 *   reset <cycle>
 * stdin commands (one a line):
 *   press <target> <button|prox> <when>      close a switch (pin low)
 *   release <target> <button|prox> <when>    open it
 *       <when> = <cycle> | +<delay_us> | led+<cycles> (after that target's next LED-on edge)
 *   leds?   -> "leds <mask>"      cycle?  -> "cycle <n>"
 *   reset   (an external reset: RAM lost, EEPROM kept)      quit
 *   run <cycle> [<host_bytes>]   stepped mode: run until <cycle>, or until the firmware
 *                                has sent a frame delimiter (0x00), whichever is first;
 *                                first wait until <host_bytes> bytes in total have come
 *                                from the pty. Answered "at <cycle> <bytes_out>" (the
 *                                bytes written to the pty so far).
 *   free    leave stepped mode
 * Paced to the wall clock unless --free; --step starts stepped (held at cycle 0), which
 * makes a run deterministic: the host's virtual time is the emulator's cycle count.
 *
 * simavr 1.6's ATmega2560 model wires only PCINT0 (port B); PCINT2 (port K) is
 * completed here as the silicon has it. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/select.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <simavr/avr_ioport.h>
#include <simavr/avr_uart.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_interrupts.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_cycle_timers.h>

#define FREQ 16000000UL
#define N_TARGETS 6
static avr_t *avr;
static int pty_master = -1;
static int free_run;
static int stepping;              /* held at `limit` until a "run" command */
static uint64_t limit;
static int frame_out, reported = 1;
static uint64_t host_bytes_in, host_bytes_want, bytes_out;
static FILE *ctl;  /* the control channel's output (stdout); simavr's own chatter goes to stderr */

static const char LED_PORT[N_TARGETS] = {'L', 'L', 'L', 'H', 'H', 'H'};
static const int LED_BIT[N_TARGETS] = {3, 4, 5, 3, 4, 5};
static int led_state[N_TARGETS];
static avr_irq_t *in_irq[N_TARGETS][2];  /* [target][0 button, 1 prox] */

/* ------------------------------------------------------------ UART bridge */
static uint8_t to_avr[65536];
static size_t to_avr_head, to_avr_tail;
static int avr_xoff;
static uint8_t from_avr[65536];
static size_t from_avr_len;

static void uart_out(avr_irq_t *irq, uint32_t v, void *p)
{
    (void)irq; (void)p;
    if (from_avr_len < sizeof from_avr)
        from_avr[from_avr_len++] = (uint8_t)v;
    if (stepping && (v & 0xFF) == 0)
        frame_out = 1;
}
static void uart_xon(avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; avr_xoff = 0; }
static void uart_xoff(avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; avr_xoff = 1; }

/* One byte per character time (10 bits at the firmware's 117647 baud), so the
 * firmware sees the byte rate a real line gives it. */
#define BYTE_CYCLES 1360
static avr_cycle_count_t feed_uart(avr_t *a, avr_cycle_count_t when, void *p)
{
    (void)a; (void)p;
    /* Hold host bytes until the firmware has enabled its receiver (UCSR0B.RXEN0):
     * a real host waits out the Mega's reset-on-open the same way. */
    if (!avr_xoff && to_avr_tail != to_avr_head && (avr->data[0xC1] & 0x10)) {
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                      to_avr[to_avr_tail]);
        to_avr_tail = (to_avr_tail + 1) % sizeof to_avr;
    }
    return when + BYTE_CYCLES;
}

static void flush_pty(void)
{
    size_t off = 0;
    while (off < from_avr_len) {
        ssize_t n = write(pty_master, from_avr + off, from_avr_len - off);
        if (n <= 0)
            break;  /* nobody reading: keep the rest for later, drop if it piles up */
        off += (size_t)n;
        bytes_out += (uint64_t)n;
    }
    memmove(from_avr, from_avr + off, from_avr_len - off);
    from_avr_len -= off;
}

/* ------------------------------------------------------------------- pins */
static void led_changed(avr_irq_t *irq, uint32_t v, void *p)
{
    (void)irq;
    int t = (int)(intptr_t)p;
    v &= 1;
    if ((int)v == led_state[t])
        return;
    led_state[t] = (int)v;
    fprintf(ctl, "led %d %u %llu\n", t, v, (unsigned long long)avr->cycle);
}

typedef struct {
    int used, target, src, closed, after_led;
    uint64_t delay_cycles;
} event_t;
static event_t events[256];

static avr_cycle_count_t apply_event(avr_t *a, avr_cycle_count_t when, void *p)
{
    (void)a; (void)when;
    event_t *e = p;
    /* active low: closed drives the pin to 0 */
    avr_raise_irq(in_irq[e->target][e->src], e->closed ? 0 : 1);
    fprintf(ctl, "in %d %s %d %llu\n", e->target, e->src ? "prox" : "button", e->closed,
           (unsigned long long)avr->cycle);
    e->used = 0;
    return 0;
}

static void led_trigger(avr_irq_t *irq, uint32_t v, void *p)
{
    (void)irq;
    int t = (int)(intptr_t)p;
    if (!(v & 1))
        return;
    for (int i = 0; i < 256; i++)
        if (events[i].used && events[i].after_led && events[i].target == t) {
            events[i].after_led = 0;
            avr_cycle_timer_register(avr, events[i].delay_cycles ? events[i].delay_cycles : 1,
                                     apply_event, &events[i]);
        }
}

static int schedule(int target, int src, int closed, const char *when)
{
    event_t *e = NULL;
    for (int i = 0; i < 256 && !e; i++)
        if (!events[i].used)
            e = &events[i];
    if (!e || target < 0 || target >= N_TARGETS)
        return -1;
    *e = (event_t){1, target, src, closed, 0, 0};
    uint64_t at;
    if (!strncmp(when, "led+", 4)) {
        e->after_led = 1;
        e->delay_cycles = strtoull(when + 4, NULL, 10);
        return 0;
    } else if (when[0] == '+') {
        at = avr->cycle + (uint64_t)(strtod(when + 1, NULL) * (FREQ / 1e6));
    } else {
        at = strtoull(when, NULL, 10);
    }
    avr_cycle_timer_register(avr, at > avr->cycle ? at - avr->cycle : 1, apply_event, e);
    return 0;
}

static void inputs_idle(void)
{
    for (int t = 0; t < N_TARGETS; t++)
        for (int s = 0; s < 2; s++)
            avr_raise_irq(in_irq[t][s], 1);  /* open switches, pulled up */
}

/* ---------------------------------------------------------------- control */
static char line[512];
static size_t line_len;

static void command(char *l)
{
    char verb[16] = "", src[16] = "", when[64] = "";
    int target = -1;
    sscanf(l, "%15s %d %15s %63s", verb, &target, src, when);
    if (!strcmp(verb, "press") || !strcmp(verb, "release")) {
        int s = !strcmp(src, "prox") ? 1 : !strcmp(src, "button") ? 0 : -1;
        if (s < 0 || schedule(target, s, verb[0] == 'p', when) < 0)
            fprintf(ctl, "error %s\n", l);
    } else if (!strcmp(verb, "leds?")) {
        int m = 0;
        for (int t = 0; t < N_TARGETS; t++)
            m |= led_state[t] << t;
        fprintf(ctl, "leds %d\n", m);
    } else if (!strcmp(verb, "cycle?")) {
        fprintf(ctl, "cycle %llu\n", (unsigned long long)avr->cycle);
    } else if (!strcmp(verb, "reset")) {
        avr_reset(avr);
        to_avr_head = to_avr_tail = 0;
        avr_cycle_timer_register(avr, BYTE_CYCLES, feed_uart, NULL);
        for (int i = 0; i < 256; i++)
            events[i].used = 0;
        inputs_idle();
        fprintf(ctl, "reset %llu\n", (unsigned long long)avr->cycle);
    } else if (!strcmp(verb, "run")) {
        unsigned long long c = 0, hb = 0;
        if (sscanf(l, "%*s %llu %llu", &c, &hb) < 1) {
            fprintf(ctl, "error %s\n", l);
            return;
        }
        stepping = 1;
        limit = c;
        host_bytes_want = hb;
        frame_out = 0;
        reported = 0;
    } else if (!strcmp(verb, "free")) {
        stepping = 0;
    } else if (!strcmp(verb, "quit")) {
        exit(0);
    } else if (verb[0]) {
        fprintf(ctl, "error %s\n", l);
    }
}

static void poll_io(long timeout_us)
{
    fd_set r;
    FD_ZERO(&r);
    FD_SET(0, &r);
    FD_SET(pty_master, &r);
    struct timeval tv = {timeout_us / 1000000, timeout_us % 1000000};
    if (select(pty_master + 1, &r, NULL, NULL, &tv) > 0) {
        if (FD_ISSET(pty_master, &r)) {
            uint8_t buf[4096];
            ssize_t n = read(pty_master, buf, sizeof buf);
            for (ssize_t i = 0; i < n; i++) {
                size_t next = (to_avr_head + 1) % sizeof to_avr;
                if (next != to_avr_tail) {
                    to_avr[to_avr_head] = buf[i];
                    to_avr_head = next;
                }
            }
            if (n > 0)
                host_bytes_in += (uint64_t)n;
        }
        if (FD_ISSET(0, &r)) {
            char c;
            ssize_t n;
            while ((n = read(0, &c, 1)) == 1) {
                if (c == '\n') {
                    line[line_len] = 0;
                    command(line);
                    line_len = 0;
                } else if (line_len < sizeof line - 1) {
                    line[line_len++] = c;
                }
            }
            if (n == 0)
                exit(0);  /* control channel closed: the owner is gone */
        }
    }
    flush_pty();
    fflush(ctl);
}

static double wall(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void patch_pcint2(void)
{
    for (avr_io_t *io = avr->io_port; io; io = io->next) {
        if (strcmp(io->kind, "port"))
            continue;
        avr_ioport_t *p = (avr_ioport_t *)io;
        if (p->name == 'K' && !p->r_pcint) {
            p->pcint.enable = (avr_regbit_t)AVR_IO_REGBIT(0x68, 2);  /* PCICR.PCIE2 */
            p->pcint.raised = (avr_regbit_t)AVR_IO_REGBIT(0x3b, 2);  /* PCIFR.PCIF2 */
            p->pcint.vector = 11;                                    /* PCINT2_vect */
            p->r_pcint = 0x6d;                                       /* PCMSK2 */
            avr_register_vector(avr, &p->pcint);
        }
    }
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--free"))
            free_run = 1;
        else if (!strcmp(argv[i], "--step"))
            free_run = stepping = 1, reported = 0;
        else
            elf = argv[i];
    }
    if (!elf) {
        fprintf(stderr, "usage: %s [--free|--step] firmware.elf\n", argv[0]);
        return 2;
    }
    ctl = fdopen(dup(1), "w");
    setvbuf(ctl, NULL, _IOLBF, 0);
    dup2(2, 1);
    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw)) {
        fprintf(stderr, "cannot read %s\n", elf);
        return 1;
    }
    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr) {
        fprintf(stderr, "simavr has no atmega2560\n");
        return 1;
    }
    avr_init(avr);
    avr->frequency = FREQ;
    avr->log = LOG_ERROR;
    avr_load_firmware(avr, &fw);
    patch_pcint2();

    pty_master = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) {
        perror("pty");
        return 1;
    }
    const char *slave = ptsname(pty_master);
    int keep = open(slave, O_RDWR | O_NOCTTY);  /* held open: no EIO between clients */
    struct termios tio;
    tcgetattr(keep, &tio);
    cfmakeraw(&tio);
    tcsetattr(keep, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, O_NONBLOCK);
    fcntl(0, F_SETFL, O_NONBLOCK);
    
    fprintf(ctl, "pty %s\n", slave);
    fflush(ctl);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart_xoff, NULL);
    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~AVR_UART_FLAG_STDIO;  /* the bytes are protocol, not text for stdout */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    for (int t = 0; t < N_TARGETS; t++) {
        avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(LED_PORT[t]), LED_BIT[t]);
        avr_irq_register_notify(irq, led_changed, (void *)(intptr_t)t);
        avr_irq_register_notify(irq, led_trigger, (void *)(intptr_t)t);
        in_irq[t][0] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), t);
        in_irq[t][1] = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('K'), t);
    }
    inputs_idle();
    avr_cycle_timer_register(avr, BYTE_CYCLES, feed_uart, NULL);

    double t0 = wall();
    uint64_t c0 = avr->cycle, next_poll = 0;
    for (;;) {
        if (stepping && (avr->cycle >= limit || frame_out || host_bytes_in < host_bytes_want)) {
            if (!reported && host_bytes_in >= host_bytes_want) {
                flush_pty();
                fprintf(ctl, "at %llu %llu\n", (unsigned long long)avr->cycle,
                        (unsigned long long)(bytes_out + from_avr_len));
                fflush(ctl);
                reported = 1;
                frame_out = 0;
                limit = avr->cycle;  /* held here until the next "run" */
            }
            poll_io(reported ? 200000 : 1000);
            continue;
        }
        int st = avr_run(avr);
        if (st == cpu_Done || st == cpu_Crashed) {
            fprintf(ctl, "stopped %d %llu\n", st, (unsigned long long)avr->cycle);
            return 1;
        }
        if (avr->cycle < next_poll)
            continue;
        next_poll = avr->cycle + 4000;  /* 250 us of board time */
        long wait = 0;
        if (!free_run) {
            double ahead = (double)(avr->cycle - c0) / (double)FREQ - (wall() - t0);
            if (ahead > 0)
                wait = (long)(ahead * 1e6);
            else if (ahead < -0.5) {  /* fell far behind (host stalls): do not sprint */
                t0 = wall();
                c0 = avr->cycle;
            }
        }
        poll_io(wait);
    }
}
