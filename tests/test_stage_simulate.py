"""The ``simulate`` stage on a tiny parameter set: outputs, schema and determinism."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from pipeline.sim import events as ev
from stages import simulate


def _params(tmp_path: Path, **override) -> Path:
    section = {
        "seed": 123,
        "playfields": ["default"],
        "games_per_playfield": 2,
        "max_game_seconds": 4.0,
        "decision_hz": 50,
    }
    section.update(override)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"simulate": section, "sim": {"dt": 0.001}}))
    return path


def _main(params: Path, root: Path, processes: int) -> int:
    return simulate.main(["--params", str(params), "--root", str(root), "-j", str(processes),
                          "--no-progress"])  # fmt: skip


def test_stage_writes_events_and_metrics(tmp_path):
    params = _params(tmp_path)
    assert _main(params, tmp_path / "a", processes=2) == 0
    events = tmp_path / "a" / simulate.EVENTS_PATH
    table = pq.read_table(events)
    assert table.schema.equals(simulate.EVENTS_SCHEMA)
    df = table.to_pandas()
    assert set(df["playfield"]) == {"default"} and set(df["game"]) == {0, 1}
    assert set(df["kind"]) <= set(ev.KINDS)
    assert (df.groupby("game")["t"].apply(lambda t: t.is_monotonic_increasing)).all()
    assert (df["t"] <= 4.0 + 1e-9).all()

    report = json.loads((tmp_path / "a" / simulate.DETAILS_PATH).read_text())
    m = report["default"]
    assert m["games"] == 2
    assert set(m["target_hits"]) == {"A", "B", "C", "D"}
    assert 0 < m["mean_game_s"] <= 4.0
    assert m["drains"] == int((df["kind"] == ev.DRAIN).sum())
    # Atomic writes leave no temporary files behind.
    assert not [p for p in (tmp_path / "a").rglob("*.tmp")]

    # Same params, same bytes, whatever the number of processes.
    assert _main(params, tmp_path / "b", processes=1) == 0
    assert (tmp_path / "b" / simulate.EVENTS_PATH).read_bytes() == events.read_bytes()
    metrics_a = (tmp_path / "a" / simulate.DETAILS_PATH).read_bytes()
    assert (tmp_path / "b" / simulate.DETAILS_PATH).read_bytes() == metrics_a


def test_more_games_leave_the_first_ones_unchanged(tmp_path):
    p, sim = simulate.load_params(_params(tmp_path, games_per_playfield=3))
    tasks3 = simulate.make_tasks(p, sim)
    p2, _ = simulate.load_params(_params(tmp_path, games_per_playfield=2))
    assert simulate.make_tasks(p2, sim) == tasks3[:2]
    assert len({t.seed for t in tasks3}) == 3


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ({"playfields": ["no_such_table"]}, "simulate.playfields"),
        ({"games_per_playfield": 0}, "simulate.games_per_playfield"),
        ({"typo_key": 1}, "simulate.typo_key"),
    ],
)
def test_bad_params_name_the_file_and_key(tmp_path, override, key):
    path = _params(tmp_path, **override)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")) as err:
        simulate.load_params(path)
    assert str(path) in str(err.value)
