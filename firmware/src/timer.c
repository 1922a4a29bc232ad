#include "timer.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "fw.h"
#include "outputs.h"
#include "port.h"
#include "timebase.h"

extern fw_t g_fw;

static volatile uint16_t ovf_count; /* Timer1 wraps counted: the high half of the time */

void timer_init(void)
{
    /* Normal mode (WGM 0), clk/8. The noise canceller rejects spikes under 4 CPU cycles on
     * the opto-isolated sync line at the price of a constant 4-cycle (1/2 tick) lag. */
    TCNT1 = 0;
    TCCR1B = _BV(ICNC1) | _BV(ICES1) | _BV(CS11);
    TIMSK1 = _BV(ICIE1) | _BV(TOIE1) | _BV(OCIE1A) | _BV(OCIE1B);
}

static tick_t extend(uint16_t lo)
{
    return tick_extend(ovf_count, lo, (TIFR1 & _BV(TOV1)) != 0);
}

tick_t port_now(void) { return extend(TCNT1); }

ISR(TIMER1_OVF_vect) { ovf_count++; }

/* The sync edge is latched into ICR1 by the hardware: interrupt latency does not move it.
 * ICR1 holds the tick the edge falls in (a floor); on the part the pin synchroniser, edge
 * detector and noise canceller delay the latch by a fixed ~7 system cycles, under a tick, so
 * it is not compensated (README.md, "Compare timing").
 * The short FIREs parked for this frame are armed here before anything else, so that a delay
 * of MIN_DELAY_TICKS after the edge is still ahead of the compare write (config.h). */
ISR(TIMER1_CAPT_vect)
{
    tick_t edge = extend(ICR1);
    outputs_arm_parked(edge);
    /* `now` = the edge: the scheduler keeps every parked press (edge + delay is never before
     * it), so it agrees with what was just armed; the outputs drop those that are too late
     * by now (service_hw, counted in late_drops). */
    outputs_arm(sched_on_frame(&g_fw.sched, edge, edge));
    port_outputs_changed();
}
