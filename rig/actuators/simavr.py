"""Emulated actuator: the real firmware binary on simavr, driven in lockstep by a simulator.

:class:`Harness` runs ``firmware/build/sim/harness`` (built by ``make -C firmware``), which
bridges the firmware's UART to a pseudo-terminal and reports output pin edges with their
CPU cycle. :class:`SimavrActuator` talks to the firmware through that pty with the
:class:`~rig.actuators.serial.SerialActuator` code, with the emulated clock as its time base,
and lets a simulator couple to it deterministically: :meth:`SimavrActuator.frame_pulse`
injects the camera's sync pulse on ICP1 at the frame's time and
:meth:`SimavrActuator.advance_to` runs the emulated MCU up to a time and returns the output
edges on the way, which press the simulated flippers.

Commands cost emulated time, as on the real link (a FIRE and its acknowledgement are about
0.5 ms at 1 Mbaud), so the emulator may run ahead of the simulator by that much; its edges
are kept until the simulator's time reaches them.
"""

from __future__ import annotations

import fcntl
import subprocess
import tempfile
import threading
from pathlib import Path

from rig import protocol as P
from rig.actuators.base import ActuatorError
from rig.actuators.serial import SerialActuator

REPO = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO / "firmware"
FIRMWARE_ELF = FIRMWARE_DIR / "build" / "firmware.elf"
HARNESS_BIN = FIRMWARE_DIR / "build" / "sim" / "harness"
CPU_HZ = 16_000_000
CYCLES_PER_TICK = 8  # Timer1 at clk/8
# How late the emulator reports an output edge: the longest instruction (4 cycles) plus an
# interrupt entry (5).
EDGE_LAG_CYCLES = 9
# Wire bytes of an acknowledgement without a body: 13 + CRC 2, COBS +1, delimiter +1.
ACK_WIRE_BYTES = 17
PULSE_WIDTH_S = 1e-3
BOOT_S = 0.002  # camera strobe width (any width above the noise canceller works)


def _make(*args: str) -> None:
    """``make -s -C firmware ARGS``, one at a time; ActuatorError, saying how to install the
    tools, when it fails."""
    lock_path = FIRMWARE_DIR / "build" / ".lock"
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    # Parallel test workers build at once: one make at a time in the shared build folder.
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            done = subprocess.run(
                ["make", "-s", "-C", str(FIRMWARE_DIR), *args],
                capture_output=True,
                text=True,
                timeout=300,
            )
        except FileNotFoundError as exc:
            raise ActuatorError("`make` is missing: `make debs` installs it") from exc
    if done.returncode != 0:
        raise ActuatorError(
            "building the firmware failed (make -C firmware); if a tool is missing, "
            f"`make debs` at the top level installs it:\n{done.stdout[-2000:]}{done.stderr[-2000:]}"
        )


def build_firmware() -> tuple[Path, Path]:
    """Runs ``make -C firmware``; returns (firmware ELF, harness). ActuatorError, saying how to
    install the tools, when the build fails."""
    _make()
    return FIRMWARE_ELF, HARNESS_BIN


# The firmware's protections that a test build can leave out (firmware/src/config.h), each
# with its compile flag: a safety test is shown to test its protection by failing on it.
PROTECTION_FLAGS = {
    "watchdog": "NO_WATCHDOG",
    "crc_check": "NO_CRC_CHECK",
    "heartbeat_timeout": "NO_HEARTBEAT_TIMEOUT",
}


def build_firmware_without(protection: str) -> Path:
    """Builds a test-only firmware with one protection removed (a key of
    :data:`PROTECTION_FLAGS`) into ``firmware/build/without-<protection>/``; returns its ELF.
    Never flash it: it exists to show that a safety test fails without that protection."""
    flag = PROTECTION_FLAGS[protection]
    build = f"build/without-{protection}"
    _make(f"B={build}", f"EXTRA_CFLAGS=-D{flag}", f"{build}/firmware.elf")
    return FIRMWARE_DIR / build / "firmware.elf"


class Harness:
    """One simavr harness process: its pty path, control line protocol and output edges.

    ``realtime`` runs it free, paced to the wall clock (for a plain SerialActuator on its
    pty, with ``sync_hz`` camera pulses per second); otherwise it only runs when told to
    (:meth:`run_to`). Edges are ``(cycle, output, level)``.
    """

    def __init__(
        self,
        *,
        realtime: bool = False,
        sync_hz: float | None = None,
        elf: Path | None = None,
        binary: Path | None = None,
        build: bool = True,
    ) -> None:
        if build:
            elf_built, bin_built = build_firmware()
            elf, binary = elf or elf_built, binary or bin_built
        elf, binary = elf or FIRMWARE_ELF, binary or HARNESS_BIN
        for path in (elf, binary):
            if not Path(path).exists():
                raise ActuatorError(f"{path} is missing: run `make -C firmware`")
        cmd = [str(binary), str(elf)]
        if realtime:
            cmd.append("--realtime")
        if sync_hz:
            if not realtime:
                raise ValueError(
                    "sync_hz needs realtime=True (lockstep pulses come from frame_pulse)"
                )
            cmd += ["--sync-hz", str(sync_hz)]
        self.realtime = realtime
        # A file, not a pipe: a harness that logs much must never block on a full pipe.
        self._stderr = tempfile.TemporaryFile(mode="w+")
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
        )
        first = self._proc.stdout.readline().split()
        ready = self._proc.stdout.readline().split()
        if len(first) != 2 or first[0] != "pty" or not ready or ready[0] != "ready":
            self._stderr.seek(0)
            err = self._stderr.read()
            self.close()
            raise ActuatorError(f"the simavr harness did not start: {first} {ready} {err}")
        self.pty = first[1]
        self.cycle = int(ready[1])
        self.edges: list[tuple[int, str, int]] = []
        self.pulses: list[int] = []
        # ICR1 as each pulse's capture latched it: the firmware's tick of that edge (low 16 bits).
        self.captures: list[int] = []
        self.resets: list[int] = []  # cycles at which the chip reset (its watchdog fired)
        self._cond = threading.Condition()
        self._replies: list[str] = []
        self._reader = threading.Thread(target=self._read_loop, name="simavr-harness", daemon=True)
        self._reader.start()

    def _read_loop(self) -> None:
        for line in self._proc.stdout:
            parts = line.split()
            if not parts:
                continue
            with self._cond:
                if parts[0] == "edge":
                    self.edges.append((int(parts[1]), parts[2], int(parts[3])))
                elif parts[0] == "pulse":
                    self.pulses.append(int(parts[1]))
                    self.captures.append(int(parts[2]))
                elif parts[0] == "reset":
                    self.resets.append(int(parts[1]))
                else:
                    self._replies.append(line.strip())
                self._cond.notify_all()
        with self._cond:
            self._replies.append("eof")
            self._cond.notify_all()

    def command(self, line: str, timeout_s: float = 30.0) -> str:
        """Sends one control line and returns the harness's answer ("at N", "ok")."""
        with self._cond:
            if self._proc.poll() is not None:
                raise ActuatorError(f"the simavr harness exited ({self._proc.returncode})")
            self._proc.stdin.write(line + "\n")
            self._proc.stdin.flush()
            if not self._cond.wait_for(lambda: self._replies, timeout=timeout_s):
                raise ActuatorError(f"the simavr harness did not answer {line!r}")
            reply = self._replies.pop(0)
        if reply.startswith("error") or reply == "eof":
            raise ActuatorError(f"simavr harness: {reply} (after {line!r})")
        return reply

    def run_to(self, cycle: int) -> int:
        """Runs the emulated MCU to CPU cycle ``cycle`` (lockstep); returns the cycle reached."""
        reply = self.command(f"run {int(cycle)}")
        self.cycle = int(reply.split()[1])
        return self.cycle

    def pulse(self, cycle: int, width_cycles: int) -> None:
        """Raises ICP1 at ``cycle`` for ``width_cycles``."""
        self.command(f"pulse {int(cycle)} {int(width_cycles)}")

    def drop_tx(self, n_bytes: int) -> None:
        """Discards the next ``n_bytes`` the firmware sends (a lost acknowledgement)."""
        self.command(f"drop_tx {int(n_bytes)}")

    def hang(self, interrupts: bool = False) -> None:
        """Fault injection: the firmware hangs now, its CPU spinning in place with interrupts
        off (``interrupts=True``: on, only the main loop stuck) until a reset ends it."""
        self.command("hang irq" if interrupts else "hang")

    def take_edges(self) -> list[tuple[int, str, int]]:
        """Edges reported since the last call."""
        with self._cond:
            edges, self.edges = self.edges, []
        return edges

    def close(self) -> None:
        """Stops the harness process; safe to call twice."""
        if self._proc.poll() is None:
            try:
                self._proc.stdin.write("quit\n")
                self._proc.stdin.flush()
                self._proc.wait(timeout=2)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self._proc.kill()
                self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout, self._stderr):
            if stream is None:
                continue
            try:
                stream.close()
            except (OSError, ValueError):
                pass


class SimavrActuator(SerialActuator):
    """The firmware in simavr, in lockstep with a simulator (module docstring).

    ``fire`` frames are the camera counters given to :meth:`frame_pulse`. Heartbeats follow
    the emulated clock (every ``heartbeat_s`` of emulated silence inside :meth:`advance_to`;
    None sends none, to let the firmware's host watchdog act). Timeouts are emulated time.
    ``elf`` runs another firmware build (default: ``firmware/build/firmware.elf``).
    """

    def __init__(
        self,
        *,
        heartbeat_s: float | None = 0.25,
        ack_timeout_s: float = 0.005,
        retries: int = 3,
        build: bool = True,
        first_seq: int = 1,
        elf: Path | None = None,
    ) -> None:
        self.harness = Harness(build=build, elf=elf)
        self._edges: list[tuple[float, str, bool]] = []
        self._emu_heartbeat_s = heartbeat_s
        self._first_counter: int | None = None
        try:
            super().__init__(
                self.harness.pty,
                ack_timeout_s=ack_timeout_s,
                retries=retries,
                heartbeat_s=None,
                clock=lambda: self.harness.cycle / CPU_HZ,
                first_seq=first_seq,
            )
        except Exception:
            self.harness.close()
            raise
        # Let the MCU boot (its UART is on after ~0.4 ms): bytes sent before are lost.
        self._run_cycles(round(BOOT_S * CPU_HZ))

    @property
    def time_s(self) -> float:
        """Emulated time since the MCU's reset."""
        return self.harness.cycle / CPU_HZ

    def _collect(self) -> None:
        for cycle, name, level in self.harness.take_edges():
            self._edges.append((cycle / CPU_HZ, name, bool(level)))

    def _run_cycles(self, target: int) -> None:
        self.harness.run_to(target)
        self._collect()

    def _wait(self, seconds: float) -> None:
        # Waiting for an acknowledgement is emulated time passing: 100 us per step, then a
        # short wall-clock wait for the pty to hand the harness's bytes over.
        self._run_cycles(self.harness.cycle + CPU_HZ // 10_000)
        super()._wait(0.0005)

    def frame_pulse(self, counter: int, t_s: float) -> None:
        """The camera captured frame ``counter`` at ``t_s``: its sync pulse rises on ICP1."""
        cycle = round(t_s * CPU_HZ)
        if cycle < self.harness.cycle:
            raise ActuatorError(
                f"frame {counter} pulse at {t_s:.6f} s is behind the emulator "
                f"({self.time_s:.6f} s): pulse frames before running past them"
            )
        if self._first_counter is None:
            self._first_counter = counter
            self.frame_offset = 1 - counter  # the firmware counts sync edges from 1
        self.harness.pulse(cycle, round(PULSE_WIDTH_S * CPU_HZ))

    def advance_to(self, t_s: float) -> list[tuple[float, str, bool]]:
        """Runs the emulated MCU to ``t_s``; returns the output edges up to then as
        ``(t_s, output, pressed)``, in time order."""
        target = round(t_s * CPU_HZ)
        while self.harness.cycle < target:
            # Chunks end where the host must act: a heartbeat due or a retransmission check.
            idle_step = round((self._emu_heartbeat_s or 0.25) * CPU_HZ)
            step = CPU_HZ // 1000 if self._pending else idle_step
            self._run_cycles(min(target, self.harness.cycle + step))
            self.poll()
            for seq in [s for s, p in self._pending.items() if p.ack or p.failed]:
                self.result(seq)  # raises on refusal or a dead link
            hb = self._emu_heartbeat_s
            if hb is not None and self.time_s - self._last_sent >= hb:
                self.submit(P.PING)
        self._collect()
        due = [e for e in self._edges if e[0] <= t_s]
        self._edges = [e for e in self._edges if e[0] > t_s]
        return due

    def drop_next_ack(self, n_bytes: int = ACK_WIRE_BYTES) -> None:
        """Fault injection: the next ``n_bytes`` the firmware sends are lost on the line
        (by default exactly one acknowledgement without a body)."""
        self.harness.drop_tx(n_bytes)

    def status(self) -> dict:
        facts = super().status()
        facts.update(backend="simavr", emulated_time_s=self.time_s)
        return facts

    def close(self) -> None:
        if getattr(self, "_closed", True):
            self.harness.close()
            return
        try:
            super().close()
        finally:
            self.harness.close()


def parked_fire_floor(
    delays_ticks: tuple[int, ...] = (0, 1, 40, 60, 79, 80, 100, 150, 200),
    reps: int = 40,
    seed: int = 1,
    elf: Path | None = None,
) -> dict:
    """How soon after its sync edge a FIRE parked for the next frame still fires: for each
    delay (ticks), over ``reps`` frames whose edges fall at seeded random phases of the
    firmware's 1 kHz tick, the fraction that fired and their error in ticks against edge +
    max(delay, the firmware's minimum delay), with the firmware's counters. ``elf`` measures
    another build, e.g. one made with ``make -C firmware B=/tmp/nofloor
    EXTRA_CFLAGS=-DMIN_DELAY_TICKS=1`` to see the floor the minimum delay covers."""
    import numpy as np

    rng = np.random.default_rng(seed)
    got: dict[int, list[float | None]] = {d: [] for d in delays_ticks}
    with SimavrActuator(build=elf is None, elf=elf) as act:
        min_ticks = round(act.status()["min_delay_s"] * P.TICKS_PER_S)
        t, k = 0.01, 0
        act.frame_pulse(k, t)
        act.advance_to(t + 2e-4)
        for _ in range(reps):
            for d in delays_ticks:
                out = ("left", "right")[(k // 2) % 2]
                act.fire(out, k + 1, d / P.TICKS_PER_S, 0.002)
                k += 1
                t += 0.005 + float(rng.uniform(0, 0.002))
                act.frame_pulse(k, t)
                ups = [e for e in act.advance_to(t + 0.0038) if e[2] and e[1] == out]
                want = act.harness.pulses[-1] + max(d, min_ticks) * CYCLES_PER_TICK
                err = (round(ups[0][0] * CPU_HZ) - want) / CYCLES_PER_TICK if ups else None
                got[d].append(err)
        counters = act.status()["counters"]
    per_delay = {}
    for d, errs in got.items():
        fired = [e for e in errs if e is not None]
        per_delay[str(d)] = {
            "fired": len(fired) / len(errs),
            "error_ticks_min": min(fired) if fired else None,
            "error_ticks_max": max(fired) if fired else None,
        }
    return {"min_delay_ticks": min_ticks, "reps": reps, "delays": per_delay, "counters": counters}
