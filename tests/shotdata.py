"""Small shot datasets made with the simulator, in the columns of the SHOTS/TRACKS contract.

A stand-in for the ``collect`` stage in the tests of labels, models and stages: each shot
drops the ball at a ramp point (or cradles it), samples the truth at ``hz`` with Gaussian
noise of ``noise`` m (125 Hz and 1.5 mm by default: a faster, noisier camera than the loop
profile's 50 Hz and 0.5 mm, which the labels must cope with as well), and fires the left
flipper once the ball crosses a swept x on the bat (plus a swept delay within the frame),
like the collector's timing sweep.

Also the params files of the stage tests: the project's ``params.yaml`` (its ``loop:``
section, which every stage of chapter 5 requires) with a test's overrides merged in.
"""

from __future__ import annotations

import copy
import functools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from pipeline.shots.schema import SHOTS, SPLITS, STARTS, TRACKS, UNLABELLED
from pipeline.sim.game import PinballGame

_DROP = {"ramp_upper": "left.upper", "ramp_middle": "left.middle", "ramp_lower": "left.lower"}
_AFTER_S = 0.3  # frames recorded after the flip command
_MAX_WAIT_S = 3.0
PARAMS_YAML = Path(__file__).resolve().parents[1] / "params.yaml"


def project_params() -> dict:
    """The project's params.yaml as a mapping (a fresh copy each call)."""
    return yaml.safe_load(PARAMS_YAML.read_text())


def merged(base: dict, over: dict) -> dict:
    """``base`` with ``over`` merged in, mappings key by key, anything else replaced (neither
    argument is changed)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def loop_section(**over) -> dict:
    """The project's ``loop:`` section with ``over`` merged in (e.g. ``perception={"kind":
    "tracker"}``)."""
    return merged(project_params()["loop"], over)


def write_params(path: Path, sections: dict, loop: dict | None = None) -> Path:
    """A params file at ``path``: ``sections`` and the project's ``loop:`` section with
    ``loop`` merged in (``sections["loop"]``, when given, replaces it whole)."""
    doc = {"loop": loop_section(**(loop or {})), **copy.deepcopy(sections)}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def simulate_shot(
    start: str, trigger_x: float, delay: float, seed: int, hz: float = 125.0, noise: float = 0.0015
) -> tuple[float, list[tuple[float, float, float, str]]]:
    """One shot: (flip_time, frames (t, x, y, phase)); the flip fires ``delay`` s after the
    first frame whose true ball x exceeds ``trigger_x``."""
    rng = np.random.default_rng(seed)
    g = PinballGame("default", seed=seed)
    if start == "cradled":
        g.cradle("left")
        g.release("left")
    else:
        g.drop(_DROP[start])
    period = 1.0 / hz
    frames, flip_time = [], None
    t_end = g.t + _MAX_WAIT_S
    while g.t < t_end:
        g.advance(period)
        x, y, _, _ = g.ball_state()
        phase = "approach" if flip_time is None else "after"
        if math.isfinite(x):
            frames.append(
                (g.t, x + noise * rng.standard_normal(), y + noise * rng.standard_normal(), phase)
            )
        if flip_time is None and math.isfinite(x) and x >= trigger_x:
            g.advance(delay)
            flip_time = g.t
            g.press("left")
            rest = period - delay
            g.advance(rest)
            x, y, _, _ = g.ball_state()
            if math.isfinite(x):
                frames.append(
                    (
                        g.t,
                        x + noise * rng.standard_normal(),
                        y + noise * rng.standard_normal(),
                        "after",
                    )
                )
            t_end = g.t + _AFTER_S
    if flip_time is None:
        flip_time = g.t
    return flip_time, frames


@functools.lru_cache(maxsize=8)
def shot_tables(
    n_per_start: int = 10,
    seed: int = 0,
    starts: tuple = STARTS[:3],
    validation_every: int = 3,
    hz: float = 125.0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(shots, tracks) DataFrames with the contract's columns, labels NaN, "unlabelled".

    Trigger x and frame delay sweep evenly over the bat for each start; every
    ``validation_every``-th shot goes to the validation split. Cached: treat as read-only.
    """
    shots, tracks = [], []
    sid = 0
    for si, start in enumerate(starts):
        lo, hi = (0.012, 0.05) if start == "cradled" else (0.0, 0.055)
        for k in range(n_per_start):
            u = (k + 0.5) / n_per_start
            trigger = lo + u * (hi - lo)
            delay = 0.02 * ((k * 0.618) % 1.0)
            s = seed * 100_000 + si * 1000 + k
            flip_time, frames = simulate_shot(start, trigger, delay * 50.0 / hz, s, hz=hz)
            shots.append(
                {
                    "shot_id": sid,
                    "split": SPLITS[int(k % validation_every == 0)],
                    "start": start,
                    "seed": s,
                    "flip_time": flip_time,
                    "flip_delay": delay,
                    "x_F": math.nan,
                    "y_F": math.nan,
                    "xdot_F": math.nan,
                    "ydot_F": math.nan,
                    "beta1": math.nan,
                    "beta0": math.nan,
                    "launch_points": 0,
                    "flags": UNLABELLED,
                }
            )
            for t, x, y, phase in frames:
                tracks.append(
                    {
                        "shot_id": sid,
                        "t": t,
                        "u": math.nan,
                        "v": math.nan,
                        "x": x,
                        "y": y,
                        "phase": phase,
                        "source": "truth_noise",
                    }
                )
            sid += 1
    return (pd.DataFrame(shots, columns=SHOTS.names), pd.DataFrame(tracks, columns=TRACKS.names))


def synthetic_states(n: int = 120, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(Z, Y): ``n`` states z = (x, y, xdot, ydot) around the bat's and a smooth, slightly
    curved map to (beta1, beta0): data a predictor fits without a simulator."""
    rng = np.random.default_rng(seed)
    Z = np.column_stack(
        [rng.uniform(0.0, 0.06, n), rng.uniform(0.0, 0.04, n), rng.normal(0.4, 0.15, n),
         rng.normal(-0.3, 0.1, n)]
    )  # fmt: skip
    Y = np.column_stack([0.5 * Z[:, 2] + 3 * Z[:, 0] ** 2, 0.02 + 0.3 * Z[:, 1] - 0.1 * Z[:, 3]])
    return Z, Y
