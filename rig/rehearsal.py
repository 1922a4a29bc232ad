"""The dress rehearsal: the real-machine workflow of the README, run through the rig CLI only,
with the simulator standing in for the machine.

The machine is the rendered overhead camera (pixels, never the simulator's truth: the
loop profile's perception is the tracker) and the real firmware in simavr as the actuator.
In a fresh workspace (a copy of this checkout under ``build/rehearsal/``), as a person with a
real machine would:

1. ``rig calibrate --capture``: ChArUco views from the camera, the camera model;
2. ``rig background``: the empty table, the background model;
3. ``rig map``: the pixel -> playfield mapping from the playfield's fiducials;
4. ``rig collect --record sessions/collect``: the collection plan (all four starts, the
   thesis' 120 + 80 shots per start by default), recorded;
5. ``dvc repro train`` with ``collect.source: sessions``: label, PCA, tuning, training on
   those recordings;
6. ``rig control --record sessions/control-T-S`` with the trained bundle at each target T
   from each start S;
7. ``dvc repro evaluate`` with ``evaluate.sessions``: the recorded control sessions judged.

Its figures (hit rate per target and start, the tracker's detection share, wall times)
go to a small JSON (``reports/rehearsal.json`` by default), which the report shows.
``python -m rig.rehearsal --help`` lists the sizes; ``make rehearsal`` runs it at full size.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

from pipeline.provenance import git_commit

ROOT = Path(__file__).resolve().parents[1]
TARGETS = ("A", "B", "C", "D")
STARTS = ("ramp_middle", "cradled")


class RehearsalError(RuntimeError):
    """A step of the rehearsal failed; the message names the command."""


def workspace(dest: Path) -> Path:
    """A fresh copy of this checkout's files (tracked and untracked, not ignored) at
    ``dest``, as its own git repository, so that ``dvc repro`` there touches nothing here."""
    files = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "-z"],
        capture_output=True, check=True,
    ).stdout.decode().split("\0")  # fmt: skip
    shutil.rmtree(dest, ignore_errors=True)
    # The compiled kernels too (built by the install, ignored by git): the same code, fast.
    files += [str(p.relative_to(ROOT)) for p in (ROOT / "pipeline").glob("*/*.so")]
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    git = ["git", "-C", str(dest), "-c", "user.name=rehearsal", "-c", "user.email=r@localhost"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "rehearsal workspace"], check=True)
    return dest


def set_params(ws: Path, sessions: list[str], control: list[str], preset: str = "none") -> None:
    """The workspace's params.yaml: the tracker measures the ball, the stages read the
    recorded sessions, the evaluate stage judges only the recorded control sessions; the
    rendered camera at ``preset`` (camera.preset: "realistic" draws the chrome mirror,
    exposure blur, sensor noise, compression, lamps and hands of pipeline/camera/realism.py)."""
    path = ws / "params.yaml"
    p = yaml.safe_load(path.read_text())
    if preset != "none":
        p.setdefault("camera", {})["preset"] = preset
    p["loop"]["perception"]["kind"] = "tracker"
    p["collect"]["source"] = "sessions"
    p["collect"]["sessions"] = sessions
    p["evaluate"]["sessions"] = control
    p["evaluate"]["shots"] = {k: 0 for k in p["evaluate"]["shots"]}
    path.write_text(yaml.safe_dump(p, sort_keys=False))


class Runner:
    """Runs the rehearsal's commands in the workspace, timing each and keeping its log."""

    def __init__(self, ws: Path, log):
        self.ws = ws
        self.log = log
        self.times: dict[str, float] = {}
        venv = Path(sys.executable).parent
        self.env = {
            **os.environ,
            "PATH": f"{venv}{os.pathsep}{os.environ.get('PATH', '')}",
            "DVC_NO_ANALYTICS": "1",
            "SDL_VIDEODRIVER": "dummy",
            "PYTHONUNBUFFERED": "1",
            # The workspace's code, for the rig commands and the stages alike.
            "PYTHONPATH": str(ws),
        }

    def __call__(self, step: str, *cmd: str) -> str:
        print(f"[rehearsal] {step}: {' '.join(cmd)}", flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(
            cmd, cwd=self.ws, env=self.env, capture_output=True, text=True, check=False
        )
        self.times[step] = self.times.get(step, 0.0) + time.perf_counter() - t0
        self.log.write(f"$ {' '.join(cmd)}\n{proc.stdout}{proc.stderr}\n")
        self.log.flush()
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise RehearsalError(f"{' '.join(cmd)} exited {proc.returncode}: {' | '.join(tail)}")
        for line in proc.stderr.splitlines():
            if line.startswith("WARNING"):
                print(f"[rehearsal]   {line}", flush=True)
        return proc.stdout


def rehearse(args) -> dict:
    """Run every step (see the module doc); returns the figures."""
    import pandas as pd

    commit = git_commit(ROOT)  # the code the workspace is copied from
    ws = workspace(Path(args.workspace).resolve())
    size = args.size
    targets, starts = args.targets.split(","), args.starts.split(",")
    controls = [f"sessions/control-{t}-{s}" for t in targets for s in starts]
    set_params(ws, ["sessions/collect"], controls, args.preset)
    sim = ["--camera", "sim", "--render", size]
    t_all = time.perf_counter()
    with open(ws / "rehearsal.log", "w") as log:
        run = Runner(ws, log)
        run("calibrate", "rig", "calibrate", "--capture", *sim, "--images", "views",
            "--views", str(args.views), "--out", "camera.yaml")  # fmt: skip
        run("background", "rig", "background", *sim, "--out", "bg.npz")
        run("map", "rig", "map", *sim, "--camera-model", "camera.yaml", "--out", "mapping.yaml")
        machine = [*sim, "--actuator", args.actuator, "--background", "bg.npz",
                   "--mapping", "mapping.yaml"]  # fmt: skip
        plan = ["--train-shots", str(args.train_shots), "--validation-shots",
                str(args.validation_shots)]  # fmt: skip
        if args.collect_starts:
            plan += ["--starts", args.collect_starts]
        run("collect", "rig", "collect", *machine, *plan, "--record", "sessions/collect")
        run("train", "dvc", "repro", "train")
        for t in targets:
            for s in starts:
                aim = ["--target", t, "--starts", s, "--shots", str(args.control_shots)]
                run("control", "rig", "control", *machine, *aim,
                    "--record", f"sessions/control-{t}-{s}")  # fmt: skip
        run("evaluate", "dvc", "repro", "evaluate")
    wall = time.perf_counter() - t_all
    shots = pd.read_parquet(ws / "datasets/evaluation/shots.parquet")
    shots = shots[shots.trial == "session"]
    cells = {
        t: {s: _cell(shots[(shots.target == t) & (shots.start == s)]) for s in starts}
        for t in targets
    }
    detection, in_view, found = {}, 0, 0
    for folder in ["sessions/collect", *controls]:
        info = json.loads((ws / folder / "session.json").read_text())
        detection[folder] = info.get("detection")
        in_view += info.get("ball_in_view", 0)
        found += info.get("ball_found", 0)
    collect = json.loads((ws / "reports/metrics/collect.json").read_text())
    label = json.loads((ws / "reports/metrics/label.json").read_text())
    rates = [c["hit_rate"] for row in cells.values() for c in row.values()]
    return {
        "size": size,
        "camera_preset": args.preset,
        "actuator": args.actuator,
        "train_shots_per_start": args.train_shots,
        "validation_shots_per_start": args.validation_shots,
        "control_shots_per_cell": args.control_shots,
        "collected": collect["shots"],
        "labelled": label["labelled"],
        "hit_rate": cells,
        "lowest_hit_rate": min(rates),
        "detection": detection,
        "lowest_detection": min(v for v in detection.values() if v is not None),
        # Over every frame of every session with a ball in view (the goal: >= 99%).
        "detection_overall": found / in_view if in_view else None,
        "frames_with_ball_in_view": in_view,
        "wall_s": {**run.times, "total": wall},
        "commit": commit,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%d"),
    }


def _cell(rows) -> dict:
    return {
        "shots": int(len(rows)),
        "hits": int(rows.hit.sum()),
        "hit_rate": float(rows.hit.mean()) if len(rows) else 0.0,
        "mean_abs_error_in": float(rows.error_in.abs().mean()) if len(rows) else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m rig.rehearsal", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--size", default="1024x570", help="rendered frame size (default: %(default)s)")
    ap.add_argument("--train-shots", type=int, default=120, help="per start (default: 120)")
    ap.add_argument("--validation-shots", type=int, default=80, help="per start (default: 80)")
    ap.add_argument("--control-shots", type=int, default=30, help="per cell (default: 30)")
    ap.add_argument("--targets", default=",".join(TARGETS))
    ap.add_argument("--starts", default=",".join(STARTS), help="control: the starts aimed from")
    ap.add_argument(
        "--collect-starts", default=None, help="collect: these starts only (default: all four)"
    )
    ap.add_argument("--views", type=int, default=12, help="ChArUco views to capture")
    ap.add_argument(
        "--preset", choices=("none", "realistic"), default="none",
        help="the rendered camera's camera.preset (default: %(default)s: params.yaml's camera)",
    )  # fmt: skip
    ap.add_argument("--actuator", default="simavr", help="simavr (default) or sim")
    ap.add_argument("--workspace", default=str(ROOT / "build/rehearsal"))
    ap.add_argument("--out", default=str(ROOT / "reports/rehearsal.json"))
    ap.add_argument(
        "--min-hit-rate", type=float, default=None,
        help="exit 1 when a target x start cell hits less often than this",
    )  # fmt: skip
    args = ap.parse_args(argv)
    try:
        figures = rehearse(args)
    except RehearsalError as e:
        print(f"rehearsal: {e} (log: {Path(args.workspace) / 'rehearsal.log'})", file=sys.stderr)
        return 1
    from pipeline.io import write_json

    write_json(Path(args.out), figures)
    for t, row in figures["hit_rate"].items():
        for s, c in row.items():
            print(f"rehearsal: target {t} from {s}: {c['hits']}/{c['shots']} hits")
    print(
        f"rehearsal: lowest hit rate {figures['lowest_hit_rate']:.1%}, ball found in "
        f"{figures['detection_overall']:.2%} of {figures['frames_with_ball_in_view']} frames with "
        f"a ball in view (lowest session {figures['lowest_detection']:.2%}), "
        f"{figures['wall_s']['total']:.0f} s -> {args.out}"
    )
    if args.min_hit_rate is not None and figures["lowest_hit_rate"] < args.min_hit_rate:
        print(f"rehearsal: a cell hit less than {args.min_hit_rate:.0%}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
