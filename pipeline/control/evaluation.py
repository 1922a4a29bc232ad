"""Closed-loop evaluation of the shot-aiming controllers (thesis 5.5), through the rig loop.

Every shot is one rolling shot of :func:`rig.loop.run_sim_shot`: the simulated camera,
the perception path, the ball's Kalman filter, the controller and the simulated actuator,
exactly as collection and the hardware run them. A shot is judged as the thesis judged it:

- error = signed perpendicular distance (eq 5.9) of the *actual* launch line from the target
  centre, in inches; the actual line is the Deming fit of the tracked launch phase (the same
  segmentation and fit as the ``label`` stage: :mod:`pipeline.shots.launch`, ``deming``);
- hit = |error| <= 0.95 in for targets A and B (0.8 in wide stand targets), <= 1.1 in for
  C and D (ramp entrances);
- sim_hit = the simulator's own record: a ``target_hit`` event of that target after the flip;
- |error| > 7 in: kept and counted as an outlier (the thesis retook 9 such shots of 720).

The oracle (:mod:`pipeline.control.oracle`) plans each shot on forks of it, each run
through the same loop with truth perception, no actuator jitter and the nominal coil, then
shoots with the same noise as every other controller. Its coarse forks step along the
ball's path (:func:`flip_grid`), not in time: a cradled ball creeps for most of its window.

Perception is the collect stage's (one param, ``collect.perception``): ``truth_noise``, or
``tracker``, the full path of the synthetic overhead camera and the ball tracker on the
background stage's model, built once per worker process and reseeded per shot. The oracle's
forks always plan on truth (they are its model of the world); its final shot goes through
the same perception as every other.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from pipeline.control.engine import aim_error
from pipeline.control.mpc import MPCController, in_polygon
from pipeline.control.oracle import FixedTimeController, OracleController
from pipeline.estimation.kalman import KalmanParams
from pipeline.playfield import Playfield, load_playfield
from pipeline.shots.deming import launch_line
from pipeline.shots.launch import LaunchParams, launch_segment
from pipeline.sim import events as ev

INCH = 0.0254  # m
# Hit tolerances of thesis 5.5.3 (inches): stand targets A, B; ramp entrances C, D.
TOLERANCE_IN = {"A": 0.95, "B": 0.95, "C": 1.1, "D": 1.1}
OUTLIER_IN = 7.0  # the thesis retook shots with errors beyond +-7 in
CONTROLLERS = ("sac", "asac", "oracle")
TRIALS = ("sac_vs_asac", "models", "oracle", "train_size")
# rig.loop's default (run_sim_shot uses it): a decision fires on the next edge plus a delay.
LEAD_FRAMES = 1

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


@dataclass(frozen=True)
class ShotConfig:
    """What every shot of an evaluation shares (the rig, the scenario, the judging)."""

    playfield: str = "default"
    perception: str = "truth_noise"  # rig.perception.PERCEPTIONS
    # perception tracker: the machine (stages._machine.tracker_machine, JSON of
    # rig.perception.build_tracker_path's keyword arguments); "" for truth_noise
    machine: str = ""
    sigma_m: float = 0.0005  # collect.noise_sigma_m (rig.perception.DEFAULT_SIGMA_M)
    camera_hz: float = 118.0
    jitter_s: float = 0.5e-6
    hold_s: float = 0.3
    after_flip_s: float = 0.4
    timeout_s: float = 4.0
    solver: str = "sampling"
    n: int = 20
    launch: LaunchParams = LaunchParams()
    delta: float = 1.0  # Deming: var(x errors) / var(y errors), as the label stage
    # The loop's ball filter: the label stage's, so that the controller sees the states the
    # predictors learned from (z_F of the labels comes from the same filter).
    kalman: KalmanParams = KalmanParams()
    oracle_step_m: float = 0.003  # ball travel between the oracle's coarse forks


@dataclass(frozen=True)
class ShotTask:
    """One evaluation shot: everything a worker process needs."""

    trial: str
    model: str  # predictor name (or "oracle")
    controller: str  # sac | asac | oracle
    target: str
    start: str
    index: int
    seed: int
    predictor: str | None  # path of the saved predictor (None for the oracle)
    train_size: int
    cfg: ShotConfig


def shot_seed(seed: int, trial: str, target: str, start: str, index: int) -> int:
    """Seed of one shot: the same ball for every model and controller of a trial (paired
    comparisons), independent of the worker count (crc32: str hashes are salted)."""
    names = (trial, target, start)
    ss = np.random.SeedSequence([seed, *(zlib.crc32(s.encode()) for s in names), index])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def tolerance_in(target: str) -> float:
    """The hit tolerance of ``target`` in inches (thesis 5.5.3)."""
    try:
        return TOLERANCE_IN[target]
    except KeyError:
        known = sorted(TOLERANCE_IN)
        raise ValueError(
            f"target '{target}' has no hit tolerance; the thesis' are {known}"
        ) from None


def launch_error(
    records, flip_time: float, target_xy, pf: Playfield, launch: LaunchParams, delta: float
) -> tuple[float, str]:
    """e_d (m) of the actual launch line of a shot's tracked frames, and a flag ("" = ok)."""
    t = np.array([r.t for r in records], float)
    x = np.array([r.x if r.found else math.nan for r in records], float)
    y = np.array([r.y if r.found else math.nan for r in records], float)
    seg = launch_segment(t, x, y, flip_time, pf.flippers["left"], pf.ball.radius, launch)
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


def flip_grid(records, pf: Playfield, period_s: float, step_m: float = 0.003) -> np.ndarray:
    """Candidate flip times for the oracle's coarse scan: one per ``step_m`` of ball travel
    through the control region (a cradled ball creeps, then rolls: equal steps in time would
    waste most forks on the creep), shifted by the one to two frame periods between a
    decision in the region and its flip (lead 1). Empty when the ball never rolls through."""
    t, x, y = control_window(records, pf)
    if t.size < 2:
        return np.empty(0)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    marks = np.arange(0.0, s[-1], step_m)
    times = np.interp(marks, s, t) if s[-1] > 0 else t[:1]
    lo, hi = LEAD_FRAMES * period_s, (LEAD_FRAMES + 1) * period_s
    return np.unique(np.concatenate([times + lo, [t[-1] + hi]]))


def nominal(pf: Playfield) -> Playfield:
    """The playfield with the nominal coil: no per-shot strength spread (the oracle's forks)."""
    return pf.model_copy(update={"coil": pf.coil.model_copy(update={"strength_sigma": 0.0})})


@functools.lru_cache(maxsize=8)
def _playfield(name: str) -> Playfield:
    return load_playfield(name)


@functools.lru_cache(maxsize=16)
def _predictor(path: str):
    from pipeline.models import load_predictor

    return load_predictor(path)


# A fork only needs the launch phase after its flip (~0.1 s), not the whole shot's tail.
FORK_AFTER_FLIP_S = 0.2


def _run(pf, start: str, controller, seed: int, cfg: ShotConfig, truth: bool = False):
    from pipeline.shots.scenario import ScenarioParams
    from rig.loop import run_sim_shot
    from rig.perception import PERCEPTIONS, reseed_renderer, shared_tracker_path

    if cfg.perception not in PERCEPTIONS:
        raise ValueError(
            f"evaluate: perception {cfg.perception!r} unknown; allowed: {list(PERCEPTIONS)}"
        )
    renderer = perception = None
    if cfg.perception == "tracker" and not truth:
        if not cfg.machine:
            raise ValueError("evaluate: perception 'tracker' needs ShotConfig.machine")
        renderer, perception = shared_tracker_path(cfg.playfield, cfg.camera_hz, cfg.machine)
        reseed_renderer(renderer, seed)
    after = min(cfg.after_flip_s, FORK_AFTER_FLIP_S) if truth else cfg.after_flip_s
    scenario = ScenarioParams(after_flip_s=after, timeout_s=cfg.timeout_s)
    return run_sim_shot(
        pf,
        start,
        controller,
        seed,
        sigma_m=0.0 if truth else cfg.sigma_m,
        camera_hz=cfg.camera_hz,
        jitter_s=0.0 if truth else cfg.jitter_s,
        scenario=scenario,
        kalman=cfg.kalman,
        perception=perception,
        renderer=renderer,
    )


def plan_oracle(oracle: OracleController, task: ShotTask, pf: Playfield) -> float | None:
    """Plan the oracle's flip time for ``task``'s shot on forks of it (see module doc)."""
    cfg, base = task.cfg, nominal(pf)
    target = pf.targets[task.target].center
    dry = _run(base, task.start, None, task.seed, cfg, truth=True)
    grid = flip_grid(dry.records, pf, dry.period_s, cfg.oracle_step_m)
    if grid.size < 2:
        return None

    def outcome(t_flip: float) -> float:
        ctl = FixedTimeController(t_flip, hold_s=cfg.hold_s, lead_frames=LEAD_FRAMES)
        fork = _run(base, task.start, ctl, task.seed, cfg, truth=True)
        if fork.fire is None:
            return math.nan
        e, _ = launch_error(fork.records, fork.fire.t_s, target, pf, cfg.launch, cfg.delta)
        return e

    return oracle.plan(outcome, grid)


def make_controller(task: ShotTask, pf: Playfield):
    """The controller of ``task``: an MPC with the task's predictor, or the oracle."""
    cfg = task.cfg
    if task.controller == "oracle":
        oracle = OracleController(hold_s=cfg.hold_s, lead_frames=LEAD_FRAMES)
        plan_oracle(oracle, task, pf)
        return oracle
    if task.controller not in ("sac", "asac"):
        raise ValueError(f"controller '{task.controller}' unknown; use one of {CONTROLLERS}")
    if task.predictor is None:
        raise ValueError(f"the {task.controller} controller needs a predictor path")
    # Lockstep: wall time must not change a simulated result, so the deadline is recorded
    # (latency) but not enforced, as rig.loop does in its lockstep runner.
    return MPCController(
        _predictor(task.predictor),
        task.target,
        pf,
        mode=task.controller,
        solver=cfg.solver,
        n=cfg.n,
        hold_s=cfg.hold_s,
        lead_frames=LEAD_FRAMES,
        enforce_deadline=False,
    )


def run_shot(task: ShotTask) -> dict:
    """Run and judge one evaluation shot; its row of :data:`SHOTS_SCHEMA` and the latencies
    (us) of every decision the controller computed."""
    cfg = task.cfg
    pf = _playfield(cfg.playfield)
    ctl = make_controller(task, pf)
    shot = _run(pf, task.start, ctl, task.seed, cfg)
    target = pf.targets[task.target].center
    fire = shot.fire
    error_m, flag = math.nan, NO_FIRE
    if fire is not None:
        error_m, flag = launch_error(shot.records, fire.t_s, target, pf, cfg.launch, cfg.delta)
    error_in = error_m / INCH
    log = getattr(ctl, "log", [])
    fired_lat = [e.latency_us for e in log if e.fire]
    row = {
        "trial": task.trial,
        "model": task.model,
        "controller": task.controller,
        "target": task.target,
        "start": task.start,
        "train_size": task.train_size,
        "index": task.index,
        "seed": task.seed,
        "fired": fire is not None,
        "flip_time": fire.t_s if fire is not None else math.nan,
        "delay_s": fire.delay_s if fire is not None else math.nan,
        "error_in": error_in,
        "hit": bool(abs(error_in) <= tolerance_in(task.target)),
        "sim_hit": fire is not None and sim_hit(shot.events, task.target, fire.t_s),
        "outlier": bool(abs(error_in) > OUTLIER_IN),
        "decision_latency_us": fired_lat[0] if fired_lat else math.nan,
        "flags": flag,
    }
    return {"row": row, "latency_us": np.array([e.latency_us for e in log], np.float32)}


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
