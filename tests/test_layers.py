"""The house's load-bearing rules, checked on the code itself: the library imports nothing
from the rig runner, and the rig loop has no settings of its own beside the loop profile."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_pipeline_imports_nothing_from_rig_or_stages():
    bad = {
        str(p.relative_to(ROOT)): sorted(
            m for m in _imports(p) if m.split(".")[0] in ("rig", "stages")
        )
        for p in (ROOT / "pipeline").rglob("*.py")
    }
    assert {k: v for k, v in bad.items() if v} == {}


def test_the_rig_loop_takes_every_loop_setting_from_the_profile(profile):
    from rig.loop import RigLoop

    params = inspect.signature(RigLoop).parameters
    for gone in ("period_s", "kalman", "lead_frames", "camera_hz"):
        assert gone not in params
    assert params["profile"].default is inspect.Parameter.empty
    with pytest.raises(TypeError, match="LoopProfile"):
        RigLoop(None, None, None, {"camera_hz": 50})
    loop = RigLoop(None, None, None, profile)
    assert loop.period_s == 1 / profile.camera_hz and loop.lead_frames == profile.lead_frames
    assert loop.kalman.p == profile.kalman_params()


def test_the_loop_section_is_required_and_complete(tmp_path):
    import yaml

    from pipeline.profile import load_profile

    doc = yaml.safe_load((ROOT / "params.yaml").read_text())
    del doc["loop"]["kalman"]
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match="loop.kalman"):
        load_profile(tmp_path / "p.yaml")
    del doc["loop"]
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match="section 'loop' is missing"):
        load_profile(tmp_path / "p.yaml")
