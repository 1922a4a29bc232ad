#include "outputs.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "fw.h"
#include "port.h"
#include "safety.h"

extern fw_t g_fw;

/* A compare armed less than ARM_GUARD ticks ahead could be passed by TCNT1 before the
 * register write lands (then it would match a whole 32.768 ms wrap later), and one armed
 * more than ARM_WINDOW ahead would match in the current wrap. Both are checked on every
 * 1 ms tick, so anything due enters the window long before it is needed. EARLY_GUARD is
 * the same guard for the capture interrupt's early arming, checked against a time read just
 * before its writes: it covers those few instructions (its waits, for Timer1's wrap and the
 * other channel, come before that read, so write_ocr does not wait); simavr 1.6 also misses
 * a match armed under ~28 ticks ahead (measured: 24 missed, 32 never did; since 1.2 the
 * match is one tick before the transition the guards are checked on, 31 ticks: none missed
 * in the parked-fire floor runs, README.md). With the interrupt's entry it bounds
 * MIN_DELAY_TICKS (config.h). */
#define ARM_GUARD 48u
#ifndef EARLY_GUARD
#define EARLY_GUARD 32u
#endif
#define ARM_WINDOW 0xC000u
/* A transition of the other channel due within this of the time read before a TCCR1A /
 * OCR1x write is waited for (settle_other): it must cover the check-to-write path (settle,
 * com_mode, write_ocr with its wrap wait: ~10-20 ticks; 8 was measured too short). */
#define SETTLE_TICKS 32u
/* FIREs parked with a delay under this are armed by the capture interrupt before the
 * scheduler's bookkeeping (outputs_arm_parked); longer ones have time for the regular path. */
#define EARLY_ARM_MAX (1UL * TICKS_PER_MS)
/* The start output acts on the 1 ms tick: it may be one tick late, by design. */
#define SW_SLACK (2u * TICKS_PER_MS)

static struct {
    uint8_t armed, level;
    tick_t t;
} hw[2];
static uint8_t pin_level[2]; /* OC1A/OC1B latch: the level after the last transition */

void outputs_init(void)
{
    PORTB &= (uint8_t)~(_BV(PB1) | _BV(PB2));
    DDRB |= _BV(PB1) | _BV(PB2);
    PORTD &= (uint8_t)~_BV(PD4);
    DDRD |= _BV(PD4);
    TCCR1A = 0; /* compare outputs disconnected: the pins follow PORTB, low */
}

/* Sets PORTB's bit of channel c to `level`, and no other bit, in one instruction (SBI/CBI).
 *
 * Why: an idle channel is disconnected from its compare unit (COM1x = 0) and driven from
 * PORTB holding its level, and simavr 1.6 re-drives every output pin of a port from PORTB on
 * any write to it (and reads PINB of an output back from PORTB). A toggle match there also
 * updates the channel's PORTB bit, so the other channel's bit is always its pin's level and
 * must be left as it is: firmware 1.1 rewrote it from its schedule, read from the time a few
 * ticks before the write, and a match of that channel in between was undone (seen once the
 * compare matched at the very tick of its transition, write_ocr: a press cut 6 ticks after
 * its edge). A single-bit read-modify-write instruction leaves no such window. (On the real
 * part a connected channel ignores PORTB; a disconnected one holds the level disarm set.) */
static void port_level(uint8_t c, uint8_t level)
{
    if (c == 0) {
        if (level)
            PORTB |= _BV(PB1);
        else
            PORTB &= (uint8_t)~_BV(PB1);
    } else {
        if (level)
            PORTB |= _BV(PB2);
        else
            PORTB &= (uint8_t)~_BV(PB2);
    }
}

/* Connects channel c to its compare unit in "toggle on match" mode.
 *
 * An armed transition always goes to the opposite of the present level, so a toggle makes
 * it on the part exactly as "set" or "clear" would. Why toggle: simavr 1.6 applies PWM
 * rules in normal mode, so a channel in "set" or "clear" mode is driven to the opposite of
 * that action on every Timer1 wrap, which undoes a transition made just before a wrap whose
 * interrupt has not run yet; "toggle" has no wrap action there, and its match also updates
 * PORTB. The channel is disconnected again right after its transition (before the same
 * OCR1x could match again, 32.768 ms later). */
static void com_mode(uint8_t c, uint8_t level)
{
    (void)level;
    uint8_t shift = c == 0 ? COM1A0 : COM1B0;
    uint8_t v = TCCR1A & (uint8_t)~(3u << shift);
    TCCR1A = v | (uint8_t)(1u << shift);
}

/* Disconnects channel c from its compare unit, the pin held at its level from PORTB.
 *
 * Why: a connected idle channel would toggle at the stale OCR1x on the next wrap. On the
 * real part the OC1x latch, which only an armed match changes, equals the pin level
 * whenever the channel is connected again. */
static void disarm(uint8_t c)
{
    port_level(c, pin_level[c]);
    uint8_t shift = c == 0 ? COM1A0 : COM1B0;
    TCCR1A &= (uint8_t)~(3u << shift);
    hw[c].armed = 0;
}

/* Records a transition of channel c that the compare unit has made but whose interrupt has
 * not run yet, and disconnects the channel. Why: every OCR1x write makes simavr 1.6 apply
 * the wrap action of each connected channel, which would undo such a fresh transition. */
static void settle(uint8_t c, tick_t now)
{
    if (hw[c].armed && tick_diff(hw[c].t, now) <= 0) {
        pin_level[c] = hw[c].level;
        hw[c].armed = 0;
        sched_done(&g_fw.sched, c, pin_level[c]);
        disarm(c);
    }
}

/* Programs channel c's compare so that its pin switches at tick `t` (the low 16 bits of
 * the transition time): OCR1x = t - 1. Never written within 4 ticks of a Timer1 wrap.
 *
 * Why t - 1: when TCNT1 equals OCR1x the comparator signals a match, and the match sets
 * OCF1x and drives OC1x at the NEXT timer clock (ATmega328P datasheet, 16-bit
 * Timer/Counter1, Output Compare Units and its timing diagrams), i.e. when TCNT1 becomes
 * OCR1x + 1; simavr 1.6 does the same (a match (OCR1x + 1) x 8 cycles after the wrap).
 * OCR1x = t would switch the pin one tick late. Every caller keeps its guards on `t`, the
 * instant the pin changes, so the match itself is one tick nearer than they check: ARM_GUARD
 * and EARLY_GUARD were sized with that tick to spare.
 * The one exception: simavr 1.6 never matches OCR1x = 0 (it takes 0 for "no compare"), so a
 * transition at t = 1 (mod 2^16) is written as OCR1x = 1 and comes one tick late (at most
 * 1 in 65536 transitions; on the part too, which keeps the firmware one binary).
 *
 * Why the wait: simavr 1.6 re-times Timer1 on every OCR1x write from the last overflow, and
 * a write in the few cycles between the wrap and its processing loses that overflow (the
 * extended clock then jumps back 32.768 ms). The wait is at most 4 us and harmless on the
 * part. */
static void write_ocr(uint8_t c, uint16_t t)
{
    uint16_t v = (uint16_t)(t - 1u);
    if (v == 0)
        v = 1;
    while ((uint16_t)(TCNT1 + 4u) < 8u)
        ;
    /* No TIFR1 write to drop a stale match flag: simavr 1.6 then clears every pending
     * Timer1 flag, overflow and capture included (lost wraps, lost frames). A stale match
     * only runs the compare interrupt once more, which finds nothing to do. */
    if (c == 0)
        OCR1A = v;
    else
        OCR1B = v;
}

/* True while TCNT1 is within 12 ticks before or 8 after a wrap: write_ocr's own wait zone
 * (4 each side) and the few ticks com_mode takes to get there. */
static inline uint8_t near_wrap(void) { return (uint16_t)(TCNT1 + 12u) < 20u; }

/* Settles the other channel than c before c's TCCR1A / OCR1x writes, waiting out its
 * transition when that is due within SETTLE_TICKS of `now`; returns the time it ends at.
 *
 * Why: those writes make simavr 1.6 re-time Timer1 and apply the wrap action of each
 * connected channel, which undoes a transition that its interrupt has not recorded yet
 * (settle). The compare matches at the very tick of its transition (write_ocr), so one
 * checked as "not yet" from a time read a few instructions before the write could be made
 * in between (seen: a press cut 2 cycles after its edge). Inlined: the capture interrupt's
 * early arming pays only a flag test when the other channel is idle. */
static inline __attribute__((always_inline)) tick_t settle_other(uint8_t c, tick_t now)
{
    uint8_t o = (uint8_t)(1u - c);
    if (!hw[o].armed)
        return now;
    int32_t d = tick_diff(hw[o].t, now);
    if (d > 0 && d <= (int32_t)SETTLE_TICKS)
        while (tick_diff(hw[o].t, now = port_now()) > 0)
            ;
    settle(o, now);
    return now;
}

/* Makes ready to connect channel c and write its OCR1x on the regular path: clear of
 * Timer1's wrap (so that write_ocr will not wait: the other channel could match in a wait)
 * and with the other channel settled (settle_other); settling can take long enough to reach
 * the wrap, hence the loop. */
static void fence(uint8_t c)
{
    for (;;) {
        while (near_wrap())
            ;
        settle_other(c, port_now());
        if (!near_wrap())
            return;
    }
}

static void service_hw_full(uint8_t c, tick_t now) __attribute__((noinline));

/* Brings compare channel c up to date with its schedule. An idle, disconnected channel has
 * nothing to arm and PORTB already holds its pin (disarm would change nothing): that check
 * is inlined ahead of the full path, whose call alone costs ~120 cycles. Why: the 1 kHz
 * tick runs this for both channels, and a capture interrupt falling in it waits. */
static inline __attribute__((always_inline)) void service_hw(uint8_t c, tick_t now)
{
    if (!hw[c].armed && !g_fw.sched.out[c].n &&
        !(TCCR1A & (uint8_t)(3u << (c == 0 ? COM1A0 : COM1B0))))
        return;
    service_hw_full(c, now);
}

static void service_hw_full(uint8_t c, tick_t now)
{
    sched_t *s = &g_fw.sched;
    if (hw[c].armed) {
        int32_t d = tick_diff(hw[c].t, now);
        if (d <= 0) {
            pin_level[c] = hw[c].level;
            hw[c].armed = 0;
            port_level(c, pin_level[c]);
            sched_done(s, c, pin_level[c]);
        } else if (d < (int32_t)ARM_GUARD) {
            return; /* too close to move: let it happen, the compare interrupt follows */
        }
    }
    tick_t t;
    uint8_t level;
    if (!sched_next(s, c, now, 0, &t, &level)) {
        disarm(c);
        return;
    }
    if (hw[c].armed && hw[c].t == t && hw[c].level == level)
        return;
    int32_t d = tick_diff(t, now);
    if (d < (int32_t)ARM_GUARD) {
        if (level) { /* a press that can no longer be made on time */
            sched_drop_late(s, c);
            disarm(c);
            service_hw(c, now);
            return;
        }
        t = now + ARM_GUARD; /* an overdue release: as soon as possible */
    } else if (d > (int32_t)ARM_WINDOW) {
        disarm(c);
        return;
    }
    fence(c);
    com_mode(c, level);
    write_ocr(c, (uint16_t)t);
    hw[c].armed = 1;
    hw[c].level = level;
    hw[c].t = t;
}

static void service_sw(tick_t now)
{
    sched_t *s = &g_fw.sched;
    tick_t t;
    uint8_t level;
    while (sched_next(s, OUT_START, now, SW_SLACK, &t, &level) && tick_diff(t, now) <= 0) {
        if (level)
            PORTD |= _BV(PD4);
        else
            PORTD &= (uint8_t)~_BV(PD4);
        sched_done(s, OUT_START, level);
    }
}

void port_outputs_changed(void)
{
    tick_t now = port_now();
    service_hw(0, now);
    service_hw(1, now);
    service_sw(now);
}

void outputs_arm_parked(tick_t edge)
{
    sched_t *s = &g_fw.sched;
    for (uint8_t c = 0; c < 2; c++) {
        tick_t delay = s->early[c]; /* for the edge just latched, not counted yet */
        if (delay >= EARLY_ARM_MAX || hw[c].armed || pin_level[c] || s->out[c].n)
            continue; /* none, or not idle: the scheduler's order decides */
        /* Clear of the wrap and the other channel settled first (rarely a wait: up to 20
         * ticks, up to 32): they count against EARLY_GUARD below. */
        while (near_wrap())
            ;
        tick_t now = settle_other(c, port_now());
        tick_t t = edge + delay;
        if (tick_diff(t, now) < (int32_t)EARLY_GUARD) {
            pending_t *p = &s->pend[s->early_slot[c]];
            if (!p->asap)
                continue; /* too late: sched_on_frame and service_hw drop it, counted */
            /* "As soon as possible after the edge" (a delay under MIN_DELAY_TICKS), and
             * another interrupt held this one back: as soon as possible it is. The parked
             * delay follows, so that the scheduler's press is this one. */
            t = now + EARLY_GUARD;
            p->delay = t - edge;
            s->asap_late++;
        }
        com_mode(c, 1);
        write_ocr(c, (uint16_t)t);
        hw[c].armed = 1;
        hw[c].level = 1;
        hw[c].t = t;
    }
}

void outputs_arm(uint8_t mask)
{
    for (uint8_t c = 0; c < 2; c++)
        if (mask & (1u << c))
            service_hw(c, port_now());
}

uint8_t port_outputs_state(void)
{
    uint8_t b = PINB, d = PIND;
    return (uint8_t)(((b >> PB1) & 1) | (((b >> PB2) & 1) << 1) | (((d >> PD4) & 1) << 2));
}

ISR(TIMER1_COMPA_vect) { service_hw(0, port_now()); }

ISR(TIMER1_COMPB_vect) { service_hw(1, port_now()); }

void tick_init(void)
{
    /* Clock before OCR0A: simavr 1.6 gives the timer its mode only once a clock runs. */
    TCCR0A = _BV(WGM01);            /* CTC */
    TCCR0B = _BV(CS01) | _BV(CS00); /* clk/64 */
    OCR0A = 249;                    /* 16 MHz / 64 / 250 = 1 kHz */
    TIMSK0 = _BV(OCIE0A);
}

ISR(TIMER0_COMPA_vect)
{
    tick_t now = port_now();
    safety_poll(&g_fw, now);
    port_outputs_changed();
}
