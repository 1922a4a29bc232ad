/* Constants shared by every firmware module (and by the host unit tests).
 * The one definition of the actuator's limits: the host reads these #defines too
 * (rig/limits.py: the simulated actuator, rig.protocol and `rig status` take their numbers
 * from here), so keep each a plain integer expression of literals and earlier names. */
#ifndef CONFIG_H
#define CONFIG_H

#include <stdint.h>

#define FW_VERSION 0x0102u /* major.minor, reported by STATUS */
#define PROTO_VERSION 2u

/* Timer1 runs at F_CPU / 8 = 2 MHz: one tick is 0.5 us. */
#define TICKS_PER_S 2000000UL
#define TICKS_PER_MS 2000UL

/* Outputs, in the host's order (rig/actuators/base.py OUTPUTS). */
enum { OUT_LEFT = 0, OUT_RIGHT = 1, OUT_START = 2, N_OUT = 3 };
#define OUT_ALL 0xFFu

/* A new transition must lie at least this far ahead of "now": the compare unit needs the
 * register write to land before TCNT1 reaches the value (otherwise it matches a wrap later). */
#define SCHED_LEAD 128u /* 64 us */
/* Longest delay after a frame edge, and the farthest future frame, that a FIRE may name. */
#define MAX_DELAY_TICKS (10UL * TICKS_PER_S)
#define MAX_FRAMES_AHEAD 255u
/* Shortest delay after a sync edge that a FIRE keeps; a shorter one (0 included) means "as
 * soon as possible after the edge": it fires at edge + MIN_DELAY_TICKS and is counted
 * (`delay_clamped`, and the FIRE ack's status bit 6). Why a floor: a FIRE parked for a
 * coming frame is armed in the capture interrupt, which starts once the edge is latched and
 * needs time to reach the compare register (entry, time extension, a compare write guarded
 * 32 ticks ahead): measured in simavr without the floor, parked fires make it from 56-64
 * ticks after the edge and always from 70 (firmware/README.md), so 80 ticks (40 us, 0.7 %
 * of a 6 ms frame) leaves a margin. When another interrupt delays the capture one (the
 * 1 kHz tick, the UART), an "as soon as possible" FIRE goes as soon as it can, counted in
 * `asap_late`; a FIRE that asked for MIN_DELAY_TICKS or more is never fired late (dropped,
 * `late_drops`). Overridable (-DMIN_DELAY_TICKS=n) only to measure that floor. */
#ifndef MIN_DELAY_TICKS
#define MIN_DELAY_TICKS 80u /* 40 us */
#endif

/* Shortest press, and shortest gap between two presses of one output (closer ones merge):
 * the release is armed from the press's interrupt, which other interrupts and the command
 * parser's critical sections can delay by ~0.1 ms. A flipper coil needs ~20 ms anyway. */
#define MIN_HOLD_TICKS (1UL * TICKS_PER_MS)
#define MIN_GAP_TICKS (1UL * TICKS_PER_MS)

/* Test-only builds, each with one protection removed: NO_WATCHDOG (no hardware watchdog),
 * NO_CRC_CHECK (frames are taken whatever their CRC), NO_HEARTBEAT_TIMEOUT (host silence
 * releases nothing). tests/test_firmware_sim.py builds them (rig.actuators.simavr
 * build_firmware_without) to show that each safety test fails once its protection is gone,
 * i.e. that the test does test it. Never flash one: main.c says so when one is compiled. */

#define DEFAULT_HB_TIMEOUT_MS 1000u
#define MIN_HB_TIMEOUT_MS 10u
#define MAX_HB_TIMEOUT_MS 60000u
#define DEFAULT_MAX_HOLD_FLIPPER (10UL * TICKS_PER_S)
#define DEFAULT_MAX_HOLD_START (2UL * TICKS_PER_S)
#define MAX_MAX_HOLD (60UL * TICKS_PER_S)

#endif
