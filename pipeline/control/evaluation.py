"""Judging aimed shots (thesis 5.5) and summarising an evaluation: pure functions of
tracked frames, no loop, no simulator.

A shot is judged as the thesis judged it, with the loop profile's judging settings
(:class:`pipeline.profile.JudgingSettings`):

- error = signed perpendicular distance (eq 5.9) of the *actual* launch line from the target
  centre, in inches; the actual line is the Deming fit of the tracked launch phase (the same
  segmentation and fit as the ``label`` stage: :mod:`pipeline.shots.launch`, ``deming``);
- hit = |error| <= the target's tolerance (0.95 in for the stand targets A and B, 1.1 in for
  the ramp entrances C and D by default);
- sim_hit = the simulator's own record: a ``target_hit`` event of that target after the flip
  (False where there is no simulator: a real machine's recorded session);
- |error| > 7 in: kept and counted as an outlier (the thesis retook 9 such shots of 720).

The shots themselves are run by the rig's control session (:mod:`rig.session`), on the
simulator by the evaluate stage and ``rig control`` alike, or on a real machine.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable

import numpy as np
import pyarrow as pa

from pipeline.control.engine import aim_error
from pipeline.control.mpc import in_polygon
from pipeline.playfield import Playfield
from pipeline.profile import JudgingSettings
from pipeline.shots.deming import launch_line
from pipeline.shots.launch import launch_segment
from pipeline.sim import events as ev

INCH = 0.0254  # m
OUTLIER_IN = 7.0  # the thesis retook shots with errors beyond +-7 in
CONTROLLERS = ("sac", "asac", "oracle")
# The evaluate stage's trials; "session" rows are recorded rig control sessions it scored.
TRIALS = ("sac_vs_asac", "models", "oracle", "train_size", "session")

# Reasons a shot has no error value (the ``flags`` column).
NO_FIRE = "no_fire"  # the controller never fired
NO_LAUNCH = "no_launch"  # fired, but no launch phase was found in the track
TOO_FEW = "too_few_launch_points"
FLAT = "launch_parallel_to_x"

#: The one declaration of ``datasets/evaluation/shots.parquet``: one row per shot.
SHOTS_SCHEMA = pa.schema(
    [
        pa.field("trial", pa.string(), nullable=False),  # one of TRIALS
        pa.field("model", pa.string(), nullable=False),  # predictor name, or "oracle"
        pa.field("controller", pa.string(), nullable=False),  # one of CONTROLLERS
        pa.field("target", pa.string(), nullable=False),
        pa.field("start", pa.string(), nullable=False),
        pa.field("train_size", pa.int64(), nullable=False),  # shots the predictor learned from
        pa.field("index", pa.int64(), nullable=False),  # shot within (trial, target, start)
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("fired", pa.bool_(), nullable=False),
        pa.field("flip_time", pa.float64()),  # s, simulation time the coil was energised
        pa.field("delay_s", pa.float64()),  # commanded delay after the sync edge
        pa.field("error_in", pa.float64()),  # NaN when the shot has no launch line
        pa.field("hit", pa.bool_(), nullable=False),
        pa.field("sim_hit", pa.bool_(), nullable=False),
        pa.field("outlier", pa.bool_(), nullable=False),  # |error| > 7 in
        pa.field("decision_latency_us", pa.float64()),  # the firing decision's (NaN: none)
        pa.field("flags", pa.string(), nullable=False),  # "" or why there is no error
    ]
)


def launch_error(
    records, flip_time: float, target_xy, pf: Playfield, judging: JudgingSettings
) -> tuple[float, str]:
    """e_d (m) of the actual launch line of a shot's tracked frames (anything with ``t``,
    ``found``, ``x``, ``y``), and a flag ("" = ok)."""
    t = np.array([r.t for r in records], float)
    x = np.array([r.x if r.found else math.nan for r in records], float)
    y = np.array([r.y if r.found else math.nan for r in records], float)
    launch, delta = judging.launch(), judging.delta
    flipper = pf.flippers[judging.flipper]
    seg = launch_segment(t, x, y, flip_time, flipper, pf.ball.radius, launch)
    if seg is None:
        return math.nan, NO_LAUNCH
    a, b = seg
    if b - a < launch.min_points:
        return math.nan, TOO_FEW
    b1, b0 = launch_line(x[a:b], y[a:b], delta)
    if not math.isfinite(b1):
        return math.nan, FLAT
    return float(aim_error(target_xy, np.array([[b1, b0]]))[0]), ""


def sim_hit(events: Iterable, target: str, after_t: float) -> bool:
    """Whether the simulator recorded ``target`` struck at or after ``after_t``."""
    return any(e.kind == ev.TARGET_HIT and e.element == target and e.t >= after_t for e in events)


def control_window(records, pf: Playfield, side: str = "left", up_max: float = 0.05):
    """The frames of the ball's first roll through the control region: in it and not moving
    up the playfield (ydot <= ``up_max``: a ball creeping out of the cradle jitters about 0),
    frame after frame. Returns (t, x, y) arrays, empty when it never rolls through. Later
    visits (the ball bouncing back from the bat's tip or lying by it) are no rolling shot."""
    poly = pf.control_region[side]
    run = []
    for r in records:
        ok = r.found and r.state is not None and r.state[4] <= up_max
        if ok and in_polygon(r.x, r.y, poly):
            run.append((r.t, r.x, r.y))
        elif run:
            break
    a = np.array(run, float).reshape(-1, 3)
    return a[:, 0], a[:, 1], a[:, 2]


def flip_grid(
    records, pf: Playfield, period_s: float, step_m: float, lead_frames: int
) -> np.ndarray:
    """Candidate flip times for the oracle's coarse scan: one per ``step_m`` of ball travel
    through the control region (a cradled ball creeps, then rolls: equal steps in time would
    waste most forks on the creep), shifted by the ``lead_frames`` to one more frame periods
    between a decision in the region and its flip. Empty when the ball never rolls through."""
    t, x, y = control_window(records, pf)
    if t.size < 2:
        return np.empty(0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    marks = np.arange(0.0, s[-1], step_m)
    times = np.interp(marks, s, t) if s[-1] > 0 else t[:1]
    lo, hi = lead_frames * period_s, (lead_frames + 1) * period_s
    return np.unique(np.concatenate([times + lo, [t[-1] + hi]]))


def nominal(pf: Playfield) -> Playfield:
    """The playfield with the nominal coil: no per-shot strength spread (the oracle's forks)."""
    return pf.model_copy(update={"coil": pf.coil.model_copy(update={"strength_sigma": 0.0})})


def judge_shot(
    records, flip_time: float, delay_s: float, pf: Playfield, judging: JudgingSettings,
    target: str, events: Iterable = (),
) -> dict:  # fmt: skip
    """The judged columns of one aimed shot (fired, flip, error, hit, sim hit, outlier,
    flags) from its frame records; ``events``: the simulator's, for ``sim_hit``."""
    fired = math.isfinite(flip_time)
    error_m, flag = math.nan, NO_FIRE
    if fired:
        error_m, flag = launch_error(records, flip_time, pf.targets[target].center, pf, judging)
    error_in = error_m / INCH
    return {
        "target": target,
        "fired": fired,
        "flip_time": flip_time,
        "delay_s": delay_s,
        "error_in": error_in,
        "hit": bool(abs(error_in) <= judging.tolerance(target)),
        "sim_hit": fired and sim_hit(events, target, flip_time),
        "outlier": bool(abs(error_in) > OUTLIER_IN),
        "flags": flag,
    }


# --- summaries ------------------------------------------------------------------------------
def _rate(rows: list[dict], key: str = "hit") -> float | None:
    return float(np.mean([r[key] for r in rows])) if rows else None


def hit_rates(rows: list[dict], by: str = "model") -> dict:
    """hit_rate[by-value][start][target] over ``rows``."""
    groups: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        groups[r[by]][r["start"]][r["target"]].append(r)
    return {
        k: {s: {t: _rate(v) for t, v in sorted(ts.items())} for s, ts in sorted(ss.items())}
        for k, ss in sorted(groups.items())
    }


def percentiles(a: np.ndarray) -> dict:
    """p50 / p90 / p99 / max of latencies (us); None for an empty set."""
    if a.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    p50, p90, p99 = np.percentile(a, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(a.max())}


def trial_counts(rows: list[dict]) -> dict:
    """Per trial: shots, fired, judged (with an error), hits, sim hits, outliers, flags."""
    out = {}
    for trial in dict.fromkeys(r["trial"] for r in rows):
        mine = [r for r in rows if r["trial"] == trial]
        flags: dict[str, int] = defaultdict(int)
        for r in mine:
            if r["flags"]:
                flags[r["flags"]] += 1
        out[trial] = {
            "shots": len(mine),
            "fired": sum(r["fired"] for r in mine),
            "judged": sum(math.isfinite(r["error_in"]) for r in mine),
            "hits": sum(r["hit"] for r in mine),
            "sim_hits": sum(r["sim_hit"] for r in mine),
            "outliers": sum(r["outlier"] for r in mine),
            "flags": dict(sorted(flags.items())),
            "hit_rate": _rate(mine),
            "sim_hit_rate": _rate(mine, "sim_hit"),
        }
    return out


def summarise(rows: list[dict], latencies: np.ndarray) -> dict:
    """The stage's metrics: hit_rate[model][start][target] of the ``models`` trial (the oracle
    beside them), mean |error| per model and start, per-trial breakdowns, counts per trial
    and decision latency percentiles."""
    by_trial = defaultdict(list)
    for r in rows:
        by_trial[r["trial"]].append(r)
    hit_rate = hit_rates(by_trial["models"]) if by_trial["models"] else {}
    if by_trial["oracle"]:
        hit_rate.update(hit_rates(by_trial["oracle"]))
    judged = by_trial["models"] + by_trial["oracle"]
    sizes = defaultdict(list)
    for r in by_trial["train_size"]:
        sizes[str(r["train_size"])].append(r)
    return {
        "hit_rate": hit_rate,
        "sim_hit_rate": {
            k: _rate([r for r in judged if r["model"] == k], "sim_hit") for k in hit_rate
        },
        # Beside the hit rate, which saturates at 100%: how close each model aims.
        "mean_abs_error_in": {
            k: {
                s: _mean_abs([r for r in judged if r["model"] == k and r["start"] == s])
                for s in hit_rate[k]
            }
            for k in hit_rate
        },
        "sac_vs_asac": {
            "hit_rate": hit_rates(by_trial["sac_vs_asac"], by="controller"),
            "mean_abs_error_in": {
                c: _mean_abs([r for r in by_trial["sac_vs_asac"] if r["controller"] == c])
                for c in ("sac", "asac")
            },
        },
        "train_size": {
            n: {"hit_rate": _rate(v), "by_cell": hit_rates(v)["mlp"] if v else {}}
            for n, v in sorted(sizes.items(), key=lambda kv: int(kv[0]))
        },
        "counts": trial_counts(rows),
        "decision_latency_us": percentiles(latencies),
    }


def _mean_abs(rows: list[dict]) -> float | None:
    e = [abs(r["error_in"]) for r in rows if math.isfinite(r["error_in"])]
    return float(np.mean(e)) if e else None
