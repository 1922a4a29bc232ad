/* Scheduler: what each output should do and when, in 32-bit Timer1 ticks (0.5 us).
 *
 * Pure logic with no hardware access, so the host unit tests run it as is. Each output keeps
 * a sorted list of disjoint press intervals [on, off); q[0] is the one pressed now when
 * `active`. Outputs (outputs.c) ask for the next transition and report it done. FIRE commands
 * for frames not captured yet wait in `pend` until their sync edge arrives. Times compare
 * with signed differences, so the 2147 s wrap of the 32-bit tick count is harmless.
 */
#ifndef SCHED_H
#define SCHED_H

#include <stdint.h>

#include "config.h"

typedef uint32_t tick_t;

#define SCHED_SLOTS 8   /* press intervals per output */
#define SCHED_PENDING 8 /* FIREs waiting for their frame */
#define FRAME_RING 8    /* recent sync edges a FIRE may still refer to */

/* Command status codes (also the ack's status byte; PROTOCOL.md). */
enum {
    ST_OK = 0,
    ST_BAD_OUTPUT = 2,
    ST_BAD_LENGTH = 3,
    ST_UNKNOWN = 4,
    ST_LATE = 5,
    ST_FRAME_GONE = 6,
    ST_BUSY = 7,
    ST_BAD_VALUE = 8,
    ST_TOO_FAR = 9,
};

typedef struct {
    tick_t on, off;
} interval_t;

typedef struct {
    interval_t q[SCHED_SLOTS];
    uint8_t n;
    uint8_t active;
    tick_t max_hold;
} out_sched_t;

typedef struct {
    uint8_t used, out;
    uint8_t asap; /* asked for a delay under MIN_DELAY_TICKS: as soon as it can after the edge */
    uint32_t frame;
    tick_t delay, hold;
} pending_t;

typedef struct {
    out_sched_t out[N_OUT];
    pending_t pend[SCHED_PENDING];
    uint32_t frame; /* sync edges captured so far: frame n is the n-th edge (n >= 1) */
    tick_t edge[FRAME_RING];
    uint16_t late_drops, busy_drops, clamped, delay_clamped, asap_late;
    /* Per compare output (left, right): the shortest delay of a FIRE parked for frame + 1
     * (NO_EARLY: none) and its slot in pend; kept up to date here so that the capture
     * interrupt can arm it at once (outputs.c outputs_arm_parked). */
    tick_t early[2];
    uint8_t early_slot[2];
} sched_t;

#define NO_EARLY 0xFFFFFFFFUL

void sched_init(sched_t *s);

/* Press `out` over [on, on + hold), merged with intervals closer than MIN_GAP_TICKS and cut
 * to max_hold; a hold under MIN_HOLD_TICKS is ST_BAD_VALUE.
 * ST_LATE when `on` is under SCHED_LEAD ahead of now, ST_BUSY when the list is full. */
uint8_t sched_add(sched_t *s, uint8_t out, tick_t on, tick_t hold, tick_t now);

/* The delay a FIRE keeps: at least MIN_DELAY_TICKS (config.h). */
tick_t sched_min_delay(tick_t delay);

/* Press `out` at (sync edge of `frame`) + delay for `hold`: scheduled at once when the edge
 * is known, otherwise parked until sched_on_frame captures it. A delay under MIN_DELAY_TICKS
 * becomes MIN_DELAY_TICKS (counted in delay_clamped when the FIRE is accepted). */
uint8_t sched_fire(sched_t *s, uint8_t out, uint32_t frame, tick_t delay, tick_t hold,
                   tick_t now);

/* A sync edge was latched at `edge`: counts the frame and resolves its parked FIREs (those
 * whose edge + delay has passed at `now` are dropped and counted, never fired late).
 * Returns the outputs (bit i) that got a new press, for the caller to arm first. */
uint8_t sched_on_frame(sched_t *s, tick_t edge, tick_t now);

/* Releases `out` at now + SCHED_LEAD if it is pressed; queued future presses stay. */
void sched_release(sched_t *s, uint8_t out, tick_t now);

/* Drops `out`'s queued presses and parked FIREs; a press in progress is kept. */
void sched_cancel(sched_t *s, uint8_t out);

/* Next transition of `out`: returns 1 and *t / *level (1 press, 0 release), or 0 when idle.
 * A press more than `slack` ticks overdue is dropped and counted as late (0 for the compare
 * outputs, which act on the exact tick; one tick period for the interrupt-driven output).
 */
uint8_t sched_next(sched_t *s, uint8_t out, tick_t now, tick_t slack, tick_t *t,
                   uint8_t *level);

/* Drops the press sched_next returned (the output can no longer make it on time). */
void sched_drop_late(sched_t *s, uint8_t out);

/* The output performed the transition that sched_next returned. */
void sched_done(sched_t *s, uint8_t out, uint8_t level);

/* Sets the longest press of `out`; an interval in progress is cut to it at once. */
void sched_set_max_hold(sched_t *s, uint8_t out, tick_t max_hold);

static inline int32_t tick_diff(tick_t a, tick_t b) { return (int32_t)(a - b); }

#endif
