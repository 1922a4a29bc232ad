"""A trained controller as ONE artefact: the predictor, the loop profile it was trained
under, the playfield and flipper, and where it came from.

The predictor maps z_F to (beta1, beta0); z_F is only meaningful for the loop that made it
(camera rate, Kalman filter, decision lead, perception: :class:`pipeline.profile.LoopProfile`).
So the train stage saves each predictor with that profile, and whoever drives it (the
evaluate stage, ``rig control``, ``rig infer``) opens its loop from the bundle's profile.
The file is a :mod:`pipeline.datafile` archive: arrays and JSON, never a pickle, so loading
one that a stranger sent executes nothing. Its content digest (over every member, the JSON
document and each array) is checked on load: a bundle edited after it was written (a camera
rate changed by hand, a weight swapped) is refused naming the file, and so is one written
before bundles carried a digest. A bundle whose weights are not finite, or whose predictor
cannot map a state to a launch line, is refused too: it would load and never fire.

Nothing in a bundle depends on when or from which commit it was made (the train stage
writes that beside it), so the same training data and params give the same bundle bytes.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from pipeline import datafile
from pipeline.models.base import Predictor, predictor_document, predictor_from_document
from pipeline.playfield import Playfield, load_playfield
from pipeline.profile import LoopProfile

FORMAT = "pinball-lab/controller/1"


class BundleError(ValueError):
    """A bundle that cannot be used: damaged, of another format, or contradicting the loop."""


def playfield_digest(pf: Playfield) -> str:
    """A short hash of everything the playfield file says (geometry, targets, materials),
    not where it was read from: the same table in another checkout is the same table."""
    text = pf.model_dump_json(exclude={"source"})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class ControllerBundle:
    """A predictor with the loop profile of its training data (see the module doc).

    ``provenance`` says what it was made from: the training-set size, the train params and
    the like (free-form, JSON-able; nothing that changes from commit to commit or day to
    day). ``digest`` is the file's content digest once saved or loaded."""

    name: str
    predictor: Predictor
    profile: LoopProfile
    playfield: str  # name (or path) of the playfield file
    playfield_digest: str
    provenance: dict = field(default_factory=dict)
    digest: str | None = field(default=None, compare=False)

    @property
    def flipper(self) -> str:
        return self.profile.judging.flipper

    def save(self, path: str | Path) -> str:
        """Write the bundle to ``path`` (.npz) atomically; returns its content digest. A
        predictor that the loader would refuse (non-finite weights, no finite launch line)
        is refused here, before anything is written."""
        check_predictor(self.predictor, Path(path))
        self.digest = datafile.save(
            path,
            {
                "format": FORMAT,
                "name": self.name,
                "predictor": predictor_document(self.predictor),
                "profile": self.profile.model_dump(mode="json"),
                "playfield": {"name": self.playfield, "digest": self.playfield_digest},
                "flipper": self.flipper,
                "provenance": self.provenance,
            },
        )
        return self.digest

    def check_playfield(self, pf: Playfield) -> None:
        """Refuse ``pf`` when it is not the playfield this controller was trained on."""
        if pf.name != Path(self.playfield).stem or playfield_digest(pf) != self.playfield_digest:
            raise BundleError(
                f"controller '{self.name}' was trained on playfield '{self.playfield}' "
                f"(digest {self.playfield_digest}); this one is '{pf.name}' "
                f"(digest {playfield_digest(pf)}): train on this table's shots first"
            )

    def load_playfield(self) -> Playfield:
        """The playfield it was trained on (checked against its digest)."""
        pf = load_playfield(self.playfield)
        self.check_playfield(pf)
        return pf


# A state inside the control region (m, m/s): any trained predictor maps it to a finite line.
PROBE_Z = np.array([[0.05, 0.05, -0.2, -1.0]])


def _non_finite(value, where: str = "") -> str | None:
    """The first place in a predictor's learned state that holds NaN or inf ("" at the top)."""
    if isinstance(value, np.ndarray):
        bad = value.dtype.kind in "fc" and not np.isfinite(value).all()
        return (where or "state") if bad else None
    if isinstance(value, float):
        return None if math.isfinite(value) else where or "state"
    if isinstance(value, dict | list | tuple):
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for k, v in items:
            found = _non_finite(v, f"{where}.{k}" if where else str(k))
            if found:
                return found
        return None
    if isinstance(value, str | int | bool) or value is None:
        return None
    # A fitted sub-estimator (the SVR's): its learned attributes end in "_".
    state = {k: v for k, v in getattr(value, "__dict__", {}).items() if k.endswith("_")}
    return _non_finite(state, where) if state else None


def check_predictor(predictor: Predictor, path: Path) -> None:
    """Refuse a predictor with NaN or inf in its learned state (the loss curves aside), or
    one that does not map a state to one finite (beta1, beta0): it would never fire."""
    state = {k: v for k, v in predictor._get_state().items() if k != "curves_"}
    where = _non_finite(state)
    if where:
        raise BundleError(
            f"{path}: the predictor's weights are not finite ({where} holds NaN or inf): "
            "retrain it (`dvc repro train`)"
        )
    try:
        out = np.asarray(predictor.predict(PROBE_Z), dtype=float)
    except (ValueError, TypeError, IndexError, KeyError, AttributeError) as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise BundleError(
            f"{path}: damaged controller bundle: its predictor cannot predict "
            f"({type(e).__name__}: {first:.120})"
        ) from None
    if out.shape != (1, 2) or not np.isfinite(out).all():
        raise BundleError(
            f"{path}: damaged controller bundle: its predictor gives {out.ravel()[:4]} (shape "
            f"{out.shape}) for a state, not one finite (beta1, beta0)"
        )


def _one_line(e: ValidationError) -> str:
    """A loop profile's validation errors on one line (key: what is wrong; ...)."""
    from pipeline.params import problems

    return "; ".join(f"key '{'.'.join(loc)}': {what}" for loc, what in problems(LoopProfile, e))


def load_bundle(path: str | Path) -> ControllerBundle:
    """The controller bundle at ``path``, its content digest checked; a :class:`BundleError`
    says in one line what is wrong with it."""
    path = Path(path)
    try:
        got = datafile.read(path)
    except datafile.DataFileError as e:
        raise BundleError(str(e)) from None
    doc = got.document
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got_format = doc.get("format") if isinstance(doc, dict) else None
        raise BundleError(
            f"{path}: not a controller bundle of format {FORMAT} (format {got_format!r}); the "
            "train stage writes them (datasets/models/NAME.npz)"
        )
    if got.digest is None:
        raise BundleError(
            f"{path}: a controller bundle without a content digest (written before bundles "
            "were checked on load): retrain: `dvc repro train`"
        )
    try:
        profile = LoopProfile.model_validate(doc["profile"])
    except ValidationError as e:
        raise BundleError(f"{path}: damaged controller bundle: profile: {_one_line(e)}") from None
    except KeyError as e:
        raise BundleError(f"{path}: damaged controller bundle (no {e} in it)") from None
    try:
        predictor = predictor_from_document(doc["predictor"])
        pf = doc["playfield"]
        bundle = ControllerBundle(
            doc["name"], predictor, profile, pf["name"], pf["digest"], doc.get("provenance", {})
        )
    except KeyError as e:
        raise BundleError(f"{path}: damaged controller bundle (no {e} in it)") from None
    except (TypeError, ValueError) as e:
        first = str(e).splitlines()[0] if str(e) else ""
        raise BundleError(
            f"{path}: damaged controller bundle ({type(e).__name__}: {first})"
        ) from None
    check_predictor(predictor, path)
    bundle.digest = got.digest
    return bundle
