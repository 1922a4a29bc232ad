/* Host stand-in for the hardware side of port.h: a settable clock and no pins. */
#include "port.h"

#include "fw.h"

tick_t host_now;
fw_t *host_fw;

tick_t port_now(void) { return host_now; }

void port_outputs_changed(void) {}

uint8_t port_outputs_state(void)
{
    uint8_t bits = 0;
    for (uint8_t i = 0; host_fw && i < N_OUT; i++)
        if (host_fw->sched.out[i].active)
            bits |= (uint8_t)(1u << i);
    return bits;
}
