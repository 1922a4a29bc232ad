"""Save points: a bad write never replaces the last good checkpoint (thesis Figure 3.3)."""

import json

import pytest
import torch

import pipeline.rl.checkpoint as ckpt
from pipeline.rl.checkpoint import CheckpointError, SavePoints, load, save
from pipeline.rl.networks import FeatureQNetwork

LOW, HIGH = [-0.16, -0.2, -15.0, -15.0, 0.0, 0.0], [0.354, 0.943, 15.0, 15.0, 1.0, 1.0]


def _bundle(seed: int) -> dict:
    torch.manual_seed(seed)
    net = FeatureQNetwork(LOW, HIGH, hidden=16)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    net(torch.zeros(2, 6)).sum().backward()
    opt.step()  # so that the optimiser has state to save
    return {
        "network": "mlp",
        "q_network": net.state_dict(),
        "optimizer": opt.state_dict(),
        "config": {"hidden": 16, "env_kwargs": {"obs": "features"}, "max_grad_norm": None},
        "samples": 1000 * seed,
    }


def _equal(a, b) -> bool:
    return ckpt._difference(a, b) is None


def test_save_then_load_round_trips(tmp_path):
    b = _bundle(1)
    digest = save(tmp_path / "m.pt", b)
    assert digest == ckpt.sha256(tmp_path / "m.pt")
    assert _equal(b, load(tmp_path / "m.pt"))
    assert _equal(b, load(tmp_path / "m.pt", expected_sha256=digest))
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]  # no temporary file left


def _garbage_writer(obj, f):
    f.write(b"PK\x03\x04 this is not a torch checkpoint")


def _dies_mid_write(obj, f):
    # A write that stops half way: the first half of a real checkpoint, then an error, as
    # a full disk or a killed process would leave it.
    import io

    buf = io.BytesIO()
    torch.save(obj, buf)
    f.write(buf.getvalue()[: len(buf.getvalue()) // 2])
    raise OSError(28, "No space left on device")


def _writes_other_weights(obj, f):
    # A well-formed file with the wrong content (e.g. a stale buffer): reads, but differs.
    other = {**obj, "q_network": {k: v + 1 for k, v in obj["q_network"].items()}}
    torch.save(other, f)


@pytest.mark.parametrize(
    "writer, error",
    [
        (_garbage_writer, CheckpointError),
        (_dies_mid_write, OSError),
        (_writes_other_weights, CheckpointError),
    ],
)
def test_a_bad_write_never_replaces_the_last_good_checkpoint(tmp_path, monkeypatch, writer, error):
    path = tmp_path / "m.pt"
    good = _bundle(1)
    save(path, good)
    before = path.read_bytes()
    monkeypatch.setattr(ckpt, "_write", writer)
    with pytest.raises(error) as info:
        save(path, _bundle(2))
    if error is CheckpointError:
        assert str(path) in str(info.value)
    assert path.read_bytes() == before
    assert _equal(good, load(path))
    assert [p.name for p in tmp_path.iterdir()] == ["m.pt"]


def test_a_bad_save_point_is_not_recorded(tmp_path, monkeypatch):
    points = SavePoints(tmp_path)
    points.save(1000, _bundle(1), extra={"eval_mean_return": -3.0})
    monkeypatch.setattr(ckpt, "_write", _garbage_writer)
    with pytest.raises(CheckpointError, match="save_point_0000002000.pt"):
        points.save(2000, _bundle(2))
    index = points.index()
    assert index["last_good"] == "save_point_0000001000.pt"
    assert [p["samples"] for p in index["save_points"]] == [1000]
    assert index["save_points"][0]["eval_mean_return"] == -3.0
    assert _equal(_bundle(1), points.load())
    assert not (tmp_path / "save_point_0000002000.pt").exists()


def test_save_points_each_keep_their_own_file(tmp_path):
    points = SavePoints(tmp_path)
    for s in (1, 2, 3):
        points.save(1000 * s, _bundle(s))
    assert points.index()["last_good"] == "save_point_0000003000.pt"
    assert _equal(_bundle(2), points.load(2000))
    assert _equal(_bundle(3), points.load())
    assert points.verify() == {f"save_point_000000{s}000.pt": None for s in (1, 2, 3)}
    with pytest.raises(CheckpointError, match="no save point at 5000"):
        points.load(5000)


def test_an_unreadable_file_is_caught_and_named(tmp_path):
    path = tmp_path / "m.pt"
    save(path, _bundle(1))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated on the disk after the save
    with pytest.raises(CheckpointError, match="cannot read checkpoint") as info:
        load(path)
    assert str(path) in str(info.value)
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load(tmp_path / "missing.pt")


def test_damage_after_the_save_is_caught_by_the_digest(tmp_path):
    points = SavePoints(tmp_path)
    path = points.save(1000, _bundle(1))
    points.save(2000, _bundle(2))
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte, which may well still unpickle
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="SHA-256") as info:
        points.load(1000)
    assert str(path) in str(info.value)
    report = points.verify()
    assert report["save_point_0000002000.pt"] is None
    assert "changed after it was saved" in report["save_point_0000001000.pt"]


def test_an_unreadable_index_is_named(tmp_path):
    (tmp_path / "index.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="index.json"):
        SavePoints(tmp_path).load()
    (tmp_path / "index.json").write_text(json.dumps({"last_good": None, "save_points": []}))
    with pytest.raises(CheckpointError, match="no save point recorded"):
        SavePoints(tmp_path).load()
