"""The F, N, P and W rows of the bad-input battery (issue 27; section C of
``../shared/reviews/2026-12-25-newcomer-and-reliability.md``): odd flag combinations, huge
sizes and negative seeds (F), NaN, huge and duplicate params (N), impossible playfields (P)
and outputs that cannot be written (W).

Every case runs as a user types it, a child process of ``rig ...`` or ``python -m
stages.NAME ...`` in its own empty folder, and must:

- exit non-zero;
- print exactly one line on stderr that names the flag, key or file and what to do (its
  ``says``), and no traceback;
- write nothing: the folder is the same, file for file, before and after.

Read-only folders are made immutable with ``chattr +i`` (a root user writes through
``chmod``); where the file system has no such attribute and the tests run as root, those
cases are skipped. The last tests are the positive controls: inputs at the limits and the
shipped playfields are accepted, so each refusal above is its input's.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params.yaml"
DEFAULT_PLAYFIELD = ROOT / "playfields" / "default.yaml"
PHOTOS = ROOT / "tests" / "data" / "charuco-opencv-tutorial"
TIMEOUT_S = 60.0
READ_ONLY = "read-only folder"  # a files entry: an empty folder nothing can be written in
IMMUTABLE = "immutable file"  # a files entry: a file that cannot be replaced
FIFO = "fifo"  # a files entry: a named pipe


@dataclass(frozen=True)
class Case:
    """One bad input: ``program`` is ``rig`` or a stage's module; ``files`` are made in the
    case's folder first (text, READ_ONLY, IMMUTABLE, FIFO, or ``callable(path, shared)``)."""

    id: str
    argv: tuple[str, ...]
    says: tuple[str, ...]
    files: dict = field(default_factory=dict)
    program: str = "rig"


def _edited(base: Path, edit: Callable[[dict], object]) -> str:
    doc = yaml.safe_load(base.read_text())
    edit(doc)
    return yaml.safe_dump(doc, sort_keys=False)


def _set(doc: dict, dotted: str, value) -> None:
    *parents, last = dotted.split(".")
    for p in parents:
        doc = doc[p]
    doc[last] = value


def params(**sets) -> str:
    """The project's params.yaml with dotted keys (``loop__lead_frames``) set."""
    return _edited(PARAMS, lambda d: [_set(d, k.replace("__", "."), v) for k, v in sets.items()])


def playfield(edit: Callable[[dict], object]) -> str:
    """The default playfield, edited in place by ``edit``."""
    return _edited(DEFAULT_PLAYFIELD, edit)


def _bumper_at(d: dict, xy) -> None:
    d["bumpers"][0]["center"] = xy


def _wall_point_nan(d: dict) -> None:
    d["walls"][0]["points"][0] = [float("nan"), 0.1]


def _three_problems(d: dict) -> None:
    d["table"]["width"] = -1
    d["physics"]["dt"] = 0.5
    d["ball"]["mass"] = -3


def _copy_of(attr: str):
    def write(path: Path, shared) -> None:
        src = getattr(shared, attr)
        if src.is_dir():
            shutil.copytree(src, path)
        else:
            shutil.copy(src, path)

    return write


def _camera_model_640(path: Path, shared) -> None:
    from pipeline.camera.model import CameraModel

    K = [[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]
    CameraModel(640, 480, K, [0, 0, 0, 0, 0]).save(path)


_LOOP_RATE = next(line for line in PARAMS.read_text().splitlines() if "  camera_hz:" in line)
DUPLICATE_KEY = PARAMS.read_text().replace(f"{_LOOP_RATE}\n", f"{_LOOP_RATE}\n  camera_hz: 100\n")
_DUPLICATE_LINE = DUPLICATE_KEY.splitlines().index("  camera_hz: 100") + 1  # 1-based
ONE_SHOT = ("--train-shots", "1", "--validation-shots", "0", "--starts", "ramp_middle")
PLAY = ("play", "--headless", "--seconds", "2", "--seed", "1", "--playfield", "pf.yaml")
BG = ("background", "--render", "128x72", "--frames", "3")
OUTSIDE = ("is not inside the cabinet", "move it onto the playfield")


def cases() -> list[Case]:
    c: list[Case] = []

    def add(id, argv, says, files=None, program="rig"):
        c.append(Case(id, tuple(argv), tuple(says), files or {}, program))

    # F: negative seeds (numpy's SeedSequence takes none), sizes bounded before allocating,
    # flags the chosen path would ignore.
    add("F01-collect-seed-negative", ["collect", "--seed", "-1", *ONE_SHOT], ["--seed", ">= 0"])
    add("F02-control-seed-negative", ["control", "--seed", "-1"], ["--seed", ">= 0"])
    add("F03-play-seed-negative", ["play", "--headless", "--seed", "-1"], ["--seed", ">= 0"])
    add("F05-control-shots-10-million", ["control", "--shots", "10000000"], ["--shots", "10000"])
    add("F05-infer-shots-10-million", ["infer", "--shots", "10000000"], ["--shots", "10000"])
    add(
        "F06-collect-train-shots-1e9",
        ["collect", "--train-shots", "1000000000"],
        ["--train-shots", "at most 10000"],
    )
    add(
        "F06-collect-validation-shots-1e9",
        ["collect", "--validation-shots", "1000000000"],
        ["--validation-shots", "at most 10000"],
    )
    add(
        "F07-collect-render-huge",
        ["collect", "--render", "100000x100000", "--perception", "tracker"],
        ["--render", "4096x4096"],
    )
    add("F08-background-render-64x100000", ["background", "--render", "64x100000",
        "--out", "bg.npz"], ["--render", "4096x4096"])  # fmt: skip
    add(
        "F08-map-image-size-huge",
        ["map", "--corners", "0,0,1,0,1,1,0,1", "--size", "1x1", "--image-size", "64x40000",
         "--out", "m.yaml"],
        ["--image-size", "32766"],
    )  # fmt: skip
    add("F09-background-frames-1e9", [*BG[:3], "--frames", "1000000000", "--out", "bg.npz"],
        ["--frames", "at most 1000"])  # fmt: skip
    add(
        "F09-background-more-memory-than-any-machine",
        ["background", "--render", "4096x4096", "--frames", "1000", "--skip", "1000",
         "--out", "bg.npz"],
        ["GiB of memory", "fewer --frames"],
    )  # fmt: skip
    add(
        "F10-background-averaging-with-k-sigma",
        [*BG, "--kind", "averaging", "--k-sigma", "3", "--out", "bg.npz"],
        ["--k-sigma", "--kind averaging", "--threshold"],
    )
    add(
        "F11-background-gmm-with-threshold",
        [*BG, "--threshold", "20", "--out", "bg.npz"],
        ["--threshold", "--kind gmm", "--k-sigma"],
    )
    add(
        "F12-control-seconds-on-sim",
        ["control", "--seconds", "0.001", "--shots", "1"],
        ["--seconds", "--camera sim", "drop --seconds"],
    )
    add(
        "F12-collect-seconds-on-sim",
        ["collect", "--seconds", "5", *ONE_SHOT],
        ["--seconds", "--camera sim", "drop --seconds"],
    )
    add(
        "F16-map-sim-with-camera-model",
        ["map", "--camera", "sim", "--render", "512x285", "--camera-model", "cam.yaml",
         "--out", "m.yaml"],
        ["frame is 512x285 but the camera model is 640x480", "calibrate at the capture"],
        {"cam.yaml": _camera_model_640},
    )  # fmt: skip
    add(
        "F18-infer-sim-with-record",
        ["infer", "--camera", "sim", "--shots", "1", "--record", "rec"],
        ["--record", "--camera sim", "records nothing"],
    )
    add(
        "F-infer-starts-on-a-recording",
        ["infer", "--camera", "file:rec", "--controller", "sweep", "--starts", "cradled"],
        ["--starts", "--camera file:rec"],
    )
    add(
        "F-collect-render-on-a-live-camera",
        ["collect", "--camera", "opencv:0", "--render", "256x144", *ONE_SHOT],
        ["--render", "--camera opencv:0", "drop --render"],
    )
    add(
        "F-collect-image-every-without-record",
        ["collect", "--image-every", "1", *ONE_SHOT],
        ["--image-every", "--record DIR"],
    )
    add(
        "F-calibrate-render-without-capture",
        ["calibrate", "--images", str(PHOTOS), "--render", "512x285", "--out", "cam.yaml"],
        ["--render", "--capture"],
    )
    add(
        "F-control-position-with-mpc",
        ["control", "--position", "0.03", "--shots", "1"],
        ["--position", "--controller sweep"],
    )
    add(
        "R09-collect-render-with-truth-noise",
        ["collect", "--render", "256x144", *ONE_SHOT, "--record", "rec"],
        ["--render", "truth_noise", "--perception tracker"],
    )
    add(
        "R10-control-background-and-mapping-with-truth-noise",
        ["control", "--shots", "1", "--predictor", "b.npz", "--background", "bg.npz",
         "--mapping", "m.yaml"],
        ["--background --mapping", "truth_noise"],
        {"b.npz": _copy_of("bundle")},
    )  # fmt: skip

    # N: params that make the loop useless, a duplicate key, a FIFO.
    col = ["collect", *ONE_SHOT, "--params", "p.yaml"]
    add(
        "N08-loop-mpc-samples-1e9",
        col,
        ["loop.mpc.samples", "10000"],
        {"p.yaml": params(loop__mpc__samples=1_000_000_000)},
    )
    add(
        "N10-loop-lead-frames-1e6",
        col,
        ["loop.lead_frames", "255"],
        {"p.yaml": params(loop__lead_frames=1_000_000)},
    )
    add(
        "N13-params-duplicate-key",
        col,
        [
            "p.yaml",
            "'camera_hz' is given twice",
            f"lines {_DUPLICATE_LINE - 1} and {_DUPLICATE_LINE}",
            "keep one",
        ],
        {"p.yaml": DUPLICATE_KEY},
    )
    add(
        "N13-stage-params-duplicate-key",
        ["--params", "p.yaml"],
        ["p.yaml", "'camera_hz' is given twice"],
        {"p.yaml": DUPLICATE_KEY},
        program="stages.label",
    )
    add("N16-params-fifo", col, ["p.yaml", "a FIFO"], {"p.yaml": FIFO})
    add(
        "N16-stage-params-fifo",
        ["--params", "p.yaml"],
        ["p.yaml", "a FIFO"],
        {"p.yaml": FIFO},
        program="stages.label",
    )

    # P: well-formed playfields that describe no table.
    def pf_case(id, edit, says, argv=PLAY):
        add(id, argv, ["pf.yaml", *says], {"pf.yaml": playfield(edit)})

    pf_case("P01-target-outside", lambda d: _set(d, "targets.A.center", [5, 5]),
            ["targets.A.center", *OUTSIDE])  # fmt: skip
    pf_case(
        "P02-target-outside-infer-sweep",
        lambda d: _set(d, "targets.A.center", [5, 5]),
        ["targets.A.center", *OUTSIDE],
        ["infer", "--controller", "sweep", "--shots", "1", "--playfield", "pf.yaml"],
    )
    pf_case(
        "P03-drop-point-outside-collect",
        lambda d: _set(d, "ramps.left.drop_points.upper", [3.0, 2.999]),
        ["ramps.left.drop_points.upper", *OUTSIDE],
        ["collect", *ONE_SHOT, "--playfield", "pf.yaml"],
    )
    pf_case("P05-ball-mass-1e300", lambda d: _set(d, "ball.mass", 1e300), ["ball.mass", "1e+300"])
    pf_case("P05-ball-radius-1m", lambda d: _set(d, "ball.radius", 1.0), ["ball.radius", "0.05"])
    pf_case("P06-wall-point-nan", _wall_point_nan, ["walls.0.points", "finite"])
    pf_case("P07-drain-above-table", lambda d: _set(d, "drain.y", 5), ["drain.y", "flipper"])
    pf_case("P08-bumper-outside", lambda d: _bumper_at(d, [7, 7]), ["bumpers[0]", *OUTSIDE])
    pf_case(
        "P09-three-problems-at-once",
        _three_problems,
        ["3 problems", "table.width", "physics.dt", "ball.mass"],
    )
    pf_case("P10-plunger-outside", lambda d: _set(d, "plunger.ball_rest", [9, 9]),
            ["plunger.ball_rest", *OUTSIDE])  # fmt: skip
    pf_case("P12-target-width-10m", lambda d: _set(d, "targets.A.width", 10),
            ["targets.A's face", "width 10 m", *OUTSIDE])  # fmt: skip
    pf_case("P-start-outside", lambda d: _set(d, "starts.open_incline", [0.18, 9.0]),
            ["starts.open_incline", *OUTSIDE])  # fmt: skip
    add("P-duplicate-key", PLAY, ["pf.yaml", "'ball' is given twice"],
        {"pf.yaml": DEFAULT_PLAYFIELD.read_text() + "ball: {mass: 0.1}\n"})  # fmt: skip

    # W: outputs that cannot be written.
    ro = {"ro": READ_ONLY}
    add("W01-background-out-read-only", [*BG, "--out", "ro/bg.npz"],
        ["ro/bg.npz", "read-only"], ro)  # fmt: skip
    add(
        "W02-map-out-read-only",
        ["map", "--camera", "sim", "--render", "512x285", "--out", "ro/m.yaml"],
        ["ro/m.yaml", "read-only"],
        ro,
    )
    add(
        "W04-replay-out-read-only",
        ["replay", "rec", "--perception", "truth_noise", "--out", "ro/t.parquet"],
        ["ro/t.parquet", "read-only"],
        {**ro, "rec": _copy_of("recording")},
    )
    add(
        "W05-calibrate-out-read-only",
        ["calibrate", "--images", str(PHOTOS), "--out", "ro/cam.yaml"],
        ["ro/cam.yaml", "read-only"],
        ro,
    )
    add(
        "W06-calibrate-capture-into-read-only",
        ["calibrate", "--capture", "--camera", "sim", "--render", "512x285", "--views", "1",
         "--images", "ro/views", "--out", "cam.yaml"],
        ["ro/views", "read-only"],
        ro,
    )  # fmt: skip
    add(
        "W08-background-out-immutable-file",
        [*BG, "--out", "bg.npz"],
        ["cannot write bg.npz", "read-only"],
        {"bg.npz": IMMUTABLE},
    )
    add(
        "W09-background-out-under-a-file",
        [*BG, "--out", "f/bg.npz"],
        ["f/bg.npz", "f is a file"],
        {"f": "a file"},
    )
    return c


CASES = cases()


# -- what several cases copy in ----------------------------------------------------------------


class Shared:
    """A controller bundle and a one-shot recording, made once per worker when first asked."""

    def __init__(self, root: Path):
        self.root = root
        self._made: dict[str, Path] = {}

    def _get(self, name: str, make: Callable[[Path], None]) -> Path:
        if name not in self._made:
            make(self.root / name)
            self._made[name] = self.root / name
        return self._made[name]

    @property
    def bundle(self) -> Path:
        return self._get("b.npz", _make_bundle)

    @property
    def recording(self) -> Path:
        return self._get("rec", _make_recording)


def _make_bundle(path: Path) -> None:
    """A controller bundle of the project's loop profile: a linear polynomial on synthetic
    z_F (these cases need a valid bundle, not a good one)."""
    from pipeline.models.bundle import ControllerBundle, playfield_digest
    from pipeline.models.polynomial import PolynomialPredictor
    from pipeline.playfield import load_playfield
    from pipeline.profile import load_profile

    rng = np.random.default_rng(0)
    Z = np.column_stack(
        [rng.uniform(0, 0.08, 40), rng.uniform(-0.05, 0.02, 40), rng.uniform(-0.5, 0.5, (40, 2))]
    )
    Y = np.column_stack([np.zeros(40), 0.2 - Z[:, 0]])
    model = PolynomialPredictor(degree=1).fit(Z, Y)
    pf = load_playfield("default")
    bundle = ControllerBundle("poly", model, load_profile(PARAMS), "default", playfield_digest(pf))
    bundle.save(path)


def _make_recording(path: Path) -> None:
    """One simulated shot recorded by ``rig collect`` (truth-only frames)."""
    rc, _, err = run(("collect", *ONE_SHOT, "--params", str(PARAMS), "--record", str(path)),
                     path.parent)  # fmt: skip
    assert rc == 0, err


@pytest.fixture(scope="module")
def shared(tmp_path_factory) -> Shared:
    return Shared(tmp_path_factory.mktemp("shared"))


# -- running a case ------------------------------------------------------------------------------


def command(program: str) -> list[str]:
    """How a user starts ``program``: the ``rig`` console script beside this interpreter
    (``python -m rig.cli`` where it is not installed), or ``python -m stages.NAME``."""
    if program == "rig":
        script = Path(sys.executable).parent / "rig"
        return [str(script)] if script.is_file() else [sys.executable, "-m", "rig.cli"]
    return [sys.executable, "-m", program]


def run(argv, cwd: Path, program: str = "rig") -> tuple[int, str, str]:
    """``program ARGV`` as a child process in ``cwd``: (exit status, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy",
           "SDL_AUDIODRIVER": "dummy"}  # fmt: skip
    try:
        proc = subprocess.run([*command(program), *argv], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S)  # fmt: skip
    except subprocess.TimeoutExpired as e:  # still running: the input was accepted
        return 0, str(e.stdout or ""), f"still running after {TIMEOUT_S} s"
    return proc.returncode, proc.stdout, proc.stderr


def _chattr(path: Path, flag: str) -> bool:
    try:
        done = subprocess.run(["chattr", flag, str(path)], capture_output=True)
    except FileNotFoundError:
        return False
    return done.returncode == 0


def make_read_only(path: Path, locked: list[Path]) -> None:
    """Make ``path`` unwritable: immutable for a root user (whom ``chmod`` does not stop),
    mode 0555 for anyone else; skips where neither holds."""
    if os.geteuid() == 0:
        if not _chattr(path, "+i"):
            pytest.skip("chattr +i is not supported here, and root writes through chmod")
        locked.append(path)
    else:
        path.chmod(0o555)


def prepare(case: Case, ws: Path, shared: Shared, locked: list[Path]) -> None:
    (ws / "params.yaml").write_text(PARAMS.read_text())
    for rel, content in case.files.items():
        path = ws / rel
        if content == READ_ONLY:
            path.mkdir()
            make_read_only(path, locked)
        elif content == IMMUTABLE:
            if os.geteuid() != 0:
                pytest.skip("only an immutable file (chattr +i, as root) cannot be replaced")
            path.write_bytes(b"an earlier output")
            make_read_only(path, locked)
        elif content == FIFO:
            os.mkfifo(path)
        elif callable(content):
            content(path, shared)
        else:
            path.write_text(content)


def snapshot(ws: Path) -> dict:
    """Every path under ``ws`` with its size and modification time."""
    return {
        str(p.relative_to(ws)): (p.is_dir(), p.lstat().st_size, p.lstat().st_mtime_ns)
        for p in sorted(ws.rglob("*"))
    }


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CASES])
def test_refused_in_one_line_writing_nothing(case: Case, tmp_path, shared):
    locked: list[Path] = []
    try:
        prepare(case, tmp_path, shared, locked)
        before = snapshot(tmp_path)
        rc, out, err = run(case.argv, tmp_path, case.program)
        after = snapshot(tmp_path)
    finally:
        for path in locked:
            _chattr(path, "-i")
        for path in tmp_path.rglob("*"):
            if path.is_dir() and not os.access(path, os.W_OK):
                path.chmod(0o755)
    shown = f"\n--- stderr ---\n{err}\n--- stdout ---\n{out[-2000:]}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, shown
    assert rc != 0, f"accepted (exit 0){shown}"
    assert len(lines) == 1, f"{len(lines)} lines on stderr{shown}"
    missing = [s for s in case.says if s not in err]
    assert not missing, f"stderr does not say {missing}{shown}"
    assert after == before, f"the folder changed{shown}"


def test_the_battery_covers_its_rows():
    """Every F, N, P and W row of the review that this file answers is a case here."""
    rows = {c.id.split("-")[0] for c in CASES}
    wanted = {"F01", "F02", "F03", "F05", "F06", "F07", "F08", "F09", "F10", "F11", "F12",
              "F16", "F18", "R09", "R10", "N08", "N10", "N13", "N16", "P01", "P02", "P03",
              "P05", "P06", "P07", "P08", "P09", "P10", "P12", "W01", "W02", "W04", "W05",
              "W06", "W08"}  # fmt: skip
    assert wanted <= rows, sorted(wanted - rows)
    assert len({c.id for c in CASES}) == len(CASES)


# -- positive controls: the limits themselves, and the shipped tables, are accepted -------------


def test_inputs_at_the_limits_parse():
    """The largest counts and sizes the bounds allow, and a 2^100 seed, are accepted by the
    parser (running them would take hours: parsing is what the bounds decide)."""
    from rig.cli import build_parser
    from rig.commands.common import MAX_BACKGROUND_FRAMES, MAX_RENDER_SIDE, MAX_SHOTS

    p = build_parser()
    a = p.parse_args(["control", "--shots", str(MAX_SHOTS), "--seed", str(2**100)])
    assert a.shots == MAX_SHOTS and a.seed == 2**100
    a = p.parse_args(["collect", "--train-shots", str(MAX_SHOTS), "--validation-shots", "0"])
    assert a.train_shots == MAX_SHOTS and a.validation_shots == 0
    size = f"{MAX_RENDER_SIDE}x{MAX_RENDER_SIDE}"
    a = p.parse_args(["background", "--render", size, "--frames", str(MAX_BACKGROUND_FRAMES),
                      "--out", "bg.npz"])  # fmt: skip
    assert a.render == (MAX_RENDER_SIDE, MAX_RENDER_SIDE)
    assert p.parse_args(["play", "--seed", "0"]).seed == 0


def test_a_huge_seed_plays(tmp_path):
    """F04's control: a 2^100 seed is a seed (the bound is on the sign, not the size)."""
    rc, out, err = run(("play", "--headless", "--seconds", "0.5", "--seed", str(2**100)), tmp_path)
    assert rc == 0 and "Traceback" not in err, err


def test_the_lead_bound_is_the_firmwares():
    """loop.lead_frames may name no frame farther ahead than a FIRE can (config.h)."""
    from pipeline.profile import LoopProfile
    from rig.limits import FIRMWARE

    bounds = LoopProfile.model_fields["lead_frames"].metadata
    assert any(getattr(b, "le", None) == FIRMWARE.max_frames_ahead for b in bounds), bounds


def test_shipped_playfields_pass_the_cabinet_checks():
    from pipeline.playfield import available_playfields, load_playfield

    for name in available_playfields():
        assert load_playfield(name).name == name


def test_a_playfield_on_the_cabinets_edge_loads(tmp_path):
    """The checks refuse what lies outside, not what touches the edge: a bumper whose rim
    meets the right wall, the drain just above the cabinet's bottom."""
    from pipeline.playfield import load_playfield

    doc = yaml.safe_load(DEFAULT_PLAYFIELD.read_text())
    r = doc["bumpers"][0]["radius"]
    doc["bumpers"][0]["center"] = [doc["table"]["x_max"] - r, doc["bumpers"][0]["center"][1]]
    doc["drain"]["y"] = doc["table"]["y_min"] + 0.001
    path = tmp_path / "edge.yaml"
    path.write_text(yaml.safe_dump(doc))
    pf = load_playfield(path)
    assert pf.bumpers[0].center[0] == pytest.approx(doc["table"]["x_max"] - r)


def test_yaml_merge_keys_are_no_duplicates():
    """A ``<<: *anchor`` merge whose keys the mapping overrides is YAML, not a duplicate."""
    from pipeline.params import DuplicateKeyError, load_yaml

    assert load_yaml("a: &r {b: 1, c: 2}\nd:\n  <<: *r\n  b: 3\n")["d"] == {"b": 3, "c": 2}
    with pytest.raises(DuplicateKeyError, match="'b' is given twice, at line 1"):
        load_yaml("a: {b: 1, b: 2}\n")


def test_a_refused_write_names_the_output_and_leaves_nothing(tmp_path):
    """pipeline.io.atomic_write: a folder where the output's folder should be is refused
    naming the output (not its temporary file), and nothing is left beside it."""
    from pipeline.io import WriteError, write_json

    (tmp_path / "f").write_text("a file")
    with pytest.raises(WriteError, match=r"cannot write .*f/out.json: .*a file, not a folder"):
        write_json(tmp_path / "f" / "out.json", {"a": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]
