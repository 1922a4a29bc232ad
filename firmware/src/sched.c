#include "sched.h"

#include <string.h>

/* Recomputes s->early from the parked FIREs (after any change to them or to the frame). */
static void scan_early(sched_t *s)
{
    s->early[0] = s->early[1] = NO_EARLY;
    for (uint8_t i = 0; i < SCHED_PENDING; i++) {
        const pending_t *p = &s->pend[i];
        if (p->used && p->out < 2 && p->frame == s->frame + 1 && p->delay < s->early[p->out]) {
            s->early[p->out] = p->delay;
            s->early_slot[p->out] = i;
        }
    }
}

void sched_init(sched_t *s)
{
    memset(s, 0, sizeof *s);
    scan_early(s);
    s->out[OUT_LEFT].max_hold = DEFAULT_MAX_HOLD_FLIPPER;
    s->out[OUT_RIGHT].max_hold = DEFAULT_MAX_HOLD_FLIPPER;
    s->out[OUT_START].max_hold = DEFAULT_MAX_HOLD_START;
}

static void cut_to_max_hold(sched_t *s, out_sched_t *o, interval_t *iv)
{
    if ((tick_t)(iv->off - iv->on) > o->max_hold) {
        iv->off = iv->on + o->max_hold;
        s->clamped++;
    }
}

/* sched_add with the lead `on` needs over `now`. */
static uint8_t add_lead(sched_t *s, uint8_t out, tick_t on, tick_t hold, tick_t now,
                        tick_t lead)
{
    if (out >= N_OUT)
        return ST_BAD_OUTPUT;
    if (hold < MIN_HOLD_TICKS || hold > MAX_MAX_HOLD)
        return ST_BAD_VALUE;
    if (tick_diff(on, now) < (int32_t)lead)
        return ST_LATE;
    out_sched_t *o = &s->out[out];
    interval_t m = {on, on + hold};
    interval_t keep[SCHED_SLOTS + 1];
    uint8_t k = 0, merged_at = 0xFF, merged_active = 0;
    /* The list is sorted and disjoint, so the intervals that touch the new one are
     * contiguous: copy those before, fold the touching ones into m, copy those after. */
    for (uint8_t i = 0; i < o->n; i++) {
        interval_t q = o->q[i];
        if (tick_diff(q.off + MIN_GAP_TICKS, m.on) < 0 ||
            tick_diff(q.on, m.off + MIN_GAP_TICKS) > 0) {
            if (merged_at == 0xFF && tick_diff(q.on, m.off) > 0) {
                merged_at = k;
                keep[k++] = m;
            }
            if (k > SCHED_SLOTS)
                return ST_BUSY;
            keep[k++] = q;
            continue;
        }
        if (i == 0 && o->active)
            merged_active = 1;
        if (merged_at == 0xFF) {
            merged_at = k;
            keep[k++] = m;
        }
        interval_t *mm = &keep[merged_at];
        if (tick_diff(q.on, mm->on) < 0)
            mm->on = q.on;
        if (tick_diff(q.off, mm->off) > 0)
            mm->off = q.off;
        m = *mm;
    }
    if (merged_at == 0xFF) {
        merged_at = k;
        keep[k++] = m;
    }
    if (k > SCHED_SLOTS)
        return ST_BUSY;
    cut_to_max_hold(s, o, &keep[merged_at]);
    memcpy(o->q, keep, k * sizeof keep[0]);
    o->n = k;
    /* Only q[0] can be the pressed one; merging into it keeps it pressed. */
    o->active = o->active && (merged_at != 0 || merged_active);
    return ST_OK;
}

uint8_t sched_add(sched_t *s, uint8_t out, tick_t on, tick_t hold, tick_t now)
{
    return add_lead(s, out, on, hold, now, SCHED_LEAD);
}

tick_t sched_min_delay(tick_t delay)
{
    return delay < MIN_DELAY_TICKS ? MIN_DELAY_TICKS : delay;
}

uint8_t sched_fire(sched_t *s, uint8_t out, uint32_t frame, tick_t delay, tick_t hold,
                   tick_t now)
{
    if (out >= N_OUT)
        return ST_BAD_OUTPUT;
    if (hold < MIN_HOLD_TICKS || hold > MAX_MAX_HOLD)
        return ST_BAD_VALUE;
    if (delay > MAX_DELAY_TICKS)
        return ST_TOO_FAR;
    if (frame == 0 || (frame <= s->frame && s->frame - frame >= FRAME_RING))
        return ST_FRAME_GONE;
    uint8_t clamp = delay < MIN_DELAY_TICKS;
    delay = sched_min_delay(delay);
    uint8_t st = ST_BUSY;
    if (frame <= s->frame) {
        st = sched_add(s, out, s->edge[frame % FRAME_RING] + delay, hold, now);
    } else if (frame - s->frame > MAX_FRAMES_AHEAD) {
        return ST_TOO_FAR;
    } else {
        for (uint8_t i = 0; i < SCHED_PENDING; i++) {
            pending_t *p = &s->pend[i];
            if (!p->used) {
                p->used = 1;
                p->out = out;
                p->frame = frame;
                p->delay = delay;
                p->hold = hold;
                p->asap = clamp;
                st = ST_OK;
                scan_early(s);
                break;
            }
        }
    }
    if (st == ST_OK && clamp)
        s->delay_clamped++;
    return st;
}

uint8_t sched_on_frame(sched_t *s, tick_t edge, tick_t now)
{
    uint8_t changed = 0;
    s->frame++;
    s->edge[s->frame % FRAME_RING] = edge;
    for (uint8_t i = 0; i < SCHED_PENDING; i++) {
        pending_t *p = &s->pend[i];
        if (!p->used || p->frame != s->frame)
            continue;
        p->used = 0;
        /* No SCHED_LEAD here: this runs in the capture interrupt, which arms the compare
         * at once (the output checks that it still can, and drops the press if not). */
        uint8_t st = add_lead(s, p->out, edge + p->delay, p->hold, now, 0);
        if (st == ST_OK)
            changed |= (uint8_t)(1u << p->out);
        else if (st == ST_LATE)
            s->late_drops++;
        else
            s->busy_drops++;
    }
    scan_early(s);
    return changed;
}

void sched_release(sched_t *s, uint8_t out, tick_t now)
{
    out_sched_t *o = &s->out[out];
    tick_t t = now + SCHED_LEAD;
    if (o->active && tick_diff(o->q[0].off, t) > 0)
        o->q[0].off = t;
}

void sched_cancel(sched_t *s, uint8_t out)
{
    out_sched_t *o = &s->out[out];
    o->n = o->active ? 1 : 0;
    for (uint8_t i = 0; i < SCHED_PENDING; i++)
        if (s->pend[i].out == out)
            s->pend[i].used = 0;
    scan_early(s);
}

uint8_t sched_next(sched_t *s, uint8_t out, tick_t now, tick_t slack, tick_t *t, uint8_t *level)
{
    out_sched_t *o = &s->out[out];
    while (o->n) {
        if (o->active) {
            *t = o->q[0].off;
            *level = 0;
            return 1;
        }
        if (tick_diff(now, o->q[0].on) > (int32_t)slack) {
            /* Its time passed unfired (the output could not act in time): a late shot
             * is a different shot, so it is dropped, never fired late. */
            memmove(&o->q[0], &o->q[1], (o->n - 1) * sizeof o->q[0]);
            o->n--;
            s->late_drops++;
            continue;
        }
        *t = o->q[0].on;
        *level = 1;
        return 1;
    }
    return 0;
}

void sched_drop_late(sched_t *s, uint8_t out)
{
    out_sched_t *o = &s->out[out];
    if (o->n && !o->active) {
        memmove(&o->q[0], &o->q[1], (o->n - 1) * sizeof o->q[0]);
        o->n--;
        s->late_drops++;
    }
}

void sched_done(sched_t *s, uint8_t out, uint8_t level)
{
    out_sched_t *o = &s->out[out];
    if (level) {
        o->active = 1;
        return;
    }
    if (o->n) {
        memmove(&o->q[0], &o->q[1], (o->n - 1) * sizeof o->q[0]);
        o->n--;
    }
    o->active = 0;
}

void sched_set_max_hold(sched_t *s, uint8_t out, tick_t max_hold)
{
    out_sched_t *o = &s->out[out];
    o->max_hold = max_hold;
    for (uint8_t i = 0; i < o->n; i++)
        cut_to_max_hold(s, o, &o->q[i]);
}
