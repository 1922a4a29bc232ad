"""The rig's real-time loop: camera -> perception -> Kalman -> controller -> actuator.

ONE per-frame step, :meth:`RigLoop.process`, is used by every backend (simulated, emulated in
simavr, real hardware) and every mode (collection, control, dry run), under two runners:

- :func:`run_lockstep` for the simulator: the simulated camera advances the game to the next
  frame instant, captures, and the frame is processed; no wall clock paces anything, so a
  run is a pure function of its seeds (thesis 5.1.2's collection, 5.5's evaluation).
- :class:`ThreadedRunner` for hardware: a camera thread grabs frames into a bounded queue
  (the thesis' data buffer, 4.3) and the main thread processes them as they come; a full
  queue drops the frame, which then shows as a counter gap.

Everything that shapes what the loop sees and does comes from ONE
:class:`~pipeline.profile.LoopProfile` (params.yaml ``loop:``, or a controller bundle's):
the camera rate, the Kalman filter, the decision lead. The loop has no defaults of its own
for them.

Timing follows the thesis' synchroniser (Figure 5.6): a decision made on frame k fires at
the sync edge of frame k + ``lead_frames`` (the profile's; 1 is the next frame capture) plus the
decision's ``delay_s``, so the host's own latency never moves a shot. The fire instant is
therefore t_k + lead_frames * period + delay_s on the camera clock; the controller's state
is the Kalman state at t_k. A decision that is stale fires nothing and is logged with why:
``ball_lost`` (no track, or the ball unseen for more than a few frames), ``late``
(finished after its frame's deadline, the next edge), ``refused`` (the actuator said no).

Every frame leaves a :class:`FrameRecord` with its latency split (capture, track, estimate,
decide, send; perf_counter_ns). Records are kept (``keep_records``) and handed to ``sink``,
a callable per record, where the recorder plugs in.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.control.base import Controller, Decision
from pipeline.control.evaluation import percentiles
from pipeline.estimation.kalman import BallKalman
from pipeline.profile import LoopProfile
from rig.actuators.base import Actuator, ActuatorError

NAN = math.nan
LATENCY_FIELDS = ("capture_us", "track_us", "estimate_us", "decide_us", "send_us", "total_us")
STALE = ("ball_lost", "late", "refused")


@dataclass(slots=True)
class FrameRecord:
    """What the loop did with one frame (one row of the loop's log)."""

    counter: int  # camera frame counter
    t_ns: int  # camera timestamp (exposure start)
    dropped: int  # frames missing just before this one (counter gap)
    found: bool  # the ball was measured
    x: float  # measured position, playfield frame, m (NaN when not found)
    y: float
    u: float  # distorted pixel centre (NaN when unknown)
    v: float
    state: tuple | None  # Kalman state m = [x, xdot, xddot, y, ydot, yddot] at t_ns
    capture_us: float  # getting the frame to the loop (render / queue wait)
    track_us: float  # perception
    estimate_us: float  # Kalman update
    decide_us: float  # controller
    send_us: float  # actuator command
    total_us: float  # capture + everything up to the end of the send
    fire: bool = False  # the controller decided to fire on this frame
    fired: bool = False  # ... and the command went out
    output: str = ""
    fire_frame: int = -1  # the sync edge the fire is scheduled on
    delay_s: float = NAN  # after that edge
    hold_s: float = NAN
    stale: str = ""  # why a fire decision was not sent (one of STALE + detail)
    reason: str = ""  # the decision's own reason
    over_deadline: bool = False  # the decision finished after the next frame edge

    @property
    def t(self) -> float:
        """Camera timestamp in seconds."""
        return self.t_ns * 1e-9

    def fire_time_ns(self, period_ns: int, lead_frames: int) -> int | None:
        """Nominal fire instant on the camera clock (None when nothing was fired)."""
        if not self.fired:
            return None
        return self.t_ns + lead_frames * period_ns + round(self.delay_s * 1e9)

    def to_dict(self) -> dict:
        return asdict(self)


class ClockMap:
    """Maps camera frame counters and timestamps to the actuator's frame counter and clock.

    Feed it pairs (camera counter, camera t_ns) and (actuator frame, actuator edge time, s)
    for the same sync edge as the actuator reports them. ``offset`` is actuator frame minus
    camera counter (constant while no pulse is lost; each change is a ``slip``); ``drift_ppm``
    is the rate of the actuator's clock against the camera's, from a least-squares line.
    """

    def __init__(self, keep: int = 4096):
        self.cam: deque[float] = deque(maxlen=keep)
        self.act: deque[float] = deque(maxlen=keep)
        self.offset: int | None = None
        self.slips = 0
        self.samples = 0

    def observe(self, counter: int, t_ns: int, act_frame: int, act_edge_s: float) -> None:
        off = int(act_frame) - int(counter)
        if self.offset is not None and off != self.offset:
            self.slips += 1
        self.offset = off
        self.cam.append(t_ns * 1e-9)
        self.act.append(float(act_edge_s))
        self.samples += 1

    def to_actuator_frame(self, counter: int) -> int:
        """The actuator's counter for camera frame ``counter``."""
        if self.offset is None:
            raise RuntimeError("no clock sample yet: observe() a sync edge first")
        return counter + self.offset

    @property
    def drift_ppm(self) -> float:
        """(actuator rate / camera rate - 1) in parts per million (NaN with < 2 samples)."""
        if len(self.cam) < 2:
            return NAN
        c = np.asarray(self.cam)
        a = np.asarray(self.act)
        c = c - c[0]
        a = a - a[0]
        if not np.ptp(c) > 0:
            return NAN
        slope = float(np.polyfit(c, a, 1)[0])
        return (slope - 1.0) * 1e6

    def summary(self) -> dict:
        d = self.drift_ppm
        return {
            "samples": self.samples,
            "offset": self.offset,
            "slips": self.slips,
            "drift_ppm": None if math.isnan(d) else d,
        }


class RigLoop:
    """The per-frame step shared by every runner.

    ``perception`` measures the ball (:mod:`rig.perception`); ``controller`` decides (a
    :class:`~pipeline.control.base.Controller`, or None to only track); ``actuator`` fires.
    ``profile`` gives the camera's frame period, the ball filter and the decision lead;
    ``dry_run`` decides but never actuates (the thesis' inference mode). A decision on a
    ball not seen for more than ``max_coast_frames`` frames (the filter only predicting) is
    stale, as is one without a track. ``enforce_deadline`` refuses decisions that finish
    after the next frame edge by the wall clock (on for hardware; the simulator's lockstep
    shots (:mod:`rig.session`) record it but leave it off, because wall time must not change
    a simulated dataset).
    """

    def __init__(
        self,
        perception,
        controller: Controller | None,
        actuator: Actuator | None,
        profile: LoopProfile,
        *,
        dry_run: bool = False,
        enforce_deadline: bool = True,
        sink: Callable[[FrameRecord], None] | None = None,
        keep_records: bool = True,
        heartbeat_s: float = 0.25,
        clock_every: int = 50,
        max_coast_frames: int = 2,
    ):
        if not isinstance(profile, LoopProfile):
            raise TypeError(f"profile must be a pipeline.profile.LoopProfile, got {profile!r}")
        if actuator is None and controller is not None and not dry_run:
            raise ValueError("a controller without an actuator: pass one, or dry_run=True")
        self.perception = perception
        self.controller = controller
        self.actuator = actuator
        self.profile = profile
        self.period_s = profile.period_s
        self.period_ns = round(self.period_s * 1e9)
        self.kalman = BallKalman(profile.kalman_params())
        self.lead_frames = profile.lead_frames
        self.dry_run = dry_run
        self.enforce_deadline = enforce_deadline
        self.sink = sink
        self.keep_records = keep_records
        self.heartbeat_ns = round(heartbeat_s * 1e9)
        self.clock_every = int(clock_every)
        self.max_coast_frames = int(max_coast_frames)
        self.clock = ClockMap()
        self.records: list[FrameRecord] = []
        self.reset_counts()

    def reset_counts(self) -> None:
        self.frames = 0
        self.dropped = 0
        self.fired = 0
        self.found = 0  # frames in which perception measured the ball
        self.stale: Counter[str] = Counter()
        self.over_deadline = 0
        self._last_counter: int | None = None
        self._last_hb: int | None = None
        self._missed = 0  # frames in a row without the ball
        self._lat: dict[str, list[float]] = {k: [] for k in LATENCY_FIELDS}

    def new_shot(self) -> None:
        """Forget the ball (a new shot or game): filter, perception and controller state.
        Counters, latencies and the clock map run on; the frame-counter check restarts."""
        self.kalman.reset()
        reset = getattr(self.perception, "reset", None)
        if reset is not None:
            reset()
        if self.controller is not None:
            self.controller.reset()
        self._last_counter = None
        self._last_hb = None
        self._missed = 0

    # --- the step -------------------------------------------------------------------------
    def process(self, frame, capture_ns: int = 0, received_ns: int | None = None) -> FrameRecord:
        """Run one frame through perception, filter, controller and actuator.

        ``capture_ns`` is the host time it took to get the frame here (render, queue);
        ``received_ns`` the perf_counter_ns at which it arrived (default: now). The deadline
        of a decision is the next frame edge: ``lead_frames`` periods after the arrival.
        """
        t0 = time.perf_counter_ns()
        arrived = t0 if received_ns is None else received_ns
        dropped = 0
        if self._last_counter is not None:
            gap = frame.counter - self._last_counter - 1
            if gap < 0:
                raise ValueError(
                    f"frame counter went back from {self._last_counter} to {frame.counter}: "
                    "a new stream needs new_shot()"
                )
            dropped = gap
        self._last_counter = frame.counter
        m = self.perception.measure(frame)
        self._missed = 0 if m.found else self._missed + 1
        t1 = time.perf_counter_ns()
        st = self.kalman.update(frame.t_ns, m.xy if m.found else None)
        t2 = time.perf_counter_ns()
        dec: Decision | None = None
        if self.controller is not None:
            dec = self.controller.decide(frame.t_ns, frame.counter, st, self.period_s)
        t3 = time.perf_counter_ns()
        xy = m.xy if m.found and m.xy is not None else (NAN, NAN)
        uv = m.uv if m.uv is not None else (NAN, NAN)
        rec = FrameRecord(
            frame.counter,
            frame.t_ns,
            dropped,
            m.found,
            float(xy[0]),
            float(xy[1]),
            float(uv[0]),
            float(uv[1]),
            None if st is None else tuple(float(s) for s in st),
            capture_ns * 1e-3,
            (t1 - t0) * 1e-3,
            (t2 - t1) * 1e-3,
            (t3 - t2) * 1e-3,
            0.0,
            0.0,
        )
        if dec is not None:
            rec.reason = dec.reason
            if dec.fire:
                self._send(rec, dec, st, arrived, t3)
        t4 = time.perf_counter_ns()
        rec.send_us = (t4 - t3) * 1e-3
        rec.total_us = (t4 - t0) * 1e-3 + rec.capture_us
        self._housekeeping(frame)
        self._account(rec)
        return rec

    def _send(self, rec: FrameRecord, dec: Decision, st, arrived: int, now: int) -> None:
        rec.fire = True
        rec.output = dec.output
        rec.fire_frame = rec.counter + self.lead_frames
        rec.delay_s = float(dec.delay_s)
        rec.hold_s = float(dec.hold_s)
        rec.over_deadline = now - arrived > self.lead_frames * self.period_ns
        if st is None or self._missed > self.max_coast_frames:
            rec.stale = "ball_lost"
        elif rec.over_deadline and self.enforce_deadline:
            rec.stale = f"late: decided {(now - arrived) * 1e-6:.2f} ms after the frame arrived"
        elif not 0 <= dec.delay_s < self.period_s:
            rec.stale = f"refused: delay {dec.delay_s} s outside [0, frame period)"
        elif self.dry_run:
            return
        else:
            try:
                self.actuator.fire(dec.output, rec.fire_frame, dec.delay_s, dec.hold_s)
                rec.fired = True
            except ActuatorError as e:
                rec.stale = f"refused: {e}"

    def _housekeeping(self, frame) -> None:
        act = self.actuator
        if act is None:
            return
        if self._last_hb is None or frame.t_ns - self._last_hb >= self.heartbeat_ns:
            act.heartbeat()
            self._last_hb = frame.t_ns
        if self.clock_every and self.frames % self.clock_every == 0:
            s = act.status()
            if s.get("frame") == frame.counter and s.get("edge_s") is not None:
                self.clock.observe(frame.counter, frame.t_ns, s["frame"], s["edge_s"])
            elif s.get("mcu_frame") is not None and hasattr(act, "frame_offset"):
                # Firmware on a real link counts the sync pulses itself. The camera pulses at
                # exposure start and the frame reaches us after readout, well inside one period,
                # so the newest edge the firmware has latched now is this frame's: that pairs
                # the two counters, and fires name the firmware's frame through the offset.
                self.clock.observe(frame.counter, frame.t_ns, s["mcu_frame"], s["mcu_time_s"])
                act.frame_offset = self.clock.offset

    def _account(self, rec: FrameRecord) -> None:
        self.frames += 1
        self.dropped += rec.dropped
        self.fired += rec.fired
        self.found += rec.found
        self.over_deadline += rec.over_deadline
        if rec.stale:
            self.stale[rec.stale.split(":")[0]] += 1
        lat = self._lat
        lat["capture_us"].append(rec.capture_us)
        lat["track_us"].append(rec.track_us)
        lat["estimate_us"].append(rec.estimate_us)
        lat["decide_us"].append(rec.decide_us)
        lat["send_us"].append(rec.send_us)
        lat["total_us"].append(rec.total_us)
        if self.keep_records:
            self.records.append(rec)
        if self.sink is not None:
            self.sink(rec)

    # --- reporting ------------------------------------------------------------------------
    def latencies(self) -> dict[str, np.ndarray]:
        """Every frame's latency split so far, microseconds."""
        return {k: np.asarray(v) for k, v in self._lat.items()}

    def summary(self) -> dict:
        """Frames, dropped frames, fires, stale decisions, latency percentiles, clock map."""
        return {
            "frames": self.frames,
            "dropped_frames": self.dropped,
            "fired": self.fired,
            "stale": dict(self.stale),
            "over_deadline": self.over_deadline,
            "latency_us": latency_percentiles(self._lat),
            "found": self.found,
            "clock": self.clock.summary(),
        }


def latency_percentiles(lat: dict[str, list[float] | np.ndarray]) -> dict[str, dict]:
    """p50 / p90 / p99 / max of each latency field (microseconds)."""
    return {k: percentiles(np.asarray(v, float)) for k, v in lat.items()}


# --- runners ------------------------------------------------------------------------------
StopRule = Callable[[FrameRecord], str | None]


def run_lockstep(
    loop: RigLoop, camera, stop: StopRule | None = None, max_frames: int | None = None
) -> str:
    """Grab and process frames of a simulated ``camera`` one after the other until ``stop``
    (called with each record) returns a reason, or ``max_frames``; returns the reason."""
    n = 0
    while max_frames is None or n < max_frames:
        t = time.perf_counter_ns()
        frame = camera.grab()
        arrived = time.perf_counter_ns()
        if frame is None:
            return "end_of_stream"
        rec = loop.process(frame, capture_ns=arrived - t, received_ns=arrived)
        n += 1
        if stop is not None:
            why = stop(rec)
            if why:
                return why
    return "max_frames"


class ThreadedRunner:
    """Real-time runner: a camera thread fills a bounded queue, this thread processes it.

    ``source`` has ``grab() -> Frame | None`` (blocking until the next frame; None at the
    end) and ``close()``. A frame that finds the queue full is dropped (counted in
    ``overflow``; the loop sees the counter gap). On any error or Ctrl-C the actuator's
    pending fires are cancelled and every output released.
    """

    def __init__(self, loop: RigLoop, source, queue_size: int = 8):
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.loop = loop
        self.source = source
        self.q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.overflow = 0
        self.max_queue = 0
        self._stop = threading.Event()
        self._error: BaseException | None = None

    def _camera(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.source.grab()
                if frame is None:
                    break
                try:
                    self.q.put_nowait((frame, time.perf_counter_ns()))
                except queue.Full:
                    self.overflow += 1
        except BaseException as e:  # handed to the main thread, which raises it
            self._error = e
        finally:
            self._put_end()

    def _put_end(self) -> None:
        while True:
            try:
                self.q.put(None, timeout=0.05)
                return
            except queue.Full:
                if self._stop.is_set():
                    return

    def stop(self) -> None:
        """Ask the run to end after the frame in progress."""
        self._stop.set()

    def run(
        self,
        stop: StopRule | None = None,
        max_frames: int | None = None,
        duration_s: float | None = None,
    ) -> dict:
        """Process frames until the source ends, ``stop`` gives a reason, ``max_frames`` or
        ``duration_s`` of wall time; returns the loop's summary plus the runner's facts."""
        cam = threading.Thread(target=self._camera, name="rig-camera", daemon=True)
        t_start = time.perf_counter()
        reason = "end_of_stream"
        n = 0
        cam.start()
        try:
            while True:
                if max_frames is not None and n >= max_frames:
                    reason = "max_frames"
                    break
                if duration_s is not None and time.perf_counter() - t_start >= duration_s:
                    reason = "duration"
                    break
                try:
                    item = self.q.get(timeout=0.5)
                except queue.Empty:
                    continue
                if item is None:
                    break
                self.max_queue = max(self.max_queue, self.q.qsize() + 1)
                frame, received = item
                rec = self.loop.process(
                    frame, capture_ns=time.perf_counter_ns() - received, received_ns=received
                )
                n += 1
                if stop is not None:
                    why = stop(rec)
                    if why:
                        reason = why
                        break
        except BaseException:
            self._safe_outputs()
            raise
        finally:
            self._stop.set()
            self.source.close()
            # Unblock a camera thread stuck on a full queue, then wait for it.
            while cam.is_alive():
                try:
                    self.q.get_nowait()
                except queue.Empty:
                    pass
                cam.join(timeout=0.05)
        if self._error is not None:
            self._safe_outputs()
            raise self._error
        out = self.loop.summary()
        out.update(
            reason=reason,
            wall_s=time.perf_counter() - t_start,
            queue_overflow=self.overflow,
            max_queue=self.max_queue,
        )
        return out

    def _safe_outputs(self) -> None:
        act = self.loop.actuator
        if act is not None:
            try:
                act.cancel()
                act.release()
            except Exception:  # noqa: BLE001 - releasing is best effort on the way out
                pass
