"""The same bytes from the same commit (issue 27): the environment is the lock's, and what
changes from run to run (commit, dirty flag, dates) lies beside the hashed outputs, never
inside them."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import tomllib
from datetime import datetime
from importlib import metadata
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from packaging.requirements import Requirement

from pipeline.provenance import (
    git_state,
    installed_versions,
    lock_mismatches,
    normalise,
    provenance_path,
    read_lock,
    stale_outputs,
)
from pipeline.rl.findings import band
from stages import _rl_stage, simulate

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
#: The local CPU build of torch that the lock pins (../shared/NOTES.md "Installing").
TORCH_WHEELS = Path("/opt/wheels")


# -- the lock ------------------------------------------------------------------------------


def test_every_locked_package_is_installed_at_its_locked_version():
    off = lock_mismatches(read_lock(LOCK), installed_versions())
    assert not off, f"{len(off)} package(s) differ from requirements.lock: {off[:10]}"


def _closure() -> dict[str, list[Requirement]]:
    """Every distribution the project needs (its dependencies, the test extra and its build
    requirements), by normalised name, with each requirement that reached it; markers are
    evaluated for this interpreter and the extras asked for."""
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text())
    roots = [*doc["project"]["dependencies"], *doc["project"]["optional-dependencies"]["test"],
             *doc["build-system"]["requires"]]  # fmt: skip
    todo = [(Requirement(r), "") for r in roots]
    reached: dict[str, list[Requirement]] = {}
    expanded: set[tuple[str, frozenset]] = set()
    while todo:
        req, extra = todo.pop()
        if req.marker and not req.marker.evaluate({"extra": extra}):
            continue
        name = normalise(req.name)
        reached.setdefault(name, []).append(req)
        key = (name, frozenset(req.extras))
        if key in expanded:
            continue
        expanded.add(key)
        for text in metadata.requires(name) or []:
            for e in req.extras or {""}:
                todo.append((Requirement(text), e))
    return reached


def test_the_lock_is_the_whole_closure_of_pyprojects_ranges():
    lock = read_lock(LOCK)
    need = _closure()
    assert sorted(set(need) - set(lock)) == [], "needed but not locked: run make lock"
    assert sorted(set(lock) - set(need)) == [], "locked but not needed: run make lock"
    outside = [f"{n} {lock[n]} vs {r.specifier}" for n, reqs in need.items() for r in reqs
               if not r.specifier.contains(lock[n], prereleases=True)]  # fmt: skip
    assert outside == [], "locked versions outside the ranges that ask for them"


def test_every_locked_release_is_pinned_by_sha256_and_torch_is_the_local_cpu_build():
    text = LOCK.read_text()
    hashed = dict(
        (normalise(name), re.findall(r"--hash=sha256:([0-9a-f]{64})", hashes))
        for name, hashes in re.findall(
            r"^([A-Za-z0-9][\w.-]*)==\S+((?:[ \t]*\\\n[ \t]*--hash=sha256:[0-9a-f]{64})+)",
            text,
            re.M,
        )
    )
    assert set(hashed) == set(read_lock(LOCK)), "entries without a sha256"
    # The lock's torch is the CPU build whose file lies on this disk: any other torch
    # would be a CUDA build of several GB.
    assert read_lock(LOCK)["torch"].endswith("+cpu")
    wheels = sorted(TORCH_WHEELS.glob(f"torch-{read_lock(LOCK)['torch']}-*.whl"))
    if not wheels:
        pytest.skip(f"no local torch wheel in {TORCH_WHEELS} to check the lock's hash against")
    digest = hashlib.sha256()
    with wheels[0].open("rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    assert hashed["torch"] == [digest.hexdigest()]


def test_read_lock_joins_continued_lines_and_refuses_a_range(tmp_path):
    good = tmp_path / "good.lock"
    good.write_text(
        "# header\nRuamel.Yaml==0.19.1 \\\n    --hash=sha256:" + "a" * 64 + "\n"
        "    # via dvc\ntorch==2.13.0+cpu \\\n    --hash=sha256:" + "b" * 64 + " \\\n"
        "    --hash=sha256:" + "c" * 64 + "\n"
    )
    assert read_lock(good) == {"ruamel-yaml": "0.19.1", "torch": "2.13.0+cpu"}
    bad = tmp_path / "bad.lock"
    bad.write_text("numpy==2.4.6\n# a comment\nscipy>=1.11 \\\n    --hash=sha256:" + "d" * 64)
    with pytest.raises(ValueError, match=r"bad\.lock:3: 'scipy>=1\.11' is not pinned") as e:
        read_lock(bad)
    assert "\n" not in str(e.value)


def test_lock_mismatches_name_the_missing_and_the_moved():
    lock = {"numpy": "2.4.6", "pyarrow": "27.0.0", "scipy": "1.17.0"}
    have = {"numpy": "2.4.6", "pyarrow": "26.0.0", "extra-one": "1.0"}
    assert lock_mismatches(lock, have) == [
        "pyarrow 26.0.0 (locked 27.0.0)", "scipy missing (locked 1.17.0)"]  # fmt: skip


# -- provenance beside the hashed outputs ---------------------------------------------------


def _git(repo: Path, *args: str) -> str:
    cmd = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args]
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip()


def test_the_dirty_flag_ignores_what_the_pipeline_itself_rewrites(tmp_path):
    repo = tmp_path / "repo"
    (repo / "reports/plots/s").mkdir(parents=True)
    (repo / "dvc.yaml").write_text(yaml.safe_dump(
        {"stages": {"s": {"cmd": "x", "outs": [{"reports/plots/s": {"cache": False}}],
                          "metrics": [{"m.json": {"cache": False}}]}}}))  # fmt: skip
    for name in ("code.py", "dvc.lock", "m.json", "reports/plots/s/a.csv"):
        (repo / name).write_text("1\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "c")
    for name in ("dvc.lock", "m.json", "reports/plots/s/a.csv"):
        (repo / name).write_text("2\n")
    (repo / "untracked.txt").write_text("new")
    state = git_state(repo)
    assert state == {"commit": _git(repo, "rev-parse", "HEAD"), "dirty": False, "dirty_files": []}
    (repo / "code.py").write_text("2\n")
    assert git_state(repo)["dirty_files"] == ["code.py"] and git_state(repo)["dirty"]
    assert git_state(tmp_path / "nowhere")["commit"] is None


def _head() -> str:
    cmd = ["git", "-C", str(ROOT), "rev-parse", "HEAD"]
    return subprocess.run(cmd, capture_output=True, text=True).stdout.strip()


def _simulate(params: Path, root: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "stages.simulate", "--params", str(params), "--root", str(root),
           "-j", "1", "--no-progress"]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_a_stage_records_provenance_beside_outputs_that_hold_none(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({
        "simulate": {"seed": 7, "playfields": ["default"], "games_per_playfield": 1,
                     "max_game_seconds": 3.0, "decision_hz": 50},
        "sim": {"dt": 0.001}}))  # fmt: skip
    before = _head()
    runs = [_simulate(params, tmp_path / name) for name in ("a", "b")]
    for proc in runs:
        assert proc.returncode == 0, proc.stderr[-2000:]
        # The environment is the lock's: no line about packages that differ.
        assert "differ from requirements.lock" not in proc.stderr
    a, b = (json.loads((tmp_path / n / provenance_path("simulate")).read_text()) for n in "ab")
    head = a["commit"]
    # (A commit made while the stages ran moves HEAD: either one is the code that ran.)
    assert {head, b["commit"]} <= {before, _head()} and isinstance(a["dirty"], bool)
    assert a["lock_mismatches"] == [] and a["python"] == sys.version.split()[0]
    assert datetime.fromisoformat(a["started"]) <= datetime.fromisoformat(a["finished"])
    outs = {simulate.EVENTS_PATH.as_posix(), simulate.DETAILS_PATH.as_posix()}
    assert set(a["outputs"]) == outs
    assert stale_outputs(a, tmp_path / "a") == []
    # Two runs of one commit: the same bytes, and the record of each describes the other's.
    for out in outs:
        assert (tmp_path / "a" / out).read_bytes() == (tmp_path / "b" / out).read_bytes()
        assert a["outputs"][out] == b["outputs"][out]
        text = (tmp_path / "a" / out).read_bytes()
        assert head.encode() not in text and head[:7].encode() not in text
        assert a["started"][:10].encode() not in text  # no date inside a hashed output
    # The parquet footer names its writer: the locked pyarrow, the same on every machine
    # that installs the lock.
    pyarrow = read_lock(LOCK)["pyarrow"]
    footer = pq.ParquetFile(tmp_path / "a" / simulate.EVENTS_PATH).metadata.created_by
    assert footer == f"parquet-cpp-arrow version {pyarrow}"
    # An output rewritten since is no longer the one the record describes.
    (tmp_path / "a" / simulate.DETAILS_PATH).write_text("{}")
    assert stale_outputs(a, tmp_path / "a") == [simulate.DETAILS_PATH.as_posix()]


# -- what the RL stages print ---------------------------------------------------------------


def test_an_rl_stage_prints_a_line_per_agent_not_its_details():
    def row(seeds, hits, ret, eps=True):
        none = band([])
        return {"seeds": seeds, "samples": 400, "samples_per_s": band([500.0, 700.0]),
                "final_eval_eps_hit_rate": band(hits) if eps else none,
                "final_eval_eps_mean_return": band(ret) if eps else none,
                "final_eval_hit_rate": band(hits), "final_eval_mean_return": band(ret)}  # fmt: skip

    details = {
        "agents": {"ours": row([3, 4], [0.1, 0.3], [-1.0, 2.0]),
                   "sb3_dqn": row([3, 4], [0.2, 0.2], [0.5, 0.5], eps=False)},
        "findings": [{"setup": "thesis", "claim": "c", "epsilon": {"verdict": "reproduced"},
                      "greedy": {"verdict": "no claim (2 seeds < 3)"}}],
        "peer": {"a": list(range(500))},
    }  # fmt: skip
    lines = _rl_stage.summary_lines("rl_peer", details)
    assert lines == [
        "rl_peer: 2 agent/setup run(s) x 2 seed(s), 400 samples each -> "
        "reports/details/rl_peer.json",
        "  ours: final hit rate 0.2 [0.1, 0.3], return 0.5 [-1, 2] (eps), 600 [500, 700] samples/s",
        "  sb3_dqn: final hit rate 0.2 [0.2, 0.2], return 0.5 [0.5, 0.5] (greedy), "
        "600 [500, 700] samples/s",
        "  findings: 1 no claim, 1 reproduced",
    ]
