/* USART0 at 1 Mbaud (U2X, UBRR 1: exact at 16 MHz), interrupt driven, ring-buffered. */
#ifndef UART_H
#define UART_H

#include <stdint.h>

void uart_init(void);

/* Next received byte, or -1 when none is waiting. */
int16_t uart_getc(void);

/* 1 when a received byte is waiting. Call with interrupts disabled to decide on sleeping. */
uint8_t uart_rx_ready(void);

/* Queues bytes for sending; waits (interrupts on) while the ring is full. */
void uart_write(const uint8_t *data, uint8_t n);

#endif
