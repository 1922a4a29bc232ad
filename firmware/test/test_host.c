/* Host unit tests of the portable firmware modules: CRC, COBS, framing, scheduler, commands.
 * `make -C firmware host-test` builds them with the host compiler (with ASan/UBSan) and runs
 * them; the exit status is the number of failed checks. */
#include <stdio.h>
#include <string.h>

#include "cobs.h"
#include "command.h"
#include "crc16.h"
#include "frame.h"
#include "safety.h"
#include "sched.h"
#include "timebase.h"

extern tick_t host_now;
extern fw_t *host_fw;

static int failures, checks;

#define CHECK(cond)                                                                          \
    do {                                                                                     \
        checks++;                                                                            \
        if (!(cond)) {                                                                       \
            failures++;                                                                      \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                           \
        }                                                                                    \
    } while (0)

static void test_crc(void)
{
    CHECK(crc16((const uint8_t *)"123456789", 9) == 0x29B1); /* CRC-16/CCITT-FALSE check */
    CHECK(crc16((const uint8_t *)"", 0) == 0xFFFF);
    uint8_t a[] = {0xB1, 0x01, 0x00, 0x01};
    uint16_t c = crc16(a, 4);
    a[2] ^= 0x10;
    CHECK(crc16(a, 4) != c);
}

static void test_cobs(void)
{
    uint8_t src[200], enc[210], dec[210];
    for (int len = 0; len <= 200; len += 7) {
        for (int i = 0; i < len; i++)
            src[i] = (uint8_t)(i % 5 == 0 ? 0 : i * 37);
        uint8_t n = cobs_encode(src, (uint8_t)len, enc);
        CHECK(memchr(enc, 0, n) == NULL);
        CHECK(cobs_decode(enc, n, dec) == len);
        CHECK(memcmp(src, dec, (size_t)len) == 0);
    }
    uint8_t zeros[3] = {0, 0, 0};
    uint8_t n = cobs_encode(zeros, 3, enc);
    CHECK(n == 4 && enc[0] == 1 && enc[3] == 1);
    uint8_t bad1[] = {5, 1, 2}; /* code points past the end */
    CHECK(cobs_decode(bad1, 3, dec) < 0);
    uint8_t bad2[] = {3, 1, 0}; /* zero inside */
    CHECK(cobs_decode(bad2, 3, dec) < 0);
}

/* Feeds encoded bytes; returns the last framer_feed result and the payload. */
static int8_t feed_all(framer_t *f, const uint8_t *b, uint8_t n, uint8_t *payload, uint8_t *len)
{
    int8_t last = FRAME_NONE;
    for (uint8_t i = 0; i < n; i++) {
        int8_t r = framer_feed(f, b[i], payload, len);
        if (r != FRAME_NONE)
            last = r;
    }
    return last;
}

static void test_framer(void)
{
    framer_t f;
    framer_init(&f);
    uint8_t p[FRAME_MAX_RAW] = {0xB1, 7, 0, CMD_PING}, wire[FRAME_MAX_ENC], out[FRAME_MAX_ENC];
    uint8_t len = 0;
    uint8_t n = frame_encode(p, 4, wire);
    CHECK(wire[n - 1] == 0);
    CHECK(feed_all(&f, wire, n, out, &len) == FRAME_OK);
    CHECK(len == 4 && memcmp(out, p, 4) == 0);
    uint8_t zeros[3] = {0, 0, 0};
    CHECK(feed_all(&f, zeros, 3, out, &len) == FRAME_NONE); /* empty frames are ignored */
    for (uint8_t i = 0; i + 1 < n; i++) {                   /* every single-byte corruption */
        for (uint8_t bit = 0; bit < 8; bit++) {
            uint8_t w[FRAME_MAX_ENC];
            memcpy(w, wire, n);
            w[i] ^= (uint8_t)(1u << bit);
            int8_t r = feed_all(&f, w, n, out, &len);
            CHECK(r == FRAME_BAD || (w[i] == 0 && r != FRAME_OK));
            framer_init(&f);
        }
    }
    uint8_t longer[FRAME_MAX_ENC + 10];
    memset(longer, 0x11, sizeof longer);
    longer[sizeof longer - 1] = 0;
    CHECK(feed_all(&f, longer, sizeof longer, out, &len) == FRAME_BAD);
    CHECK(feed_all(&f, wire, n, out, &len) == FRAME_OK); /* and it resynchronises */
}

/* Runs the schedule of `out` forward to `until`, as the compare unit would: returns the
 * number of transitions and writes their times. */
static int play(sched_t *s, uint8_t out, tick_t from, tick_t until, tick_t *times, uint8_t *lv)
{
    int k = 0;
    tick_t t;
    uint8_t level;
    while (sched_next(s, out, from, 0, &t, &level) && tick_diff(t, until) <= 0) {
        times[k] = t;
        lv[k++] = level;
        sched_done(s, out, level);
        from = t;
    }
    return k;
}

static void test_sched_basic(void)
{
    sched_t s;
    sched_init(&s);
    tick_t now = 1000, t[16];
    uint8_t lv[16];
    const tick_t H = MIN_HOLD_TICKS;
    CHECK(sched_add(&s, OUT_LEFT, now + 10, H, now) == ST_LATE);
    CHECK(sched_add(&s, 3, now + 500, H, now) == ST_BAD_OUTPUT);
    CHECK(sched_add(&s, OUT_LEFT, now + 500, 0, now) == ST_BAD_VALUE);
    CHECK(sched_add(&s, OUT_LEFT, now + 500, H - 1, now) == ST_BAD_VALUE);
    CHECK(sched_add(&s, OUT_LEFT, now + 500, H, now) == ST_OK);
    CHECK(sched_add(&s, OUT_LEFT, now + 20000, H, now) == ST_OK);
    CHECK(sched_add(&s, OUT_LEFT, now + 550, H, now) == ST_OK); /* overlaps: merged */
    /* Closer than the minimum gap after the first: merged as well. */
    CHECK(sched_add(&s, OUT_LEFT, now + 550 + H + MIN_GAP_TICKS - 1, H, now) == ST_OK);
    int k = play(&s, OUT_LEFT, now, now + 50000, t, lv);
    CHECK(k == 4);
    CHECK(t[0] == now + 500 && lv[0] == 1 && t[1] == now + 550 + 2 * H + MIN_GAP_TICKS - 1);
    CHECK(lv[1] == 0 && t[2] == now + 20000 && t[3] == now + 20000 + H);
    /* Max hold cuts a long press. */
    sched_set_max_hold(&s, OUT_RIGHT, 3 * H);
    CHECK(sched_add(&s, OUT_RIGHT, now + 500, 10 * H, now) == ST_OK);
    CHECK(s.clamped == 1);
    k = play(&s, OUT_RIGHT, now, now + 20 * H, t, lv);
    CHECK(k == 2 && t[1] - t[0] == 3 * H);
    /* Capacity. */
    for (int i = 0; i < SCHED_SLOTS; i++)
        CHECK(sched_add(&s, OUT_START, now + 1000 + 3 * H * (tick_t)i, H, now) == ST_OK);
    CHECK(sched_add(&s, OUT_START, now + 100 * H, H, now) == ST_BUSY);
    sched_cancel(&s, OUT_START);
    CHECK(s.out[OUT_START].n == 0);
}

static void test_sched_active_and_wrap(void)
{
    sched_t s;
    sched_init(&s);
    tick_t now = 0xFFFFFF00u, t;
    uint8_t level;
    /* Straddles the 32-bit wrap. */
    CHECK(sched_add(&s, OUT_LEFT, now + 200, 2000, now) == ST_OK);
    CHECK(sched_next(&s, OUT_LEFT, now, 0, &t, &level) && t == 0xFFFFFF00u + 200 && level);
    sched_done(&s, OUT_LEFT, 1);
    now += 300;
    CHECK(sched_next(&s, OUT_LEFT, now, 0, &t, &level) && t == (tick_t)(0xFFFFFF00u + 2200));
    CHECK(!level);
    /* Pressing again while pressed extends the press in progress. */
    CHECK(sched_add(&s, OUT_LEFT, now + 500, 2000, now) == ST_OK);
    CHECK(s.out[OUT_LEFT].n == 1 && s.out[OUT_LEFT].active);
    CHECK(sched_next(&s, OUT_LEFT, now, 0, &t, &level) && t == now + 2500 && !level);
    /* Release cuts it to now + lead. */
    sched_release(&s, OUT_LEFT, now);
    CHECK(sched_next(&s, OUT_LEFT, now, 0, &t, &level) && t == now + SCHED_LEAD && !level);
    sched_done(&s, OUT_LEFT, 0);
    CHECK(!sched_next(&s, OUT_LEFT, now, 0, &t, &level));
    /* An overdue press is dropped, never made late. */
    CHECK(sched_add(&s, OUT_RIGHT, now + 500, 2000, now) == ST_OK);
    CHECK(!sched_next(&s, OUT_RIGHT, now + 501, 0, &t, &level));
    CHECK(s.late_drops == 1);
}

static void test_sched_frames(void)
{
    sched_t s;
    sched_init(&s);
    tick_t now = 5000, t;
    uint8_t level;
    CHECK(sched_fire(&s, OUT_LEFT, 0, 100, 2000, now) == ST_FRAME_GONE);
    CHECK(sched_fire(&s, OUT_LEFT, 2, 4000, 2000, now) == ST_OK); /* parked */
    CHECK(sched_fire(&s, OUT_LEFT, 300, 4000, 2000, now) == ST_TOO_FAR);
    CHECK(sched_fire(&s, OUT_LEFT, 1, MAX_DELAY_TICKS + 1, 2000, now) == ST_TOO_FAR);
    sched_on_frame(&s, 6000, 6010);
    CHECK(s.frame == 1 && !sched_next(&s, OUT_LEFT, 6010, 0, &t, &level));
    sched_on_frame(&s, 8000, 8010);
    CHECK(sched_next(&s, OUT_LEFT, 8010, 0, &t, &level) && t == 12000 && level);
    /* A known edge: scheduled at once; one in the past beyond the delay is refused. */
    CHECK(sched_fire(&s, OUT_RIGHT, 1, 6000, 2000, 8010) == ST_OK);
    CHECK(sched_next(&s, OUT_RIGHT, 8010, 0, &t, &level) && t == 12000);
    CHECK(sched_fire(&s, OUT_RIGHT, 1, 1000, 2000, 8010) == ST_LATE);
    /* A parked fire whose edge + delay has passed when the edge is seen is dropped. */
    CHECK(sched_fire(&s, OUT_START, 3, 10, 2000, 8010) == ST_OK);
    sched_on_frame(&s, 9000, 9500);
    CHECK(s.late_drops == 1 && !sched_next(&s, OUT_START, 9500, 0, &t, &level));
    for (int i = 0; i < FRAME_RING; i++)
        sched_on_frame(&s, 10000 + 100 * (tick_t)i, 10000 + 100 * (tick_t)i);
    CHECK(sched_fire(&s, OUT_START, 3, 100000, 2000, 11000) == ST_FRAME_GONE);
    /* Cancel drops parked fires too. */
    CHECK(sched_fire(&s, OUT_START, s.frame + 1, 100000, 2000, 11000) == ST_OK);
    sched_cancel(&s, OUT_START);
    sched_on_frame(&s, 12000, 12000);
    CHECK(!sched_next(&s, OUT_START, 12000, 0, &t, &level));
}

/* A delay under MIN_DELAY_TICKS means "as soon as possible after the edge": it becomes
 * MIN_DELAY_TICKS, parked or not, counted once per accepted FIRE. */
static void test_sched_min_delay(void)
{
    sched_t s;
    sched_init(&s);
    tick_t t;
    uint8_t level;
    CHECK(sched_min_delay(0) == MIN_DELAY_TICKS && sched_min_delay(MIN_DELAY_TICKS - 1) ==
                                                       MIN_DELAY_TICKS);
    CHECK(sched_min_delay(MIN_DELAY_TICKS) == MIN_DELAY_TICKS);
    CHECK(sched_min_delay(MIN_DELAY_TICKS + 1) == MIN_DELAY_TICKS + 1);
    /* Parked for frame 1: the capture interrupt sees the shortest delay per output. */
    CHECK(s.early[0] == NO_EARLY && s.early[1] == NO_EARLY);
    CHECK(sched_fire(&s, OUT_LEFT, 1, 0, 2000, 100) == ST_OK);
    CHECK(sched_fire(&s, OUT_RIGHT, 1, MIN_DELAY_TICKS - 1, 2000, 100) == ST_OK);
    CHECK(sched_fire(&s, OUT_RIGHT, 2, 1, 2000, 100) == ST_OK); /* two frames ahead */
    CHECK(sched_fire(&s, OUT_START, 1, MIN_DELAY_TICKS, 2000, 100) == ST_OK);
    CHECK(s.delay_clamped == 3);
    CHECK(s.early[0] == MIN_DELAY_TICKS && s.early[1] == MIN_DELAY_TICKS);
    CHECK(s.pend[s.early_slot[0]].asap && s.pend[s.early_slot[0]].out == OUT_LEFT);
    /* The edge at 1000, handled 10 ticks later: every one is on at 1000 + MIN_DELAY. */
    uint8_t changed = sched_on_frame(&s, 1000, 1010);
    CHECK(changed == ((1u << OUT_LEFT) | (1u << OUT_RIGHT) | (1u << OUT_START)));
    CHECK(s.late_drops == 0);
    for (uint8_t o = 0; o < N_OUT; o++)
        CHECK(sched_next(&s, o, 1010, 0, &t, &level) && t == 1000 + MIN_DELAY_TICKS && level);
    /* Now frame 2's right fire is the next-frame one. */
    CHECK(s.early[0] == NO_EARLY && s.early[1] == MIN_DELAY_TICKS);
    sched_cancel(&s, OUT_RIGHT);
    CHECK(s.early[1] == NO_EARLY);
    /* An edge handled after edge + MIN_DELAY: the clamped fire is dropped here (the capture
     * interrupt's own early arming is what moves it to "as soon as possible"). */
    CHECK(sched_fire(&s, OUT_START, 2, 0, 2000, 1100) == ST_OK);
    sched_on_frame(&s, 9000, 9000 + MIN_DELAY_TICKS + 1);
    CHECK(s.late_drops == 1 && s.delay_clamped == 4);
    /* A captured frame: edge + MIN_DELAY too; one that is refused is not counted. */
    CHECK(sched_fire(&s, OUT_LEFT, 2, 0, 2000, 9000 - SCHED_LEAD) == ST_OK);
    CHECK(s.delay_clamped == 5);
    CHECK(sched_fire(&s, OUT_RIGHT, 2, 0, 2000, 9000) == ST_LATE);
    CHECK(s.delay_clamped == 5);
}

static void test_timebase(void)
{
    CHECK(tick_extend(3, 0x1234, 0) == 0x31234u);
    /* Captured just after a wrap whose interrupt has not run: the wrap counts. */
    CHECK(tick_extend(3, 0x0002, 1) == 0x40002u);
    /* Captured just before that wrap: it does not. */
    CHECK(tick_extend(3, 0xFFFE, 1) == 0x3FFFEu);
    /* Monotonic across the wrap whichever way the two happen to be read. */
    CHECK(tick_extend(3, 0xFFFF, 0) + 1 == tick_extend(3, 0x0000, 1));
    CHECK(tick_extend(3, 0x0000, 1) == tick_extend(4, 0x0000, 0));
    CHECK(tick_extend(0xFFFF, 0x0001, 1) == 0x00000001u); /* the 32-bit wrap, 2147 s */
}

static uint8_t ack_buf[ACK_MAX + 2];

/* Builds, frames, decodes and handles a command the way main() does. */
static uint8_t send(fw_t *fw, uint16_t seq, uint8_t cmd, const uint8_t *args, uint8_t n)
{
    uint8_t p[FRAME_MAX_RAW] = {MAGIC_CMD, (uint8_t)seq, (uint8_t)(seq >> 8), cmd};
    if (n)
        memcpy(p + 4, args, n);
    uint8_t wire[FRAME_MAX_ENC], payload[FRAME_MAX_ENC], len = 0;
    uint8_t w = frame_encode(p, (uint8_t)(4 + n), wire);
    framer_t f;
    framer_init(&f);
    CHECK(feed_all(&f, wire, w, payload, &len) == FRAME_OK);
    return cmd_handle_crc(fw, payload, len, f.crc, ack_buf);
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static void test_commands(void)
{
    static fw_t fw;
    fw_init(&fw, 1);
    host_fw = &fw;
    host_now = 100000;
    uint8_t n = send(&fw, 1, CMD_PING, NULL, 0);
    CHECK(n == ACK_HEADER && ack_buf[0] == MAGIC_ACK && ack_buf[1] == 1 && ack_buf[3] == 0x81);
    CHECK(ack_buf[4] == ST_OK && ack_buf[5] == (uint8_t)100000);
    n = send(&fw, 2, CMD_STATUS, NULL, 0);
    CHECK(n == ACK_HEADER + STATUS_BODY && ack_buf[ACK_HEADER] == PROTO_VERSION);
    /* FIRE at frame 1 (not yet captured) + 2 ms, hold 1 ms. */
    uint8_t a[14] = {OUT_LEFT};
    put32(a + 1, 1);
    put32(a + 5, 4000);
    put32(a + 9, 2000);
    n = send(&fw, 3, CMD_FIRE, a, 13);
    CHECK(ack_buf[4] == ST_OK);
    {
        /* Delay 0: accepted, acknowledged with the clamp bit; STATUS reports the floor. */
        static fw_t f2;
        fw_init(&f2, 1);
        host_fw = &f2;
        uint8_t z[13] = {OUT_RIGHT};
        put32(z + 1, 1);
        put32(z + 9, 2000);
        send(&f2, 1, CMD_FIRE, z, 13);
        CHECK(ack_buf[4] == (ST_OK | ACK_DELAY_CLAMPED));
        put32(z + 5, MIN_DELAY_TICKS);
        send(&f2, 2, CMD_FIRE, z, 13);
        CHECK(ack_buf[4] == ST_OK);
        CHECK(send(&f2, 3, CMD_STATUS, NULL, 0) == ACK_HEADER + STATUS_BODY);
        const uint8_t *b = ack_buf + ACK_HEADER;
        CHECK(b[20] == (uint8_t)MIN_DELAY_TICKS && b[21] == 0 && b[22] == 0 && b[23] == 0);
        CHECK(b[24 + 2 * 9] == 1 && b[24 + 2 * 9 + 1] == 0); /* delay_clamped */
        CHECK(f2.count.errors == 0);
        host_fw = &fw;
    }
    /* The retransmission is answered from the cache and parks nothing more. */
    n = send(&fw, 3, CMD_FIRE, a, 13);
    CHECK(ack_buf[4] == (ST_OK | ACK_DUPLICATE) && fw.count.duplicates == 1);
    int parked = 0;
    for (int i = 0; i < SCHED_PENDING; i++)
        parked += fw.sched.pend[i].used;
    CHECK(parked == 1);
    /* Same sequence number with other content is a new command, not a retransmission. */
    put32(a + 5, 8000);
    send(&fw, 3, CMD_FIRE, a, 13);
    CHECK(ack_buf[4] == ST_OK && fw.count.duplicates == 1);
    CHECK(send(&fw, 4, CMD_FIRE, a, 12) && ack_buf[4] == ST_BAD_LENGTH);
    CHECK(send(&fw, 5, 0x42, NULL, 0) && ack_buf[4] == ST_UNKNOWN);
    uint8_t bad_out[5] = {7, 0, 0, 0, 0};
    CHECK(send(&fw, 6, CMD_PRESS, bad_out, 5) && ack_buf[4] == ST_BAD_OUTPUT);
    /* SET_LIMITS validates before applying anything. */
    uint8_t lim[14] = {5, 0};
    put32(lim + 2, 1000);
    put32(lim + 6, 1000);
    put32(lim + 10, 1000);
    CHECK(send(&fw, 7, CMD_SET_LIMITS, lim, 14) && ack_buf[4] == ST_BAD_VALUE);
    CHECK(fw.hb_timeout_ms == DEFAULT_HB_TIMEOUT_MS);
    lim[0] = 200;
    CHECK(send(&fw, 8, CMD_SET_LIMITS, lim, 14) && ack_buf[4] == ST_OK);
    CHECK(fw.hb_timeout_ms == 200 && fw.sched.out[OUT_RIGHT].max_hold == 1000);
    /* A wrong magic byte is not a command: counted, not answered. */
    uint8_t junk[6] = {0x00, 1, 0, CMD_PING};
    CHECK(cmd_handle_crc(&fw, junk, 4, 0, ack_buf) == 0 && fw.count.malformed == 1);
}

static void test_heartbeat(void)
{
    static fw_t fw;
    fw_init(&fw, 1);
    host_fw = &fw;
    host_now = 0;
    safety_poll(&fw, 10 * TICKS_PER_S); /* no host yet: nothing to expire */
    CHECK(fw.count.hb_expiries == 0);
    host_now = 1000;
    uint8_t a[5] = {OUT_START};
    put32(a + 1, 0); /* hold until released (max hold) */
    send(&fw, 1, CMD_PRESS, a, 5);
    tick_t t;
    uint8_t level;
    CHECK(sched_next(&fw.sched, OUT_START, host_now, 0, &t, &level) && level);
    sched_done(&fw.sched, OUT_START, 1);
    safety_poll(&fw, 1000 + 999 * TICKS_PER_MS);
    CHECK(fw.count.hb_expiries == 0);
    safety_poll(&fw, 1000 + 1000 * TICKS_PER_MS);
    CHECK(fw.count.hb_expiries == 1 && fw.hb_expired);
    CHECK(sched_next(&fw.sched, OUT_START, 1000 + 1000 * TICKS_PER_MS, 0, &t, &level));
    CHECK(!level && t == 1000 + 1000 * TICKS_PER_MS + SCHED_LEAD);
}

int main(void)
{
    test_crc();
    test_cobs();
    test_framer();
    test_sched_basic();
    test_sched_active_and_wrap();
    test_sched_frames();
    test_sched_min_delay();
    test_timebase();
    test_commands();
    test_heartbeat();
    printf("%d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
