"""A trained controller as ONE artefact: the predictor, the loop profile it was trained
under, the playfield and flipper, and where it came from.

The predictor maps z_F to (beta1, beta0); z_F is only meaningful for the loop that made it
(camera rate, Kalman filter, decision lead, perception: :class:`pipeline.profile.LoopProfile`).
So the train stage saves each predictor with that profile, and whoever drives it (the
evaluate stage, ``rig control``, ``rig infer``) opens its loop from the bundle's profile.
The file is a :mod:`pipeline.datafile` archive: arrays and JSON, never a pickle, so loading
one that a stranger sent executes nothing.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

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

    ``provenance`` says where it came from: the params digest, git commit, training-set size
    and the like (free-form, JSON-able)."""

    name: str
    predictor: Predictor
    profile: LoopProfile
    playfield: str  # name (or path) of the playfield file
    playfield_digest: str
    provenance: dict = field(default_factory=dict)

    @property
    def flipper(self) -> str:
        return self.profile.judging.flipper

    def save(self, path: str | Path) -> None:
        """Write the bundle to ``path`` (.npz) atomically."""
        datafile.save(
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


def load_bundle(path: str | Path) -> ControllerBundle:
    """The controller bundle at ``path``; a :class:`BundleError` says what is wrong with it."""
    path = Path(path)
    try:
        doc = datafile.load(path)
    except datafile.DataFileError as e:
        raise BundleError(str(e)) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else None
        raise BundleError(
            f"{path}: not a controller bundle of format {FORMAT} (format {got!r}); the train "
            "stage writes them (datasets/models/NAME.npz)"
        )
    try:
        predictor = predictor_from_document(doc["predictor"])
        profile = LoopProfile.model_validate(doc["profile"])
        pf = doc["playfield"]
        return ControllerBundle(
            doc["name"], predictor, profile, pf["name"], pf["digest"], doc.get("provenance", {})
        )
    except (KeyError, TypeError, ValueError) as e:
        raise BundleError(f"{path}: damaged controller bundle ({type(e).__name__}: {e})") from None
