"""The evaluate stage on tiny params in a temporary tree: collected, labelled and trained
upstream by the real stages, then every trial through the rig loop; schema, metrics keys,
judging, and determinism across worker counts."""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from shotdata import write_params

from pipeline.control import evaluation as E
from pipeline.models.bundle import load_bundle
from pipeline.playfield import load_playfield
from pipeline.profile import load_profile
from stages import collect, evaluate, label, train

# With the project's loop profile (params.yaml loop:, written beside these by write_params).
PARAMS = {
    "collect": {"train_shots": 10, "validation_shots": 2, "starts": ["ramp_middle", "cradled"]},
    "train": {"mlp_epochs": 60},
    "evaluate": {
        "targets": ["A"],
        "starts": ["ramp_middle", "cradled"],
        "shots": {"sac_vs_asac": 1, "models": 1, "oracle": 1, "train_size": 1},
        "train_sizes": [6, 10],  # at most the 10 collected per start
        "processes": 1,
    },
}


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    """A tree with the upstream outputs the evaluate stage reads, made by their stages."""
    root = tmp_path_factory.mktemp("evaluate")
    params = write_params(root / "params.yaml", PARAMS)
    collect.run(params, root, processes=1, progress=False)
    label.run(load_profile(params), root)
    (root / "datasets/tune").mkdir(parents=True)
    (root / "datasets/tune/best.json").write_text(json.dumps({"mlp": {"epochs": 60}}))
    train.run(train.load_section(params, "train", train.TrainParams), root, params)
    return root, params


@pytest.fixture(scope="module")
def result(tree):
    root, params = tree
    metrics = evaluate.run(params, root, progress=False)
    shots = pq.read_table(root / evaluate.SHOTS_OUT)
    return root, params, metrics, shots


def test_one_row_per_shot_in_the_declared_schema(result, profile):
    _, _, _, shots = result
    assert profile.judging.tolerance("A") == 0.95
    assert shots.schema.equals(E.SHOTS_SCHEMA)
    df = shots.to_pandas()
    # 2 starts x 1 target: oracle 1, sac_vs_asac 2 controllers, models 3, train_size 2 sizes.
    assert df.groupby("trial").size().to_dict() == {
        "oracle": 2,
        "sac_vs_asac": 4,
        "models": 6,
        "train_size": 4,
    }
    assert set(df.loc[df.trial == "train_size", "train_size"]) == {6, 10}
    assert set(df.loc[df.trial == "models", "model"]) == {"polynomial", "svr", "mlp"}
    # Hits follow the tolerance; a shot without an error carries the reason.
    judged = df[np.isfinite(df.error_in)]
    assert (judged.hit == (judged.error_in.abs() <= 0.95)).all()
    assert (df.loc[~np.isfinite(df.error_in), "flags"] != "").all()
    assert (df.outlier == (df.error_in.abs() > 7)).all()
    mpc = df[df.controller != "oracle"]
    assert (np.isfinite(mpc.loc[mpc.fired, "decision_latency_us"])).all()
    assert (df.loc[df.controller == "sac", "delay_s"].dropna() == 0).all()


def test_metrics_keys(result, profile):
    root, _, m, _ = result
    # The shots ran under the loop profile the bundles were trained under: params.yaml's.
    assert m["profile_digest"] == profile.digest()
    assert load_bundle(train.bundle_path(root, "mlp")).profile == profile
    assert m["tolerance_in"] == profile.judging.tolerance_in
    assert m["params"]["perception"] == "truth_noise" and m["detection"] is not None
    assert json.loads((root / evaluate.DETAILS).read_text())["counts"] == m["counts"]
    assert set(m["hit_rate"]) == {"polynomial", "svr", "mlp", "oracle"}
    assert set(m["hit_rate"]["mlp"]) == {"ramp_middle", "cradled"}
    assert set(m["hit_rate"]["mlp"]["cradled"]) == {"A"}
    assert set(m["counts"]) == {"oracle", "sac_vs_asac", "models", "train_size"}
    assert {"shots", "fired", "hits", "sim_hits", "outliers", "flags"} <= set(m["counts"]["models"])
    assert set(m["train_size"]) == {"6", "10"}
    assert set(m["sac_vs_asac"]["hit_rate"]) == {"sac", "asac"}
    df = pq.read_table(root / evaluate.SHOTS_OUT).to_pandas()
    mlp = df[(df.trial == "models") & (df.model == "mlp") & (df.start == "cradled")]
    assert m["mean_abs_error_in"]["mlp"]["cradled"] == pytest.approx(mlp.error_in.abs().mean())
    lat = m["decision_latency_us"]
    assert lat["p50"] > 0 and lat["p99"] >= lat["p50"]


def test_the_oracle_aims_within_the_tolerance(result):
    df = result[3].to_pandas()
    oracle = df[df.trial == "oracle"]
    assert oracle.fired.all()
    # True state and exact timing: its residual is the coil noise and the tracking of the
    # launch line, far inside the 0.95 in of target A.
    assert (oracle.error_in.abs() < 0.5).all()
    assert oracle.hit.all()


@pytest.mark.slow
def test_same_params_same_shots_whatever_the_worker_count(result, tmp_path):
    root, params, _, shots = result
    again = yaml.safe_load(params.read_text())
    again["evaluate"]["processes"] = 2
    p2 = tmp_path / "params.yaml"
    p2.write_text(yaml.safe_dump(again))
    out = root / "second"
    for sub in ("datasets/models", "datasets/labels", "datasets/tune"):
        (out / sub).parent.mkdir(parents=True, exist_ok=True)
        (out / sub).symlink_to(root / sub)
    evaluate.run(p2, out, progress=False)
    a = shots.to_pandas().drop(columns="decision_latency_us")
    b = pq.read_table(out / evaluate.SHOTS_OUT).to_pandas().drop(columns="decision_latency_us")
    assert a.equals(b)


def test_judging_helpers(profile):
    pf = load_playfield("default")
    judging = profile.judging
    assert judging.tolerance("C") == 1.1
    with pytest.raises(ValueError, match="no hit tolerance"):
        judging.tolerance("Z")
    # A synthetic launch straight at target A, sampled like frames: error ~ 0.
    tx, ty = pf.targets["A"].center

    class Rec:
        def __init__(self, t, x, y):
            self.t, self.x, self.y, self.found, self.state = t, x, y, True, None

    recs = [Rec(1.0 + 0.005 * k, 0.03 + k * 0.01 * tx, 0.02 + k * 0.01 * ty) for k in range(30)]
    e, flag = E.launch_error(recs, 0.9, (tx + 0.03, ty + 0.02), pf, judging)
    assert flag == "" and abs(e) < 1e-9
    e, flag = E.launch_error(recs[:1], 0.9, (tx, ty), pf, judging)
    assert math.isnan(e) and flag
    assert E.nominal(pf).coil.strength_sigma == 0 and pf.coil.strength_sigma > 0


def test_bad_params_are_refused_with_the_key(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"evaluate": {"targets": ["A", "Z"]}}))
    with pytest.raises(ValueError, match="evaluate.targets"):
        evaluate.run(params, tmp_path, progress=False)
    # The MPC's solver is the loop profile's (loop.mpc), which the labels, and so the bundles
    # the evaluation drives, are made with.
    write_params(params, {"evaluate": {}}, {"mpc": {"solver": "newton"}})
    with pytest.raises(ValueError, match="loop.mpc.solver"):
        load_profile(params)
    params.write_text(yaml.safe_dump({"evaluate": {}}))
    with pytest.raises(FileNotFoundError, match="run the train stage first"):
        evaluate.run(params, tmp_path, progress=False)
    # A controller bundle that is no bundle (a pickle, a damaged file) is refused by name.
    for name in ("polynomial", "svr", "mlp"):
        path = train.bundle_path(tmp_path, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\x80\x04not a bundle")
    with pytest.raises(ValueError, match="mlp.npz"):
        evaluate.run(params, tmp_path, progress=False)


@pytest.mark.slow
def test_one_param_switches_to_the_tracker_path(result, tmp_path, profile):
    """loop.perception.kind: tracker runs the same shots through the synthetic camera and the
    tracker on the background stage's model (the stage's 2048x1140 camera: at half size the
    tracker loses launches it keeps at full size); the shots fire and are judged from the
    tracked launch. The controllers drive the loop they were trained under, so the switch
    goes through the label and train stages (the same labels: perception does not make
    them) into bundles that carry it."""
    import pandas as pd

    from stages import background

    root, params, _, shots = result
    over = yaml.safe_load(params.read_text())
    over["loop"]["perception"]["kind"] = "tracker"
    over["background"] = {"seed": 4, "frames": 10}
    over["evaluate"]["models"] = ["mlp"]
    over["evaluate"]["shots"] = {"sac_vs_asac": 0, "models": 1, "oracle": 1, "train_size": 0}
    p2 = tmp_path / "tracker.yaml"
    p2.write_text(yaml.safe_dump(over))
    for name in ("datasets/shots", "datasets/tune"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).symlink_to(root / name)
    tracker = load_profile(p2)
    label.run(tracker, tmp_path)
    for name in ("shots", "tracks"):
        a = pd.read_parquet(root / f"datasets/labels/{name}.parquet")
        b = pd.read_parquet(tmp_path / f"datasets/labels/{name}.parquet")
        assert a.equals(b)
    train.run(train.load_section(p2, "train", train.TrainParams), tmp_path, p2)
    assert load_bundle(train.bundle_path(tmp_path, "mlp")).profile == tracker
    with pytest.raises(ValueError, match="background stage"):
        evaluate.run(p2, tmp_path, progress=False)
    assert background.main(["--params", str(p2), "--root", str(tmp_path)]) == 0
    m = evaluate.run(p2, tmp_path, progress=False)
    assert m["params"]["perception"] == "tracker" and m["profile_digest"] == tracker.digest()
    assert m["detection"] >= profile.perception.min_detection
    df = pq.read_table(tmp_path / evaluate.SHOTS_OUT).to_pandas()
    assert len(df) == 4 and df.fired.all()
    # A tracker loses the odd launch (the ball at 3-5 m/s, merged with the rising bat): about
    # 2% of the collect stage's tracked shots at full size; counted, never dropped.
    judged = df["flags"] == ""
    assert judged.sum() >= 3 and set(df["flags"]) <= {"", E.NO_LAUNCH, E.TOO_FEW}
    assert np.isfinite(df.error_in[judged]).all()
    # The same balls as the truth_noise run of the fixture, measured by another path.
    truth = shots.to_pandas().set_index(["trial", "model", "start"])
    both = df.merge(truth.reset_index(), on=["trial", "model", "start"], suffixes=("", "_truth"))
    assert len(both) == 4 and (both.seed == both.seed_truth).all()
    assert (both.error_in != both.error_in_truth).all()
