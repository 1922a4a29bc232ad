"""Playfield files: the shipped tables load, bad files are refused with a useful message."""

from __future__ import annotations

import math

import pytest
import yaml

from pipeline.playfield import (
    PLAYFIELD_DIR,
    PlayfieldError,
    available_playfields,
    load_playfield,
)

INCH = 0.0254


def test_shipped_playfields_load():
    assert {"default", "wide_body"} <= set(available_playfields())
    for name in available_playfields():
        pf = load_playfield(name)
        assert pf.name == name
        assert set(pf.targets) >= {"A", "B", "C", "D"}
        assert set(pf.ramps["left"].drop_points) == {"upper", "middle", "lower"}


def test_default_is_the_standard_table_of_the_issue():
    pf = load_playfield("default")
    assert pf.table.width == pytest.approx(20.25 * INCH, abs=1e-3)
    assert pf.table.length == pytest.approx(45 * INCH, abs=1e-3)
    assert pf.table.incline_deg == 7.0 and pf.table.gravity == 9.8
    assert pf.ball.radius * 2 == pytest.approx(0.027) and pf.ball.mass == pytest.approx(0.08)
    assert len(pf.slingshots) == 2 and len(pf.bumpers) == 3
    # Thesis Figure 5.14: A, B stand targets 0.8 in wide; C, D ramp entrances 1.8 in wide.
    for name, kind, width in (
        ("A", "stand", 0.8),
        ("B", "stand", 0.8),
        ("C", "ramp_entrance", 1.8),
        ("D", "ramp_entrance", 1.8),
    ):
        t = pf.targets[name]
        assert t.kind == kind and t.width == pytest.approx(width * INCH, abs=1e-4)
    # The playfield frame has its origin at the left flipper pivot.
    assert pf.flippers["left"].pivot == (0.0, 0.0)
    f = pf.flippers["left"]
    assert 2.5 * INCH < f.base_radius + f.length + f.tip_radius < 3.5 * INCH  # a ~3 in bat


def test_the_two_tables_differ_where_it_matters():
    a, b = load_playfield("default"), load_playfield("wide_body")
    assert a.table.width != b.table.width
    assert all(a.targets[n].center != b.targets[n].center for n in "ABCD")
    assert a.ramps["left"].drop_points != b.ramps["left"].drop_points


def _write(tmp_path, mutate) -> str:
    raw = yaml.safe_load((PLAYFIELD_DIR / "default.yaml").read_text())
    mutate(raw)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


@pytest.mark.parametrize(
    ("mutate", "key", "hint"),
    [
        (
            lambda r: r["flippers"]["left"].update(rest_deg="low"),
            "flippers.left.rest_deg",
            "valid number",
        ),
        (lambda r: r["table"].update(incline_deg=45), "table.incline_deg", "less than 30"),
        (lambda r: r["ball"].update(colour="chrome"), "ball.colour", "allowed keys here"),
        (lambda r: r["walls"][0].update(material="unobtainium"), "walls[0].material", "materials:"),
        (
            lambda r: r["walls"][0].update(thickness=0.002),
            "walls.0.thickness",
            "greater than or equal to 0.008",
        ),
        (
            lambda r: r["targets"]["A"].update(kind="spinner"),
            "targets.A.kind",
            "'stand' or 'ramp_entrance'",
        ),
        (lambda r: r["scoring"].update(Z=5), "scoring.Z", "names no element"),
        (lambda r: r.pop("coil"), "coil", "required key is missing"),
        (
            lambda r: r["targets"]["C"].update(returns_to="left.top"),
            "targets.C.returns_to",
            "must be a drop point",
        ),
    ],
)
def test_bad_file_names_file_key_and_what_is_allowed(tmp_path, mutate, key, hint):
    path = _write(tmp_path, mutate)
    with pytest.raises(PlayfieldError) as err:
        load_playfield(path)
    msg = str(err.value)
    assert path in msg
    assert key in msg
    assert hint in msg


def test_missing_and_unparsable_files(tmp_path):
    with pytest.raises(PlayfieldError, match="shipped playfields"):
        load_playfield("no_such_table")
    bad = tmp_path / "broken.yaml"
    bad.write_text("table: [unclosed\n")
    with pytest.raises(PlayfieldError, match="not valid YAML"):
        load_playfield(bad)


def test_drop_point_lookup_names_the_choices():
    pf = load_playfield("default")
    assert pf.drop_point("left.middle") == pf.ramps["left"].drop_points["middle"]
    with pytest.raises(KeyError, match="left.upper"):
        pf.drop_point("left.top")


def test_gravity_components():
    pf = load_playfield("default")
    g, th = 9.8, math.radians(7)
    assert pf.table.slope_gravity == pytest.approx(g * math.sin(th))
    assert pf.table.normal_gravity == pytest.approx(g * math.cos(th))
