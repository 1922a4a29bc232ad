"""Stopping a command by a signal: Ctrl-C (SIGINT) or SIGTERM.

Either one becomes a KeyboardInterrupt that remembers its signal; on its way out every
context it passes releases what it holds (:func:`rig.recorder.shutdown_guard`: the actuator's
outputs first, then the recording) and notes what it saved, so that the command line can end
with ONE line saying what was saved and where, and exit 128 + the signal's number (130,
143). Kept free of heavy imports: ``rig`` installs the SIGTERM handler for every command.
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager

NAMES = {signal.SIGINT: "SIGINT (Ctrl-C)", signal.SIGTERM: "SIGTERM"}


def make_stop(signum: int) -> KeyboardInterrupt:
    """The KeyboardInterrupt of stop signal ``signum``."""
    stop = KeyboardInterrupt(f"signal {signum}")
    stop.signum = signum
    return stop


_held = {"depth": 0, "pending": None}  # stops held back by held_stops(), main thread only


# Python code that C calls back into (the physics engine's collision handlers): an exception
# raised there cannot unwind through the C frames, so cffi prints "Exception ignored from
# cffi callback" with a traceback and drops it. A stop arriving there waits for Python.
_C_CALLBACKS = (os.path.join("pymunk", "_callbacks.py"),)


def in_c_callback(frame) -> bool:
    """Whether the signal handler's ``frame`` runs inside a callback from C code."""
    while frame is not None:
        if frame.f_code.co_filename.endswith(_C_CALLBACKS):
            return True
        frame = frame.f_back
    return False


def raise_stop(signum: int) -> None:
    """Stop the command now (raise), or once the writes in progress are done when a
    :func:`held_stops` block is running."""
    if _held["depth"]:
        _held["pending"] = signum
        return
    raise make_stop(signum)


# How soon a stop that came inside a C callback is delivered again: a callback lasts
# microseconds, so the next delivery lands in Python's own code.
REDELIVER_S = 0.005


def stop_signal(signum: int, frame=None):
    """A signal handler: stop the command (raises, or at the end of a held block). Inside a
    C callback it sends itself the signal again a moment later instead of raising there."""
    if in_c_callback(frame):
        threading.Timer(REDELIVER_S, os.kill, (os.getpid(), signum)).start()
        return
    raise_stop(signum)


@contextmanager
def held_stops():
    """A few writes that a stop must not cut in two (a shot into both session tables): a
    stop signal during them is raised when they are done. (Blocking the signal would not do:
    the kernel hands it to another thread, and Python runs the handler here all the same.)"""
    _held["depth"] += 1
    try:
        yield
    finally:
        _held["depth"] -= 1
        pending = _held["pending"]
        if not _held["depth"] and pending is not None:
            _held["pending"] = None
            raise make_stop(pending)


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
