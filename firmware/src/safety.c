#include "safety.h"

#include "port.h"

void safety_feed(fw_t *fw, tick_t now)
{
    fw->hb_last = now;
    fw->hb_expired = 0;
}

void safety_release_all(fw_t *fw, tick_t now)
{
    for (uint8_t i = 0; i < N_OUT; i++) {
        sched_cancel(&fw->sched, i);
        sched_release(&fw->sched, i, now);
    }
    port_outputs_changed();
}

void safety_poll(fw_t *fw, tick_t now)
{
#ifdef NO_HEARTBEAT_TIMEOUT /* a test build (config.h): host silence releases nothing */
    (void)fw;
    (void)now;
    return;
#endif
    if (fw->hb_expired)
        return;
    if ((tick_t)(now - fw->hb_last) >= (tick_t)fw->hb_timeout_ms * TICKS_PER_MS) {
        fw->hb_expired = 1;
        fw->count.hb_expiries++;
        safety_release_all(fw, now);
    }
}
