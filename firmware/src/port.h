/* What the portable modules (command, safety) need from the hardware; timer.c and outputs.c
 * implement it on the ATmega328P, test/port_host.c on the host. */
#ifndef PORT_H
#define PORT_H

#include <stdint.h>

#include "sched.h"

/* Current Timer1 time, extended to 32 bits. Call with interrupts disabled. */
tick_t port_now(void);

/* The schedule changed: re-arm the outputs. Call with interrupts disabled. */
void port_outputs_changed(void);

/* Bit i set when output i is pressed (read back from the pins on the MCU). */
uint8_t port_outputs_state(void);

#ifdef __AVR__
#include <avr/io.h>
#include <avr/interrupt.h>
#define PORT_LOCK()                                                                          \
    uint8_t port_sreg_ = SREG;                                                               \
    cli()
#define PORT_UNLOCK() SREG = port_sreg_
#else
#define PORT_LOCK() (void)0
#define PORT_UNLOCK() (void)0
#endif

#endif
