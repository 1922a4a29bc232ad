"""The loop profile: everything that shapes what the controller sees and does, in one object.

The rig's real-time loop (camera -> perception -> Kalman -> controller -> actuator) and
the labels its predictors learn from must agree on a dozen settings: the camera rate, how
the ball is measured, the ball filter, how many frames a decision leads its flip, how long
the bat is held, how a launch is segmented and judged. They live in ONE section of
``params.yaml`` (``loop:``), read into :class:`LoopProfile`. Every consumer takes it
explicitly: the collect, label, train and evaluate stages, ``rig.loop.RigLoop``, the
simulated shot and the rig CLI. None of them keeps a default of its own for these fields,
and a trained controller carries the profile it was trained under
(:mod:`pipeline.models.bundle`), so that it is never driven by another loop.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from pipeline.estimation.kalman import KalmanParams
from pipeline.shots.launch import LaunchParams
from pipeline.vision.tracker import TrackerParams

SECTION = "loop"
PERCEPTIONS = ("truth_noise", "tracker")


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class KalmanSettings(_Frozen):
    """The ball filter (eqs 4.8-4.13) the loop runs and the labels' z_F comes from."""

    sigma_a: Annotated[float, Field(gt=0)]  # m/s^2, eq 4.12
    sigma_b: Annotated[float, Field(gt=0)]  # m, eq 4.13
    gate: Annotated[float, Field(gt=0)]  # innovation gate, Mahalanobis

    def params(self) -> KalmanParams:
        return KalmanParams(sigma_a=self.sigma_a, sigma_b=self.sigma_b, gate=self.gate)


class RimBiasSettings(_Frozen):
    """The chrome rim's centre offset (pipeline.vision.rim_bias): measured on ``samples``
    rendered balls and taken off the tracker's centres when ``correct``."""

    correct: bool
    samples: Annotated[int, Field(ge=20)]
    seed: int
    max_speed_mps: Annotated[float, Field(ge=0)]

    def measure_kwargs(self) -> dict:
        """The keyword arguments of :func:`pipeline.vision.rim_bias.measure`."""
        return self.model_dump(exclude={"correct"})


class PerceptionSettings(_Frozen):
    """How the ball is measured: simulator truth plus noise, or the tracker on pixels."""

    kind: Literal["truth_noise", "tracker"]
    sigma_m: Annotated[float, Field(ge=0, le=0.05)]  # truth_noise: per axis, m
    gi_compensation: bool  # tracker: GI gain correction in front of the background model
    rim_bias: RimBiasSettings
    # A session in which the tracker found the ball in fewer of the frames with a ball in
    # view than this says so loudly, during and at the end of the run.
    min_detection: Annotated[float, Field(ge=0, le=1)]
    tracker: TrackerParams


class JudgingSettings(_Frozen):
    """How a shot's launch is segmented, fitted (eq 5.5) and judged (thesis 5.5.3)."""

    flipper: Literal["left", "right"]
    delta: Annotated[float, Field(gt=0)]  # Deming: var(x errors) / var(y errors)
    swing_s: Annotated[float, Field(ge=0)]
    clearance: Annotated[float, Field(ge=0)]
    min_speed: Annotated[float, Field(ge=0)]
    max_offset: Annotated[float, Field(gt=0)]
    min_points: Annotated[int, Field(ge=2)]
    tolerance_in: dict[str, Annotated[float, Field(gt=0)]]  # hit: |e_d| <= this, per target

    def launch(self) -> LaunchParams:
        return LaunchParams(
            self.swing_s, self.clearance, self.min_speed, self.max_offset, self.min_points
        )

    def tolerance(self, target: str) -> float:
        """The hit tolerance of ``target``, inches."""
        try:
            return self.tolerance_in[target]
        except KeyError:
            raise ValueError(
                f"target '{target}' has no hit tolerance in loop.judging.tolerance_in "
                f"(has {sorted(self.tolerance_in)})"
            ) from None


class MPCSettings(_Frozen):
    """The shot-aiming controller's solver (eqs 5.9-5.13)."""

    solver: Literal["sampling", "secant"]
    # N of the sampling solver; at most 10000 (the default 20 x 500): one decision predicts
    # every sample in one batch within a frame period, and 1e8 would ask for ~48 GiB.
    samples: Annotated[int, Field(ge=2, le=10_000)]


class LoopProfile(_Frozen):
    """params.yaml ``loop:``; every field is documented there."""

    playfield: str
    camera_hz: Annotated[float, Field(gt=0, le=1000)]
    # At most 255: the firmware's MAX_FRAMES_AHEAD (firmware/src/config.h), the farthest
    # frame a FIRE may name (5 s at 50 Hz, beyond any shot's decision).
    lead_frames: Annotated[int, Field(ge=1, le=255)]
    hold_s: Annotated[float, Field(gt=0, le=2)]
    actuator_jitter_s: Annotated[float, Field(ge=0, lt=1e-3)]
    after_flip_s: Annotated[float, Field(gt=0)]
    timeout_s: Annotated[float, Field(gt=0)]
    kalman: KalmanSettings
    perception: PerceptionSettings
    judging: JudgingSettings
    mpc: MPCSettings

    @property
    def period_s(self) -> float:
        return 1.0 / self.camera_hz

    def kalman_params(self) -> KalmanParams:
        return self.kalman.params()

    def digest(self) -> str:
        """A short hash of the profile (sessions and bundles compare it)."""
        text = json.dumps(self.model_dump(mode="json"), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def differences(self, other: LoopProfile) -> list[str]:
        """The dotted keys whose values differ between ``self`` and ``other``."""
        return _diff(self.model_dump(mode="json"), other.model_dump(mode="json"), "")


def _diff(a, b, prefix: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix[:-1]} ({a!r} vs {b!r})"]


def check_frame_rate(profile: LoopProfile, playfield) -> None:
    """Refuse a camera rate the simulator cannot run on ``playfield``: it shows the game at a
    physics step, so a frame period must be a whole number of the table's steps
    (``physics.dt``); a ValueError names the key and rates that are."""
    step_hz = 1.0 / playfield.physics.dt
    steps = step_hz / profile.camera_hz
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        whole = [step_hz / n for n in range(1, 1000) if 20 <= step_hz / n <= 500]
        rates = ", ".join(f"{r:g}" for r in sorted(whole) if abs(r - round(r)) < 1e-9)
        raise ValueError(
            f"loop.camera_hz {profile.camera_hz:g}: its frame period "
            f"({1e3 / profile.camera_hz:.4g} ms) is not a whole number of {playfield.name}'s "
            f"{playfield.physics.dt * 1e3:g} ms physics steps (physics.dt); rates that are: "
            f"{rates} Hz"
        )


def load_profile(params_path: str | Path) -> LoopProfile:
    """The ``loop:`` section of ``params_path`` (an error names the file and the key)."""
    from pipeline.params import load_section

    return load_section(params_path, SECTION, LoopProfile, required=True)
