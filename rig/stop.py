"""Stopping a command by a signal: Ctrl-C (SIGINT) or SIGTERM.

Either one becomes a KeyboardInterrupt that remembers its signal; on its way out every
context it passes releases what it holds (:func:`rig.recorder.shutdown_guard`: the actuator's
outputs first, then the recording) and notes what it saved, so that the command line can end
with ONE line saying what was saved and where, and exit 128 + the signal's number (130,
143). Kept free of heavy imports: ``rig`` installs the SIGTERM handler for every command.
"""

from __future__ import annotations

import signal

NAMES = {signal.SIGINT: "SIGINT (Ctrl-C)", signal.SIGTERM: "SIGTERM"}


def make_stop(signum: int) -> KeyboardInterrupt:
    """The KeyboardInterrupt of stop signal ``signum``."""
    stop = KeyboardInterrupt(f"signal {signum}")
    stop.signum = signum
    return stop


def stop_signal(signum: int, _frame=None):
    """A signal handler: stop the command (raises)."""
    raise make_stop(signum)


def note_saved(stop: BaseException, what: str) -> None:
    """Add ``what`` (e.g. ``recorded 120 frames into rec``) to what the stop line reports."""
    notes = getattr(stop, "saved", None)
    if notes is None:
        notes = stop.saved = []
    notes.append(what)


def stop_summary(stop: BaseException) -> tuple[int, str]:
    """(signal number, the one line that reports the stop): which signal, what was saved."""
    signum = int(getattr(stop, "signum", signal.SIGINT))  # a bare KeyboardInterrupt: Ctrl-C
    saved = getattr(stop, "saved", None) or ["nothing was saved"]
    return signum, f"stopped by {NAMES.get(signum, f'signal {signum}')}; {'; '.join(saved)}"
