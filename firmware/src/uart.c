#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#include "fw.h"

extern fw_t g_fw;

#define RING 128u /* a power of two: indices wrap with a mask */
#define MASK (RING - 1u)

static volatile uint8_t rx_buf[RING], tx_buf[RING];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;

void uart_init(void)
{
    /* U2X before UBRR: simavr 1.6 computes the byte time when UBRR is written. */
    UCSR0A = _BV(U2X0);
    UBRR0 = 1; /* 16 MHz / (8 * (1 + 1)) = 1 000 000 baud */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

ISR(USART_RX_vect)
{
    uint8_t status = UCSR0A;
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1u) & MASK);
    /* A lost byte corrupts its frame, which the CRC then rejects: count it and go on. */
    if ((status & _BV(DOR0)) || next == rx_tail)
        g_fw.count.rx_overruns++;
    if (next != rx_tail) {
        rx_buf[rx_head] = b;
        rx_head = next;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)((tx_tail + 1u) & MASK);
}

int16_t uart_getc(void)
{
    if (rx_head == rx_tail)
        return -1;
    uint8_t b = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & MASK);
    return b;
}

uint8_t uart_rx_ready(void) { return rx_head != rx_tail; }

void uart_write(const uint8_t *data, uint8_t n)
{
    for (uint8_t i = 0; i < n; i++) {
        uint8_t next = (uint8_t)((tx_head + 1u) & MASK);
        while (next == tx_tail)
            ; /* the UDRE interrupt drains it */
        tx_buf[tx_head] = data[i];
        tx_head = next;
        UCSR0B |= _BV(UDRIE0);
    }
}
