/* Host watchdog: every output is released when the host has been silent too long. */
#ifndef SAFETY_H
#define SAFETY_H

#include "fw.h"

/* A good frame arrived at `now`: the host is alive. */
void safety_feed(fw_t *fw, tick_t now);

/* Called every tick (1 ms) with interrupts disabled: releases all and cancels everything
 * queued once `hb_timeout_ms` passed since the last good frame. */
void safety_poll(fw_t *fw, tick_t now);

/* Releases every output and drops every queued or parked press. */
void safety_release_all(fw_t *fw, tick_t now);

#endif
