/* Output pins: left flipper OC1A (PB1), right flipper OC1B (PB2), start PD4.
 *
 * The flippers switch in hardware on a Timer1 compare match (exact to the tick, whatever
 * the interrupt latency); the start output is switched from the 1 kHz tick interrupt.
 * Every pin is driven low before anything else runs at reset. */
#ifndef OUTPUTS_H
#define OUTPUTS_H

#include <stdint.h>

#include "sched.h"

/* Drives every output low; first thing main() does. */
void outputs_init(void);

/* Arms, first thing in the capture interrupt of the sync edge latched at `edge` (before
 * sched_on_frame counts it), each idle flipper's earliest FIRE parked for that frame with a
 * delay under 1 ms, at edge + delay: the scheduler's bookkeeping takes ~80 us on the part,
 * longer than MIN_DELAY_TICKS. Only a channel with nothing queued, pressed or armed: its
 * schedule then becomes exactly that press, which service_hw finds armed and leaves. */
void outputs_arm_parked(tick_t edge);

/* Arms the compare outputs in `mask` (bit 0 left, bit 1 right) for their next transition
 * now; the capture interrupt calls it first for the presses a sync edge just released. */
void outputs_arm(uint8_t mask);

/* Starts the 1 kHz tick (Timer0) that runs the host watchdog and the start output. */
void tick_init(void);

#endif
