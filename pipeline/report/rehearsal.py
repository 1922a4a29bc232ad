"""The dress rehearsal's section (``make rehearsal``, :mod:`rig.rehearsal`): the real-machine
workflow through the rig CLI, with the rendered camera and the firmware in simavr standing
in for the machine. It reads the rehearsal's figures (``reports/rehearsal.json``, kept in
git: a full run takes tens of minutes) and shows them beside the thesis' real machine."""

from __future__ import annotations

from pathlib import Path

from pipeline.io import read_json
from pipeline.report.html import Section

FIGURES = Path("reports/rehearsal.json")
# Thesis chapter 5, the real machine with its NN: lowest hit rate per start condition.
THESIS = {"cradled": 0.98, "ramp_middle": 0.96}
GOAL = 0.95


def rehearsal_section(root: Path) -> Section | None:
    """The section, or None when the rehearsal has not been run."""
    path = root / FIGURES
    if not path.is_file():
        return None
    f = read_json(path, "rehearsal report")
    s = Section("Dress rehearsal: the real-machine workflow through the rig CLI")
    s.text(
        "Everything a person with a real machine runs, and nothing else: `rig calibrate "
        "--capture`, `rig background`, `rig map`, `rig collect --record` "
        f"({f['train_shots_per_start']} + {f['validation_shots_per_start']} shots per start), "
        "`dvc repro` on those recordings (collect.source: sessions), then `rig control "
        f"--record` with the trained MLP bundle ({f['control_shots_per_cell']} shots per target "
        "and start), judged by the evaluate stage (evaluate.sessions). The machine is the "
        f"simulator seen through the rendered overhead camera at {f['size']} (pixels, through "
        f"the tracker) with the firmware in simavr as the actuator ({f['actuator']}). Run "
        f"{f['date']} at commit {f['commit']}; `make rehearsal` runs it again."
    )
    starts = sorted({s_ for row in f["hit_rate"].values() for s_ in row})
    rows = []
    for t, row in sorted(f["hit_rate"].items()):
        rows.append([t, *(f"{row[s_]['hits']}/{row[s_]['shots']}" for s_ in starts)])
    rows.append(
        ["thesis (lowest)", *(f">= {THESIS[s_]:.0%}" if s_ in THESIS else "" for s_ in starts)]
    )
    s.table(["target", *starts], rows, caption=f"Hits per target and start (goal >= {GOAL:.0%})")
    det = f["detection"]
    rows = [[k, "n/a" if v is None else f"{v:.2%}"] for k, v in det.items()]
    if f.get("detection_overall") is not None:
        n = f["frames_with_ball_in_view"]
        rows.append([f"all sessions ({n} frames)", f"{f['detection_overall']:.2%}"])
    s.table(
        ["session", "ball found (frames with a ball in view)"],
        rows,
        caption="The tracker's detection share per recorded session (goal >= 99%)",
    )
    s.table(
        ["step", "wall time (s)"],
        [[k, f"{v:.0f}"] for k, v in f["wall_s"].items()],
        caption=f"Wall time on {f['machine']['cpus']} CPUs",
    )
    return s
