"""The label, pca, tune and train stages end to end on a small simulated dataset."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from shotdata import shot_tables, write_params

from pipeline.models.bundle import load_bundle, playfield_digest
from pipeline.models.training import per_start, subsample, train_all
from pipeline.playfield import load_playfield
from pipeline.shots.schema import SHOTS, STARTS, TRACKS
from stages import label, pca, train, tune
from stages.label import write_parquet

PARAMS = {
    "pca": {"components": 2},
    "tune": {
        "seed": 1,
        "n_jobs": 2,
        "storage": "datasets/tune/journal.log",
        "trials": {"mlp": 2, "svr": 6, "polynomial": 2},
        "mlp_epochs": 30,
    },
    "train": {"seed": 2},
}
LOOP = {"judging": {"min_points": 3}}  # the launch judging the labels are made with


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A project root with collected shots (24, four starts) and the four stages run."""
    root = tmp_path_factory.mktemp("stages")
    shots, tracks = shot_tables(6, 4, STARTS, 3)
    write_parquet(root / label.SHOTS_IN, shots, SHOTS)
    write_parquet(root / label.TRACKS_IN, tracks, TRACKS)
    write_params(root / "params.yaml", PARAMS, LOOP)
    for stage in (label, pca, tune, train):
        assert stage.main(["--params", str(root / "params.yaml"), "--root", str(root)]) == 0
    return root


def _json(path):
    return json.loads(path.read_text())


def test_label_outputs_follow_the_schemas_and_count_flags(root):
    shots = pq.read_table(root / label.SHOTS_OUT)
    tracks = pq.read_table(root / label.TRACKS_OUT)
    assert shots.schema.equals(SHOTS) and tracks.schema.equals(TRACKS)
    df = shots.to_pandas()
    assert len(df) == 24  # nothing dropped
    m = _json(root / label.DETAILS)
    assert m["shots"] == 24 and m["labelled"] + m["flagged"] == 24
    assert m["labelled"] == (df["flags"] == "").sum() >= 18
    assert "launch" in set(tracks.column("phase").to_pylist())


def test_pca_explains_most_of_the_variance(root):
    m = _json(root / pca.DETAILS)
    assert len(m["explained_variance_ratio"]) == 2
    assert 0 < m["explained_variance_total"] <= 1 + 1e-12
    assert m["explained_variance_total"] > 0.8  # thesis: > 90% with its 200 shots
    points = pd.read_parquet(root / pca.POINTS)
    assert {"pc1", "pc2", "beta1", "beta0"} <= set(points.columns)
    assert len(points) == _json(root / label.DETAILS)["labelled"]


def test_tune_writes_best_params_and_resumes(root):
    best = _json(root / tune.BEST)
    assert set(best) == {"polynomial", "svr", "mlp"}
    m = _json(root / tune.DETAILS)
    assert m["svr"]["trials"] == 6 and m["mlp"]["trials"] == 2
    assert (root / "datasets/tune/journal.log").is_file()
    # a second run finds the finished studies in the journal and adds nothing
    history = _json(root / tune.STUDIES)["svr"]["history"]
    assert tune.main(["--params", str(root / "params.yaml"), "--root", str(root)]) == 0
    assert _json(root / tune.BEST) == best
    assert _json(root / tune.STUDIES)["svr"]["history"] == history and len(history) == 6


def test_train_saves_loadable_predictors_and_curves(root, profile):
    shots = pd.read_parquet(root / label.SHOTS_OUT)
    usable = shots[shots["flags"] == ""]
    Z = usable[["x_F", "y_F", "xdot_F", "ydot_F"]].to_numpy()
    m = _json(root / train.DETAILS)
    # The labels carry the loop profile they were made with; every bundle carries it on.
    made = label.labels_profile(root / label.SHOTS_OUT)
    assert made.judging.min_points == 3 and made.digest() == profile.digest()
    assert m["profile_digest"] == profile.digest()
    n_train = int((usable["split"] == "train").sum())
    for name in ("polynomial", "svr", "mlp"):
        path = train.bundle_path(root, name)
        assert path == root / train.MODELS / f"{name}.npz"
        with np.load(path, allow_pickle=False) as z:  # arrays and JSON only: no pickle
            assert z.files and all(z[k].dtype != object for k in z.files)
        bundle = load_bundle(path)
        assert bundle.name == name and bundle.flipper == profile.judging.flipper
        assert bundle.profile == profile
        assert bundle.playfield == profile.playfield
        assert bundle.playfield_digest == playfield_digest(load_playfield(profile.playfield))
        assert bundle.provenance["train_shots"] == n_train == m["train_shots"]
        assert bundle.provenance["train_shots_per_start"] == m["train_shots_per_start"]
        assert bundle.provenance["train_params"] == {"seed": 2, "n_train": None, "mlp_epochs": None}
        # What made it (commit, dates, params digest) lies beside it, never in its bytes.
        assert not {"params_sha256", "git_commit"} & set(bundle.provenance)
        model = bundle.predictor
        assert model.predict(Z).shape == (len(Z), 2)
        assert m[name]["validation"]["n"] == (usable["split"] == "validation").sum()
    curves = _json(root / train.MODELS / "curves.json")
    assert len(curves["beta1"]["train"]) == 30 and len(curves["beta0"]["validation"]) == 30


def test_train_all_on_a_subset_counts_shots_per_start(root):
    shots = pd.read_parquet(root / label.SHOTS_OUT)
    best = _json(root / tune.BEST)
    models = train_all(shots, best, n_train=2, seed=0, names=("polynomial", "svr"))
    assert set(models) == {"polynomial", "svr"}
    usable = shots[(shots["flags"] == "") & (shots["split"] == "train")]
    sub = subsample(usable, 2, 0)
    counts = sub["start"].value_counts()
    assert set(counts.index) == set(usable["start"]) and (counts == 2).all()
    assert per_start(sub) == 2 and subsample(usable, 2, 0).equals(sub)  # seeded
    assert len(subsample(usable, 10_000, 0)) == len(usable) == len(subsample(usable, None, 0))
    with pytest.raises(ValueError, match="unknown predictor"):
        train_all(shots, best, names=("forest",))


def test_missing_inputs_and_bad_params_are_reported(tmp_path, capsys):
    write_params(tmp_path / "p.yaml", {}, {"judging": {"delta": -1}})
    assert label.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
    assert "loop.judging.delta" in capsys.readouterr().err
    (tmp_path / "p.yaml").write_text("{}\n")  # the loop profile is required, never defaulted
    assert label.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
    assert "section 'loop' is missing" in capsys.readouterr().err
    write_params(tmp_path / "p.yaml", {})
    for stage, what in ((label, "collect"), (pca, "label"), (tune, "label"), (train, "label")):
        assert stage.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
        assert what in capsys.readouterr().err
    # Labels that do not say which loop profile made them cannot make a controller bundle.
    shots, _ = shot_tables(4, 0, ("ramp_middle",))
    write_parquet(tmp_path / label.SHOTS_OUT, shots, SHOTS)
    (tmp_path / train.BEST_IN).parent.mkdir(parents=True)
    (tmp_path / train.BEST_IN).write_text("{}")
    assert train.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
    assert "carry no loop profile" in capsys.readouterr().err


def test_report_section_has_the_pca_views_surfaces_and_curves(root, tmp_path):
    from pipeline.report.html import write_report
    from pipeline.report.shots import pca_section

    s = pca_section(root)
    figures = [i for i in s.items if i.startswith("<figure>")]
    # PCA scatter, beta1 and beta0 surfaces, the tuning history, training curves
    assert len(figures) == 5
    assert any("Tuning history per predictor" in i for i in figures)
    assert any("SVR kernel" in i for i in s.items)
    write_report(tmp_path / "r.html", "shots", [s])
    assert "data:image/png;base64," in (tmp_path / "r.html").read_text()
    assert pca_section(tmp_path) is None  # nothing to show before the stages ran
