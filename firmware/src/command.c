#include "command.h"

#include <string.h>

#include "port.h"
#include "safety.h"

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    put16(p + 2, (uint16_t)(v >> 16));
}

/* Argument bytes each command carries (after magic, seq, cmd). */
static int8_t arg_len(uint8_t cmd)
{
    switch (cmd) {
    case CMD_PING:
    case CMD_STATUS:
        return 0;
    case CMD_PRESS:
        return 5;
    case CMD_RELEASE:
    case CMD_CANCEL:
    case CMD_HOLD:
        return 1;
    case CMD_FIRE:
        return 13;
    case CMD_SET_LIMITS:
        return 14;
    default:
        return -1;
    }
}

static uint8_t header(uint8_t *ack, uint16_t seq, uint8_t cmd, uint8_t status, tick_t time,
                      uint32_t frame)
{
    ack[0] = MAGIC_ACK;
    put16(ack + 1, seq);
    ack[3] = (uint8_t)(cmd | 0x80);
    ack[4] = status;
    put32(ack + 5, time);
    put32(ack + 9, frame);
    return ACK_HEADER;
}

static uint8_t status_body(fw_t *fw, uint8_t *b)
{
    const sched_t *s = &fw->sched;
    b[0] = PROTO_VERSION;
    put16(b + 1, FW_VERSION);
    b[3] = fw->reset_cause;
    b[4] = port_outputs_state();
    b[5] = fw->hb_expired ? 1 : 0;
    put16(b + 6, fw->hb_timeout_ms);
    for (uint8_t i = 0; i < N_OUT; i++)
        put32(b + 8 + 4 * i, s->out[i].max_hold);
    put32(b + 20, MIN_DELAY_TICKS);
    const uint16_t c[11] = {fw->count.frames_ok,   fw->count.malformed,   fw->count.duplicates,
                            fw->count.errors,      s->late_drops,         s->busy_drops,
                            s->clamped,            fw->count.hb_expiries, fw->count.rx_overruns,
                            s->delay_clamped,      s->asap_late};
    for (uint8_t i = 0; i < 11; i++)
        put16(b + 24 + 2 * i, c[i]);
    return STATUS_BODY;
}

/* Applies each of `out` (or all with OUT_ALL) to fn. */
static uint8_t each_output(uint8_t out, void (*fn)(sched_t *, uint8_t, tick_t), sched_t *s,
                           tick_t now)
{
    if (out != OUT_ALL && out >= N_OUT)
        return ST_BAD_OUTPUT;
    for (uint8_t i = 0; i < N_OUT; i++)
        if (out == OUT_ALL || out == i)
            fn(s, i, now);
    return ST_OK;
}

static void cancel_one(sched_t *s, uint8_t out, tick_t now)
{
    (void)now;
    sched_cancel(s, out);
}

static uint8_t set_limits(fw_t *fw, const uint8_t *a)
{
    uint16_t hb = (uint16_t)(a[0] | (a[1] << 8));
    if (hb < MIN_HB_TIMEOUT_MS || hb > MAX_HB_TIMEOUT_MS)
        return ST_BAD_VALUE;
    for (uint8_t i = 0; i < N_OUT; i++) {
        uint32_t mh = get32(a + 2 + 4 * i);
        if (mh == 0 || mh > MAX_MAX_HOLD)
            return ST_BAD_VALUE;
    }
    fw->hb_timeout_ms = hb;
    for (uint8_t i = 0; i < N_OUT; i++)
        sched_set_max_hold(&fw->sched, i, get32(a + 2 + 4 * i));
    return ST_OK;
}

/* Runs a command that changes outputs; called with interrupts disabled. */
static uint8_t execute(fw_t *fw, uint8_t cmd, const uint8_t *a, tick_t now)
{
    sched_t *s = &fw->sched;
    switch (cmd) {
    case CMD_PRESS: {
        uint32_t hold = get32(a + 1);
        if (a[0] < N_OUT && hold == 0)
            hold = s->out[a[0]].max_hold;
        return sched_add(s, a[0], now + SCHED_LEAD, hold, now);
    }
    case CMD_HOLD:
        if (a[0] >= N_OUT)
            return ST_BAD_OUTPUT;
        return sched_add(s, a[0], now + SCHED_LEAD, s->out[a[0]].max_hold, now);
    case CMD_RELEASE:
        return each_output(a[0], sched_release, s, now);
    case CMD_CANCEL:
        return each_output(a[0], cancel_one, s, now);
    case CMD_FIRE:
        return sched_fire(s, a[0], get32(a + 1), get32(a + 5), get32(a + 9), now);
    case CMD_SET_LIMITS:
        return set_limits(fw, a);
    default:
        return ST_OK; /* PING, STATUS: nothing to change */
    }
}

static ack_cache_t *find_recent(fw_t *fw, uint16_t seq, uint16_t crc)
{
    for (uint8_t i = 0; i < DEDUP_WINDOW; i++) {
        ack_cache_t *r = &fw->recent[i];
        if (r->used && r->seq == seq && r->crc == crc)
            return r;
    }
    return 0;
}

uint8_t cmd_handle_crc(fw_t *fw, const uint8_t *p, uint8_t len, uint16_t crc, uint8_t *ack)
{
    if (len < 4 || p[0] != MAGIC_CMD) {
        fw->count.malformed++;
        return 0;
    }
    uint16_t seq = (uint16_t)(p[1] | (p[2] << 8));
    uint8_t cmd = p[3];
    tick_t now;
    uint32_t frame;
    uint8_t st;
    fw->count.frames_ok++;
    int8_t want = arg_len(cmd);
    uint8_t idempotent = cmd == CMD_PING || cmd == CMD_STATUS;
    ack_cache_t *dup = idempotent ? 0 : find_recent(fw, seq, crc);
    {
        PORT_LOCK();
        now = port_now();
        frame = fw->sched.frame;
        safety_feed(fw, now);
        if (dup) {
            st = ST_OK;
        } else if (want < 0) {
            st = ST_UNKNOWN;
        } else if (len != 4 + want) {
            st = ST_BAD_LENGTH;
        } else {
            st = execute(fw, cmd, p + 4, now);
            port_outputs_changed();
        }
        PORT_UNLOCK();
    }
    if (dup) {
        /* Answer a retransmission with the first answer: its command already ran once. */
        fw->count.duplicates++;
        return header(ack, seq, cmd, (uint8_t)(dup->status | ACK_DUPLICATE), dup->time,
                      dup->frame);
    }
    if (st != ST_OK)
        fw->count.errors++;
    else if (cmd == CMD_FIRE && get32(p + 9) < MIN_DELAY_TICKS)
        st = ACK_DELAY_CLAMPED; /* ok, at edge + MIN_DELAY_TICKS: the host learns it here */
    if (!idempotent && want >= 0) {
        ack_cache_t *r = &fw->recent[fw->recent_next];
        fw->recent_next = (uint8_t)((fw->recent_next + 1) % DEDUP_WINDOW);
        r->used = 1;
        r->seq = seq;
        r->crc = crc;
        r->cmd = cmd;
        r->status = st;
        r->time = now;
        r->frame = frame;
    }
    uint8_t n = header(ack, seq, cmd, st, now, frame);
    if (cmd == CMD_STATUS && st == ST_OK)
        n += status_body(fw, ack + n);
    return n;
}

void fw_init(fw_t *fw, uint8_t reset_cause)
{
    memset(fw, 0, sizeof *fw);
    sched_init(&fw->sched);
    fw->hb_timeout_ms = DEFAULT_HB_TIMEOUT_MS;
    fw->hb_expired = 1; /* no host yet: nothing to release until one talks */
    fw->reset_cause = reset_cause;
}
