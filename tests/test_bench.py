"""Smoke test of the benchmark: it runs and writes its report. Speeds are never asserted."""

from __future__ import annotations

import json

import pytest

from pipeline import bench


def test_bench_quick_writes_report(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert bench.main(["--quick", "--out", str(out), "--suites", "none"]) == 0
    result = json.loads(out.read_text())
    assert set(result["sim_one_process"]) == set(bench.WORKLOADS)
    assert len(result["sim_two_processes"]["per_process"]) == 2
    assert set(result["env"]) == {"features", "pixels"}
    assert {"cpu_count", "python", "pymunk"} <= set(result["machine"])
    assert set(result["goals"]) == {"x_real_time_per_core", "features_env_steps_per_s_per_core"}
    assert "goal >=" in capsys.readouterr().out
    rl = json.loads((tmp_path / "rl.json").read_text())
    assert {(r["obs"], r["num_envs"]) for r in rl["dqn"]} >= {("features", 1), ("pixels", 1)}
    assert all(r["samples_per_s"] > 0 for r in rl["dqn"])


@pytest.mark.slow
def test_every_suite_reports_each_part(tmp_path):
    written = bench.run_suites(tmp_path, quick=True)
    assert set(written) == {name for name, _ in bench.SUITES}
    for name, parts in bench.SUITES:
        result = json.loads(written[name].read_text())
        for key, *_ in parts:
            # A part that raised is recorded with its error: that is a failure here.
            assert "error" not in result[key], f"{name} {key}: {result[key]}"
    # The tracked frame: the best of its passes' medians, each pass listed.
    tracker = json.loads(written["vision.json"].read_text())["tracker"]
    passes = tracker["tracked_frame_ms_passes"]
    assert len(passes) == 2 and tracker["tracked_frames"] > 0
    assert tracker["tracked_frame_ms"]["value"] == pytest.approx(min(passes), abs=1e-3)
