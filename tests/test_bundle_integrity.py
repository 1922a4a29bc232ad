"""Controller bundles are checked, not trusted (issue 27, deliverable 3): a content digest
over every member, written by the train stage and verified on load; any edit refused naming
the file and the member; non-finite weights refused, on load and before a save; the
bundle's bytes hold nothing that changes with the commit or the day (that provenance lies
beside it, in ``datasets/provenance/train.json``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shotdata import shot_tables, synthetic_states, write_params

from pipeline import datafile
from pipeline.models import PREDICTORS
from pipeline.models.bundle import BundleError, ControllerBundle, load_bundle, playfield_digest
from pipeline.playfield import load_playfield
from pipeline.provenance import provenance_path
from pipeline.shots.schema import SHOTS, STARTS, TRACKS
from stages import label, train, tune
from stages.label import write_parquet

PF = load_playfield("default")


def _bundle(name: str, profile) -> ControllerBundle:
    kw = {"epochs": 20} if name == "mlp" else {}
    model = PREDICTORS[name](**kw).fit(*synthetic_states())
    return ControllerBundle(name, model, profile, "default", playfield_digest(PF), {"n": 1})


def _members(path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _write(path, members) -> None:
    with open(path, "wb") as f:
        np.savez(f, **members)


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_one_changed_byte_in_any_member_is_refused_naming_the_file_and_member(
    name, profile, tmp_path
):
    src = tmp_path / "ok.npz"
    digest = _bundle(name, profile).save(src)
    assert load_bundle(src).digest == digest and len(digest) == 64
    members = _members(src)
    edited = [k for k in members if k != datafile.DIGEST_KEY]
    assert len(edited) >= 3  # the document and the predictor's arrays
    for key in edited:
        m = dict(members)
        raw = bytearray(m[key].tobytes())
        raw[len(raw) // 2] ^= 0x01  # one bit of one member
        m[key] = np.frombuffer(bytes(raw), dtype=m[key].dtype).reshape(m[key].shape)
        bad = tmp_path / f"edited-{key}.npz"
        _write(bad, m)
        with pytest.raises(BundleError) as e:
            load_bundle(bad)
        text = str(e.value)
        assert str(bad) in text and "changed after it was written" in text, text
        assert key in text and "\n" not in text, text


def test_a_reshaped_or_retyped_array_with_the_same_bytes_is_refused(profile, tmp_path):
    src = tmp_path / "ok.npz"
    _bundle("polynomial", profile).save(src)
    members = _members(src)
    key = next(k for k, v in members.items() if k.startswith("a") and v.size > 1)
    for change in (lambda a: a.reshape(-1, 1), lambda a: a.view(np.int64)):
        m = {**members, key: change(members[key])}
        _write(tmp_path / "x.npz", m)
        with pytest.raises(BundleError, match=f"array {key}"):
            load_bundle(tmp_path / "x.npz")


def test_a_bundle_without_a_digest_asks_for_retraining(profile, tmp_path):
    src = tmp_path / "ok.npz"
    _bundle("polynomial", profile).save(src)
    m = _members(src)
    m.pop(datafile.DIGEST_KEY)
    _write(tmp_path / "old.npz", m)
    with pytest.raises(BundleError, match=r"retrain: `dvc repro train`"):
        load_bundle(tmp_path / "old.npz")
    # A bare predictor of before digests still reads (it drives nothing by itself).
    assert datafile.read(tmp_path / "old.npz").digest is None


def test_non_finite_weights_are_refused_before_a_save(profile, tmp_path):
    b = _bundle("polynomial", profile)
    b.predictor.coef_ = np.full_like(b.predictor.coef_, np.nan)
    with pytest.raises(BundleError, match="coef_ holds NaN or inf"):
        b.save(tmp_path / "nan.npz")
    assert not (tmp_path / "nan.npz").exists()


def test_the_same_content_gives_the_same_digest_and_bytes(profile, tmp_path):
    b = _bundle("svr", profile)
    d1, d2 = b.save(tmp_path / "1.npz"), b.save(tmp_path / "2.npz")
    assert d1 == d2
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The label, tune and train stages on 24 simulated shots, then train run again."""
    root = tmp_path_factory.mktemp("train")
    shots, tracks = shot_tables(6, 4, STARTS, 3)
    write_parquet(root / label.SHOTS_IN, shots, SHOTS)
    write_parquet(root / label.TRACKS_IN, tracks, TRACKS)
    params = write_params(
        root / "params.yaml",
        {
            "tune": {
                "seed": 1,
                "n_jobs": 1,
                "storage": "datasets/tune/journal.log",
                "trials": {"mlp": 1, "svr": 2, "polynomial": 1},
                "mlp_epochs": 20,
            },
            "train": {"seed": 2},
        },  # fmt: skip
        {"judging": {"min_points": 3}},
    )
    argv = ["--params", str(params), "--root", str(root)]
    for stage in (label, tune, train):
        assert stage.main(argv) == 0
    first = {n: train.bundle_path(root, n).read_bytes() for n in PREDICTORS}
    provenance = json.loads((root / provenance_path("train")).read_text())
    assert train.main(argv) == 0
    return root, first, provenance


def test_the_train_stage_writes_digested_bundles_and_provenance_beside_them(trained):
    root, first, provenance = trained
    details = json.loads((root / train.DETAILS).read_text())
    for name in PREDICTORS:
        path = train.bundle_path(root, name)
        b = load_bundle(path)
        assert b.digest == details["bundle_digests"][name]
        text = bytes(_members(path)[datafile.META_KEY]).decode()
        assert "git_commit" not in text and "params_sha256" not in text
        assert b.provenance["train_shots_per_start"]  # what it was made from stays inside
        # Trained again from the same labels and params: the same bytes.
        assert path.read_bytes() == first[name], name
    # The commit and the dates lie beside the bundles, with each bundle's md5.
    assert {"commit", "dirty", "started", "params_sha256"} <= set(provenance), provenance
    assert {f"datasets/models/{n}.npz" for n in PREDICTORS} <= set(provenance["outputs"])
