/* simavr harness of the actuator firmware.
 *
 * Runs build/firmware.elf on an emulated ATmega328P at 16 MHz and
 *   - bridges its UART to a pseudo-terminal (path printed as "pty PATH") for the host driver,
 *   - injects camera sync pulses on ICP1 (PB0) at exact cycles,
 *   - reports every edge of the outputs PB1 (left), PB2 (right), PD4 (start) with its cycle.
 *
 * Control is line based on stdin / stdout, so a simulator can run it in lockstep:
 *   run N          run until cycle N (absolute), then answer "at CYCLE"
 *   pulse M W      ICP1 high at cycle M for W cycles ("pulse CYCLE ICR1" is printed when it
 *                  rises, with the Timer1 value the capture latched)
 *   drop_tx N      discard the next N bytes the firmware sends (a lost acknowledgement)
 *   hang [irq]     make the firmware hang now: the CPU spins in place, interrupts off (with
 *                  "irq": interrupts stay on, only the main loop is stuck); a reset ends it
 *   quit
 * and it prints "edge CYCLE NAME LEVEL" as outputs switch and "reset CYCLE" when the chip
 * resets (its watchdog). With --realtime it runs free, paced to the wall clock (a
 * firmware's 1 s heartbeat timeout then is 1 s for the host), and --sync-hz F adds a
 * free-running camera of F frames per second.
 * HARNESS_TRACE_PORTB=1 in the environment logs every PORTB write (cycle, value, PC) on
 * stderr, to debug output glitches against the disassembly.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"
#include "sim_irq.h"

#define HZ 16000000ULL
#define POLL_CYCLES 512 /* 32 us: how often the pty is read (3 bytes' time at 1 Mbaud) */
#define MAX_PULSES 1024
#define ICR1_ADDR 0x86 /* ATmega328P data address of ICR1L (ICR1H follows) */

static avr_t *avr;
static avr_irq_t *icp_irq, *uart_in;
static int pty_master = -1;
static int uart_xoff;
static uint8_t in_buf[65536];
static size_t in_head, in_tail;
static unsigned long drop_tx;

static struct {
    avr_cycle_count_t at;
    uint8_t level;
} events[2 * MAX_PULSES];
static size_t n_events;
static avr_cycle_count_t sync_period; /* --sync-hz: cycles between free-running pulses */
static avr_cycle_count_t sync_width;
static avr_cycle_count_t run_target; /* the cycle the "run" in progress stops at */

static void say(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
    fflush(stdout);
}

static void quiet_logger(avr_t *a, const int level, const char *fmt, va_list ap)
{
    (void)a;
    if (level <= LOG_WARNING)
        vfprintf(stderr, fmt, ap);
}

/* ---- outputs ---------------------------------------------------------------------- */

struct watched {
    const char *name;
    int level; /* last level reported; pins start low (and are driven low at reset) */
};
static struct watched pins[3] = {{"left", 0}, {"right", 0}, {"start", 0}};

/* simavr notifies every write of a pin, changed or not: report only real edges. */
static void on_output(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    struct watched *w = param;
    int level = value ? 1 : 0;
    if (level == w->level)
        return;
    w->level = level;
    say("edge %llu %s %d\n", (unsigned long long)avr->cycle, w->name, level);
}

/* HARNESS_TRACE_PORTB=1: every PORTB write with its cycle and PC, on stderr (debugging). */
static void on_portb(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    fprintf(stderr, "portb %llu %02x pc %04x\n", (unsigned long long)avr->cycle, value, avr->pc);
}

static void watch_pin(char port, int pin, struct watched *w)
{
    avr_irq_t *irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(port), pin);
    avr_irq_register_notify(irq, on_output, w);
}

/* ---- UART <-> pty ------------------------------------------------------------------ */

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (drop_tx) {
        drop_tx--;
        return;
    }
    uint8_t b = (uint8_t)value;
    /* The host reads promptly; a full pty buffer (nobody reading) just loses bytes, as a
     * serial line with nobody listening would. */
    if (write(pty_master, &b, 1) < 0 && errno != EAGAIN)
        perror("harness: pty write");
}

static void on_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xoff = 0;
}

static void on_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_xoff = 1;
}

static void pump_uart_input(void)
{
    for (;;) {
        size_t room = sizeof in_buf - (in_head - in_tail);
        if (room == 0)
            break;
        uint8_t tmp[256];
        size_t want = room < sizeof tmp ? room : sizeof tmp;
        ssize_t n = read(pty_master, tmp, want);
        if (n <= 0)
            break;
        for (ssize_t i = 0; i < n; i++)
            in_buf[(in_head++) % sizeof in_buf] = tmp[i];
    }
    while (!uart_xoff && in_tail != in_head)
        avr_raise_irq(uart_in, in_buf[(in_tail++) % sizeof in_buf]);
}

static avr_cycle_count_t poll_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)param;
    pump_uart_input();
    return when + POLL_CYCLES;
}

/* ---- ICP1 pulses --------------------------------------------------------------------- */

static avr_cycle_count_t pulse_timer(avr_t *a, avr_cycle_count_t when, void *param);

static void schedule_next_event(void)
{
    avr_cycle_timer_cancel(avr, pulse_timer, NULL);
    if (n_events == 0)
        return;
    avr_cycle_count_t at = events[0].at;
    avr_cycle_timer_register(avr, at > avr->cycle ? at - avr->cycle : 0, pulse_timer, NULL);
}

static int add_event(avr_cycle_count_t at, uint8_t level)
{
    if (n_events == sizeof events / sizeof events[0])
        return -1;
    size_t i = n_events++;
    while (i > 0 && events[i - 1].at > at) {
        events[i] = events[i - 1];
        i--;
    }
    events[i].at = at;
    events[i].level = level;
    return 0;
}

static avr_cycle_count_t pulse_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)when;
    (void)param;
    while (n_events && events[0].at <= a->cycle) {
        uint8_t level = events[0].level;
        memmove(&events[0], &events[1], (n_events - 1) * sizeof events[0]);
        n_events--;
        avr_raise_irq(icp_irq, level);
        if (level) {
            /* ICR1 as the capture latched it just now (simavr latches it synchronously in the
             * pin's notification): the tick the firmware will take for this edge. A test can
             * then aim a transition at an exact Timer1 value (firmware/README.md). */
            say("pulse %llu %u\n", (unsigned long long)a->cycle,
                (unsigned)(a->data[ICR1_ADDR] | (a->data[ICR1_ADDR + 1] << 8)));
            if (sync_period) {
                add_event(a->cycle + sync_period, 1);
                add_event(a->cycle + sync_width, 0);
            }
        }
    }
    schedule_next_event();
    return 0;
}

/* ---- running ------------------------------------------------------------------------- */

/* Emulated sleep costs no wall-clock time: the lockstep host sets the pace. */
static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long;
}

static avr_cycle_count_t stop_timer(avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a;
    (void)when;
    (void)param;
    return 0; /* only there to end a sleep exactly at the requested cycle */
}

/* ---- resets and hangs ------------------------------------------------------------------ */

/* simavr 1.6's avr_reset (which its watchdog calls when it fires) empties the whole
 * cycle-timer pool, the harness's timers included: without them the pty is never read
 * again (the chip came back but answered nothing), pulses stop and a "run" could sleep past
 * its target. An io module's reset hook runs after that, on every reset: it re-arms them. */
static void on_reset(avr_io_t *io)
{
    (void)io;
    uart_xoff = 0; /* the reset emptied the UART's receive FIFO */
    avr_cycle_timer_register(avr, POLL_CYCLES, poll_timer, NULL);
    schedule_next_event();
    if (run_target > avr->cycle)
        avr_cycle_timer_register(avr, run_target - avr->cycle, stop_timer, NULL);
    say("reset %llu\n", (unsigned long long)avr->cycle);
}

static avr_io_t reset_hook = {.kind = "harness", .reset = on_reset};

/* A hung firmware, whatever the bug: the CPU leaves the firmware's code for a loop written
 * into the last flash words (a 328P without a bootloader leaves them unused) that only a
 * reset leaves: "cli" then "rjmp" to itself; with "irq", "sei" then "rjmp" to itself, so
 * interrupts keep running and return into the loop, as when the main loop is stuck waiting
 * for something that never comes. (The words stay, unreached, after the reset.) */
#define HANG_PC 0x7FF8u /* byte address, as avr->pc */

static void hang(int interrupts_on)
{
    static const uint8_t loops[8] = {
        0xF8, 0x94, 0xFF, 0xCF, /* cli; rjmp .-2 (little endian) */
        0x78, 0x94, 0xFF, 0xCF, /* sei; rjmp .-2 */
    };
    memcpy(avr->flash + HANG_PC, loops, sizeof loops);
    avr->pc = interrupts_on ? HANG_PC + 4 : HANG_PC;
    if (avr->state == cpu_Sleeping)
        avr->state = cpu_Running;
}

static int run_until(avr_cycle_count_t target)
{
    run_target = target;
    if (target > avr->cycle)
        avr_cycle_timer_register(avr, target - avr->cycle, stop_timer, NULL);
    while (avr->cycle < target) {
        int state = avr_run(avr);
        if (state == cpu_Done || state == cpu_Crashed) {
            say("error firmware stopped (state %d) at cycle %llu\n", state,
                (unsigned long long)avr->cycle);
            return -1;
        }
    }
    return 0;
}

static int handle_line(char *line)
{
    unsigned long long a = 0, b = 0;
    if (sscanf(line, "run %llu", &a) == 1) {
        if (run_until(a) < 0)
            return -1;
        say("at %llu\n", (unsigned long long)avr->cycle);
    } else if (sscanf(line, "pulse %llu %llu", &a, &b) == 2) {
        if (a < avr->cycle || b == 0) {
            say("error pulse at cycle %llu width %llu: must start at or after the current cycle "
                "%llu and last at least 1 cycle\n", a, b, (unsigned long long)avr->cycle);
        } else if (add_event(a, 1) < 0 || add_event(a + b, 0) < 0) {
            say("error too many pulses queued (at most %d)\n", MAX_PULSES);
        } else {
            schedule_next_event();
            say("ok\n");
        }
    } else if (sscanf(line, "drop_tx %llu", &a) == 1) {
        drop_tx = a;
        say("ok\n");
    } else if (strncmp(line, "hang", 4) == 0) {
        hang(strstr(line + 4, "irq") != NULL);
        say("ok\n");
    } else if (strncmp(line, "quit", 4) == 0) {
        return 1;
    } else {
        say("error unknown command %s (run N | pulse M W | drop_tx N | hang [irq] | quit)\n",
            line);
    }
    return 0;
}

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void usage(void)
{
    fprintf(stderr, "usage: harness FIRMWARE.elf [--realtime] [--sync-hz F]\n");
    exit(2);
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    int realtime = 0;
    double sync_hz = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--realtime"))
            realtime = 1;
        else if (!strcmp(argv[i], "--sync-hz") && i + 1 < argc)
            sync_hz = atof(argv[++i]);
        else if (argv[i][0] != '-' && !elf)
            elf = argv[i];
        else
            usage();
    }
    if (!elf)
        usage();
    avr_global_logger_set(quiet_logger);

    elf_firmware_t fw;
    memset(&fw, 0, sizeof fw);
    if (elf_read_firmware(elf, &fw) != 0) {
        fprintf(stderr, "harness: cannot read %s: build it with `make -C firmware`\n", elf);
        return 1;
    }
    strcpy(fw.mmcu, "atmega328p");
    fw.frequency = HZ;
    avr = avr_make_mcu_by_name(fw.mmcu);
    if (!avr) {
        fprintf(stderr, "harness: this libsimavr has no atmega328p\n");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = HZ;
    avr->sleep = no_sleep;
    avr->log = LOG_WARNING;
    avr_register_io(avr, &reset_hook);

    int slave = -1;
    char name[256];
    if (openpty(&pty_master, &slave, name, NULL, NULL) != 0) {
        perror("harness: openpty");
        return 1;
    }
    struct termios tio;
    tcgetattr(slave, &tio);
    cfmakeraw(&tio);
    tcsetattr(slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    /* The slave stays open here too, so a host that closes and reopens it never leaves the
     * master without a peer (reads would fail with EIO). */

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_xoff, NULL);
    icp_irq = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), 0);
    avr_raise_irq(icp_irq, 0);
    watch_pin('B', 1, &pins[0]);
    watch_pin('B', 2, &pins[1]);
    watch_pin('D', 4, &pins[2]);
    if (getenv("HARNESS_TRACE_PORTB"))
        avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_REG_PORT),
                                on_portb, NULL);
    avr_cycle_timer_register(avr, POLL_CYCLES, poll_timer, NULL);

    say("pty %s\n", name);
    say("ready %llu %llu\n", (unsigned long long)avr->cycle, (unsigned long long)HZ);

    char line[256];
    if (!realtime) {
        while (fgets(line, sizeof line, stdin)) {
            int r = handle_line(line);
            if (r)
                return r < 0 ? 1 : 0;
        }
        return 0;
    }

    if (sync_hz > 0) {
        sync_period = (avr_cycle_count_t)(HZ / sync_hz);
        sync_width = sync_period / 4;
        add_event(avr->cycle + sync_period, 1);
        add_event(avr->cycle + sync_period + sync_width, 0);
        schedule_next_event();
    }
    fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    double t0 = wall_s();
    size_t used = 0;
    for (;;) {
        if (run_until(avr->cycle + HZ / 2000) < 0) /* 0.5 ms of emulated time */
            return 1;
        double ahead = (double)avr->cycle / HZ - (wall_s() - t0);
        if (ahead > 0)
            usleep((useconds_t)(ahead * 1e6));
        ssize_t n = read(0, line + used, sizeof line - 1 - used);
        if (n == 0)
            return 0; /* the host went away */
        if (n > 0) {
            used += (size_t)n;
            line[used] = 0;
            char *nl;
            while ((nl = strchr(line, '\n'))) {
                *nl = 0;
                int r = handle_line(line);
                if (r)
                    return r < 0 ? 1 : 0;
                memmove(line, nl + 1, used - (size_t)(nl + 1 - line) + 1);
                used -= (size_t)(nl + 1 - line);
            }
            if (used == sizeof line - 1)
                used = 0; /* an endless line: drop it */
        }
    }
}
