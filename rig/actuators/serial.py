"""Serial actuator: the ATmega328P firmware (``firmware/``) over a serial port, via pyserial.

Every command carries a sequence number and waits for its acknowledgement; a missing one is
retransmitted with the same sequence number, which the firmware recognises and answers from
its cache without running the command again, so a lost acknowledgement never fires twice.
A heartbeat thread pings the firmware while the host is idle (the firmware releases every
output after ``heartbeat_timeout_s`` of silence, 1 s by default), and :meth:`close` cancels
and releases everything before it closes the port.

Frame numbers are the firmware's own frame counter (sync edges since its reset) plus
:attr:`SerialActuator.frame_offset`, which the rig's clock sync sets so that callers can
speak in camera frame counters.
"""

from __future__ import annotations

import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from rig import protocol as P
from rig.actuators.base import OUTPUTS, Actuator, ActuatorError
from rig.limits import FIRMWARE

BAUDRATE = 1_000_000  # exact at 16 MHz with U2X (firmware/src/uart.c)
MIN_HOLD_S = FIRMWARE.min_hold_s  # the firmware's shortest press (config.h MIN_HOLD_TICKS)
MAX_OUTSTANDING = 8  # the firmware recognises retransmissions among its last 8 commands


@dataclass
class _Pending:
    seq: int
    cmd: int
    wire: bytes
    sent_at: float
    tries: int = 1
    ack: P.Ack | None = None
    failed: bool = False


def _hold_ticks(hold_s: float) -> int:
    if not hold_s >= MIN_HOLD_S:
        raise ValueError(
            f"hold_s must be at least {MIN_HOLD_S} s (the firmware's shortest press), "
            f"got {hold_s!r}"
        )
    return P.seconds_to_ticks(hold_s, "hold_s")


def output_index(output: str | None, allow_all: bool = False) -> int:
    """Firmware index of an output name (``None`` = all, where allowed)."""
    if output is None and allow_all:
        return P.OUT_ALL
    if output not in P.OUTPUT_INDEX:
        raise ValueError(f"unknown output {output!r}; the outputs are {', '.join(OUTPUTS)}")
    return P.OUTPUT_INDEX[output]


class SerialActuator(Actuator):
    """Talks to the actuator firmware on serial port ``port`` (a path, or an open
    ``serial.Serial``) at 1 Mbaud.

    ``ack_timeout_s`` and ``retries`` bound the wait for an acknowledgement; ``heartbeat_s``
    is the idle time after which the heartbeat thread pings (``None``: no thread, the caller
    calls :meth:`heartbeat`). ``clock`` is the time base of those timeouts (the emulator
    passes its emulated clock). ``first_seq`` fixes the first sequence number (default:
    random, so that a restarted host never repeats its predecessor's numbers).
    """

    def __init__(
        self,
        port: str | serial.Serial,
        *,
        baudrate: int = BAUDRATE,
        ack_timeout_s: float = 0.05,
        retries: int = 3,
        heartbeat_s: float | None = 0.25,
        clock: Callable[[], float] = time.monotonic,
        first_seq: int | None = None,
    ) -> None:
        if ack_timeout_s <= 0 or retries < 0:
            raise ValueError(
                f"ack_timeout_s must be > 0 and retries >= 0, got {ack_timeout_s}, {retries}"
            )
        if isinstance(port, serial.Serial):
            self._port = port
        else:
            try:
                self._port = serial.Serial(port, baudrate=baudrate, timeout=0)
            except serial.SerialException as exc:
                raise ActuatorError(f"cannot open serial port {port!r}: {exc}") from exc
        self.port_name = getattr(self._port, "port", str(port))
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self._clock = clock
        self._seq = int.from_bytes(os.urandom(2), "little") if first_seq is None else first_seq
        self._lock = threading.RLock()
        self._deframer = P.Deframer()
        self._pending: dict[int, _Pending] = {}
        self.frame_offset = 0
        self.retransmits = 0
        self.delay_clamped = 0  # fires acknowledged with their delay raised to the minimum
        self.stray_acks = 0
        self.last_ack: P.Ack | None = None
        self._last_sent = clock()
        self._closed = False
        self._stop = threading.Event()
        self._heartbeat_s = heartbeat_s
        self._hb_thread = None
        if heartbeat_s is not None:
            if heartbeat_s <= 0:
                raise ValueError(f"heartbeat_s must be > 0 or None, got {heartbeat_s}")
            self._hb_thread = threading.Thread(
                target=self._heartbeat_loop, name="actuator-heartbeat", daemon=True
            )
            self._hb_thread.start()

    # ---- the link ------------------------------------------------------------------------

    def _write(self, wire: bytes) -> None:
        try:
            self._port.write(wire)
        except serial.SerialException as exc:
            raise ActuatorError(f"writing to {self.port_name} failed: {exc}") from exc
        self._last_sent = self._clock()

    def submit(self, cmd: int, *args: int) -> int:
        """Sends a command without waiting; returns its sequence number (see :meth:`poll`)."""
        with self._lock:
            if self._closed:
                raise ActuatorError(f"{self.port_name}: actuator is closed")
            if len(self._pending) >= MAX_OUTSTANDING:
                raise ActuatorError(
                    f"{self.port_name}: {MAX_OUTSTANDING} commands await acknowledgement; "
                    "the firmware would no longer recognise their retransmissions"
                )
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            wire = P.encode_command(seq, cmd, *args)
            self._pending[seq] = _Pending(seq, cmd, wire, self._clock())
            self._write(wire)
            return seq

    def poll(self) -> list[P.Ack]:
        """Reads what has arrived, matches acknowledgements to commands, retransmits those
        unanswered for ``ack_timeout_s``; returns the acknowledgements that arrived."""
        with self._lock:
            try:
                data = self._port.read(max(1, self._port.in_waiting))
            except (serial.SerialException, OSError) as exc:
                raise ActuatorError(f"reading {self.port_name} failed: {exc}") from exc
            acks = []
            for payload in self._deframer.feed(data):
                try:
                    ack = P.decode_ack(payload)
                except P.ProtocolError:
                    self.stray_acks += 1
                    continue
                pending = self._pending.get(ack.seq)
                if pending is None or pending.cmd != ack.cmd:
                    self.stray_acks += 1  # e.g. the second answer to a retransmission
                    continue
                pending.ack = ack
                self.last_ack = ack
                acks.append(ack)
            now = self._clock()
            for pending in self._pending.values():
                if pending.ack or pending.failed or now - pending.sent_at < self.ack_timeout_s:
                    continue
                if pending.tries > self.retries:
                    pending.failed = True
                    continue
                # Same bytes, same sequence number: the firmware runs it at most once.
                pending.tries += 1
                pending.sent_at = now
                self.retransmits += 1
                self._write(pending.wire)
            return acks

    def _wait(self, seconds: float) -> None:
        """Waits for input for up to ``seconds`` (the emulator advances its clock instead)."""
        try:
            select.select([self._port.fileno()], [], [], seconds)
        except (AttributeError, OSError, ValueError):
            time.sleep(seconds)

    def result(self, seq: int) -> P.Ack | None:
        """The acknowledgement of command ``seq`` once it arrived (forgetting the command);
        None while it is outstanding. ActuatorError when it never came or reports an error."""
        with self._lock:
            pending = self._pending.get(seq)
            if pending is None:
                raise ActuatorError(f"{self.port_name}: no command with sequence number {seq}")
            if pending.failed:
                del self._pending[seq]
                raise ActuatorError(
                    f"{self.port_name}: no acknowledgement of {P.COMMAND_NAMES[pending.cmd]} "
                    f"(seq {seq}) after {pending.tries} tries of {self.ack_timeout_s} s: is the "
                    "firmware running and the port the right one?"
                )
            if pending.ack is None:
                return None
            del self._pending[seq]
            ack = pending.ack
        if not ack.ok:
            raise ActuatorError(
                f"firmware refused {P.COMMAND_NAMES[ack.cmd]} (seq {seq}): {ack.error_text()}"
            )
        return ack

    def transact(self, cmd: int, *args: int) -> P.Ack:
        """Sends a command and returns its acknowledgement, retransmitting as needed."""
        seq = self.submit(cmd, *args)
        while True:
            self.poll()
            ack = self.result(seq)
            if ack is not None:
                return ack
            self._wait(min(self.ack_timeout_s / 4, 0.002))

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self._heartbeat_s / 2):
            if self._clock() - self._last_sent < self._heartbeat_s:
                continue
            try:
                self.heartbeat()
            except ActuatorError:
                pass  # the next command reports the broken link; the thread keeps trying

    # ---- Actuator ------------------------------------------------------------------------

    def fire(self, output: str, frame: int, delay_s: float, hold_s: float) -> None:
        mcu_frame = int(frame) + self.frame_offset
        if mcu_frame < 1:
            raise ValueError(
                f"frame {frame} is before the firmware's first frame (offset {self.frame_offset})"
            )
        ack = self.transact(
            P.FIRE,
            output_index(output),
            mcu_frame,
            P.seconds_to_ticks(delay_s, "delay_s"),
            _hold_ticks(hold_s),
        )
        # Under the firmware's minimum delay it fires at edge + P.MIN_DELAY_S: say so.
        self.delay_clamped += ack.delay_clamped

    def press(self, output: str, hold_s: float | None = None) -> None:
        if hold_s is None:
            self.transact(P.HOLD, output_index(output))
        else:
            self.transact(P.PRESS, output_index(output), _hold_ticks(hold_s))

    def release(self, output: str | None = None) -> None:
        self.transact(P.RELEASE, output_index(output, allow_all=True))

    def cancel(self, output: str | None = None) -> None:
        self.transact(P.CANCEL, output_index(output, allow_all=True))

    def heartbeat(self) -> None:
        self.transact(P.PING)

    def set_limits(self, heartbeat_timeout_s: float, max_hold_s: dict[str, float]) -> None:
        """Sets the firmware's host-silence timeout and every output's longest press."""
        missing = set(OUTPUTS) - set(max_hold_s)
        if missing:
            raise ValueError(f"max_hold_s lacks {sorted(missing)}; give all of {OUTPUTS}")
        self.transact(
            P.SET_LIMITS,
            round(heartbeat_timeout_s * 1000),
            *(P.seconds_to_ticks(max_hold_s[name], f"max_hold_s[{name!r}]") for name in OUTPUTS),
        )

    def status(self) -> dict:
        ack = self.transact(P.STATUS)
        facts = P.decode_status(ack.body)
        facts.update(
            backend="serial",
            port=self.port_name,
            mcu_time_s=ack.mcu_time_s,
            mcu_frame=ack.frame,
            host_retransmits=self.retransmits,
            host_delay_clamped=self.delay_clamped,
            host_dropped_frames=self._deframer.dropped,
        )
        return facts

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._stop.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=1.0)
        try:
            self.cancel(None)
            self.release(None)
        except (ActuatorError, OSError):
            pass  # a dead link: the firmware's own heartbeat timeout releases everything
        finally:
            with self._lock:
                self._closed = True
                self._port.close()
