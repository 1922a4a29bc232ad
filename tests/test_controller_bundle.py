"""A trained controller is one artefact: predictor + loop profile + playfield + provenance,
in a data format that never executes code when read (pipeline.models.bundle)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from shotdata import synthetic_states

from pipeline.models import PREDICTORS, load_predictor
from pipeline.models.bundle import BundleError, ControllerBundle, load_bundle, playfield_digest
from pipeline.playfield import load_playfield

PF = load_playfield("default")


def _fitted(name: str):
    kw = {"epochs": 30} if name == "mlp" else {}
    return PREDICTORS[name](**kw).fit(*synthetic_states())


def _bundle(name: str, profile) -> ControllerBundle:
    prov = {"git_commit": "abc1234", "train_shots_per_start": 15, "params_sha256": "00"}
    return ControllerBundle(name, _fitted(name), profile, "default", playfield_digest(PF), prov)


@pytest.mark.parametrize("name", sorted(PREDICTORS))
def test_a_bundle_reads_back_with_the_same_predictions_profile_and_provenance(
    name, profile, tmp_path
):
    b = _bundle(name, profile)
    b.save(tmp_path / "c.npz")
    back = load_bundle(tmp_path / "c.npz")
    Z, _ = synthetic_states(7, seed=1)
    np.testing.assert_array_equal(back.predictor.predict(Z), b.predictor.predict(Z))
    assert back.profile == profile and back.profile.digest() == profile.digest()
    assert back.provenance == b.provenance and back.name == name
    back.check_playfield(PF)  # the table it was trained on
    # The bare predictor is read from the same file.
    np.testing.assert_array_equal(
        load_predictor(tmp_path / "c.npz").predict(Z), back.predictor.predict(Z)
    )


def test_a_pickle_is_refused_and_never_executed(tmp_path, profile):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    (tmp_path / "evil.npz").write_bytes(pickle.dumps({"format": "x", "payload": Evil()}))
    with pytest.raises(BundleError, match="evil.npz"):
        load_bundle(tmp_path / "evil.npz")
    with pytest.raises(ValueError, match="evil.npz"):
        load_predictor(tmp_path / "evil.npz")
    assert not marker.exists()


def test_a_damaged_or_foreign_file_names_itself(tmp_path, profile):
    _bundle("polynomial", profile).save(tmp_path / "ok.npz")
    blob = (tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(BundleError, match="cut.npz"):
        load_bundle(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(BundleError, match="other.npz"):
        load_bundle(tmp_path / "other.npz")
    _fitted("polynomial").save(tmp_path / "bare.npz")  # a predictor, not a controller
    with pytest.raises(BundleError, match="not a controller bundle"):
        load_bundle(tmp_path / "bare.npz")


def test_another_playfield_is_refused_by_name_and_digest(profile):
    b = _bundle("polynomial", profile)
    with pytest.raises(BundleError, match="wide_body"):
        b.check_playfield(load_playfield("wide_body"))
    changed = PF.model_copy(update={"ball": PF.ball.model_copy(update={"radius": 0.014})})
    with pytest.raises(BundleError, match="digest"):
        b.check_playfield(changed)
