"""The label, pca, tune and train stages end to end on a small simulated dataset."""

import json

import pandas as pd
import pyarrow.parquet as pq
import pytest
from shotdata import shot_tables

from pipeline.models import load_predictor
from pipeline.models.training import per_start, subsample, train_all
from pipeline.shots.schema import SHOTS, STARTS, TRACKS
from stages import label, pca, train, tune
from stages.label import write_parquet

PARAMS = """
label: {min_points: 3}
pca: {components: 2}
tune: {seed: 1, n_jobs: 2, storage: datasets/tune/journal.log,
       trials: {mlp: 2, svr: 6, polynomial: 2}, mlp_epochs: 30}
train: {seed: 2}
"""


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A project root with collected shots (24, four starts) and the four stages run."""
    root = tmp_path_factory.mktemp("stages")
    shots, tracks = shot_tables(6, 4, STARTS, 3)
    write_parquet(root / label.SHOTS_IN, shots, SHOTS)
    write_parquet(root / label.TRACKS_IN, tracks, TRACKS)
    (root / "params.yaml").write_text(PARAMS)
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
    m = _json(root / label.METRICS)
    assert m["shots"] == 24 and m["labelled"] + m["flagged"] == 24
    assert m["labelled"] == (df["flags"] == "").sum() >= 18
    assert "launch" in set(tracks.column("phase").to_pylist())


def test_pca_explains_most_of_the_variance(root):
    m = _json(root / pca.METRICS)
    assert len(m["explained_variance_ratio"]) == 2
    assert 0 < m["explained_variance_total"] <= 1 + 1e-12
    assert m["explained_variance_total"] > 0.8  # thesis: > 90% with its 200 shots
    points = pd.read_parquet(root / pca.POINTS)
    assert {"pc1", "pc2", "beta1", "beta0"} <= set(points.columns)
    assert len(points) == _json(root / label.METRICS)["labelled"]


def test_tune_writes_best_params_and_resumes(root):
    best = _json(root / tune.BEST)
    assert set(best) == {"polynomial", "svr", "mlp"}
    m = _json(root / tune.METRICS)
    assert m["svr"]["trials"] == 6 and m["mlp"]["trials"] == 2
    assert (root / "datasets/tune/journal.log").is_file()
    # a second run finds the finished studies in the journal and adds nothing
    history = _json(root / tune.STUDIES)["svr"]["history"]
    assert tune.main(["--params", str(root / "params.yaml"), "--root", str(root)]) == 0
    assert _json(root / tune.BEST) == best
    assert _json(root / tune.STUDIES)["svr"]["history"] == history and len(history) == 6


def test_train_saves_loadable_predictors_and_curves(root):
    shots = pd.read_parquet(root / label.SHOTS_OUT)
    usable = shots[shots["flags"] == ""]
    Z = usable[["x_F", "y_F", "xdot_F", "ydot_F"]].to_numpy()
    m = _json(root / train.METRICS)
    for name in ("polynomial", "svr", "mlp"):
        model = load_predictor(root / train.MODELS / f"{name}.pkl")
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
    (tmp_path / "p.yaml").write_text("label: {delta: -1}\n")
    assert label.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
    assert "label.delta" in capsys.readouterr().err
    (tmp_path / "p.yaml").write_text("{}\n")
    for stage, what in ((label, "collect"), (pca, "label"), (tune, "label"), (train, "label")):
        assert stage.main(["--params", str(tmp_path / "p.yaml"), "--root", str(tmp_path)]) == 2
        assert what in capsys.readouterr().err


def test_report_section_has_the_pca_views_surfaces_and_curves(root, tmp_path):
    from pipeline.report.html import write_report
    from pipeline.report.shots import pca_section

    s = pca_section(root)
    figures = [i for i in s.items if i.startswith("<figure>")]
    assert len(figures) == 4  # PCA scatter, beta1 and beta0 surfaces, training curves
    assert any("SVR kernel" in i for i in s.items)
    write_report(tmp_path / "r.html", "shots", [s])
    assert "data:image/png;base64," in (tmp_path / "r.html").read_text()
    assert pca_section(tmp_path) is None  # nothing to show before the stages ran
