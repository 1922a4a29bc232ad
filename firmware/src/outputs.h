/* Output pins: left flipper OC1A (PB1), right flipper OC1B (PB2), start PD4.
 *
 * The flippers switch in hardware on a Timer1 compare match (exact to the tick, whatever
 * the interrupt latency); the start output is switched from the 1 kHz tick interrupt.
 * Every pin is driven low before anything else runs at reset. */
#ifndef OUTPUTS_H
#define OUTPUTS_H

/* Drives every output low; first thing main() does. */
void outputs_init(void);

/* Starts the 1 kHz tick (Timer0) that runs the host watchdog and the start output. */
void tick_init(void);

#endif
