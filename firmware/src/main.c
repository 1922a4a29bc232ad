/* Actuator firmware of the pinball rig (thesis 4.4): camera sync pulses on ICP1 time the
 * flipper and start outputs; commands arrive over the UART (PROTOCOL.md). */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "command.h"
#include "frame.h"
#include "fw.h"
#include "outputs.h"
#include "timer.h"
#include "uart.h"

#if defined(NO_WATCHDOG) || defined(NO_CRC_CHECK) || defined(NO_HEARTBEAT_TIMEOUT)
#pragma message "test build with a protection removed (config.h): never flash it"
#endif

fw_t g_fw;

static uint8_t reset_cause __attribute__((section(".noinit")));

/* Runs before main and before .data is set up: after a watchdog reset the watchdog stays
 * enabled with its shortest period, so it must be turned off before anything slow runs. */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

int main(void)
{
    outputs_init(); /* every output low before anything else */
    fw_init(&g_fw, reset_cause);
    timer_init();
    tick_init();
    uart_init();
    set_sleep_mode(SLEEP_MODE_IDLE);
    /* The 1 kHz tick wakes the loop, so a loop that stops for 120 ms has hung. */
#ifndef NO_WATCHDOG
    wdt_enable(WDTO_120MS);
#endif
    sei();

    static framer_t rx;
    static uint8_t payload[FRAME_MAX_ENC], ack[ACK_MAX + 2], wire[FRAME_MAX_ENC];
    framer_init(&rx);
    for (;;) {
        wdt_reset();
        int16_t c;
        while ((c = uart_getc()) >= 0) {
            uint8_t len;
            int8_t r = framer_feed(&rx, (uint8_t)c, payload, &len);
            if (r == FRAME_BAD) {
                g_fw.count.malformed++;
            } else if (r == FRAME_OK) {
                uint8_t n = cmd_handle_crc(&g_fw, payload, len, rx.crc, ack);
                if (n)
                    uart_write(wire, frame_encode(ack, n, wire));
            }
            wdt_reset();
        }
        cli();
        if (!uart_rx_ready()) {
            sleep_enable();
            sei(); /* the instruction after SEI runs first: no wake-up is lost */
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
