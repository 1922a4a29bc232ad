/* Extending Timer1's 16-bit count to 32 bits with a software count of its wraps. */
#ifndef TIMEBASE_H
#define TIMEBASE_H

#include <stdint.h>

#include "sched.h"

/* The 32-bit time of a 16-bit Timer1 value `lo` (TCNT1 read now, or ICR1 latched earlier),
 * given the wraps counted so far and whether an overflow is pending (TOV1 set, its interrupt
 * not run yet).
 *
 * The race: a pending overflow belongs to `lo` only if `lo` was taken after the wrap. A value
 * latched just before the wrap is large, one just after is small, and neither can be half a
 * period away (interrupts run within microseconds), so the top bit of `lo` decides. */
static inline tick_t tick_extend(uint16_t wraps, uint16_t lo, uint8_t overflow_pending)
{
    if (overflow_pending && lo < 0x8000u)
        wraps++;
    return ((tick_t)wraps << 16) | lo;
}

#endif
