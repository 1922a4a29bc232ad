/* The firmware's whole mutable state, in one struct so that the host tests own an instance. */
#ifndef FW_H
#define FW_H

#include <stdint.h>

#include "sched.h"

#define DEDUP_WINDOW 8 /* recent commands a retransmission is recognised against */

typedef struct {
    uint16_t seq, crc;
    uint8_t cmd, status;
    uint32_t time, frame;
    uint8_t used;
} ack_cache_t;

typedef struct {
    uint16_t frames_ok, malformed, duplicates, errors, hb_expiries, rx_overruns;
} counters_t;

typedef struct {
    sched_t sched;
    counters_t count;
    uint16_t hb_timeout_ms;
    tick_t hb_last;
    uint8_t hb_expired;
    uint8_t reset_cause; /* MCUSR at boot: 1 power-on, 2 external, 4 brown-out, 8 watchdog */
    ack_cache_t recent[DEDUP_WINDOW];
    uint8_t recent_next;
} fw_t;

void fw_init(fw_t *fw, uint8_t reset_cause);

#endif
