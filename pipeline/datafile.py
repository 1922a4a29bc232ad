"""Arrays and JSON in one ``.npz`` file that never executes code when read, and says when it
was changed after it was written.

A file a user may have been sent (a trained controller, a predictor) must not run code on
load, so nothing here is pickled: numpy arrays go into the archive as arrays (read with
``allow_pickle=False``), everything else into one JSON document stored beside them.
:func:`encode` turns a nested structure of dicts, lists, tuples, numbers, strings and
arrays into that JSON plus its arrays; :func:`decode` builds it back, tuples included.

Every file also holds a content digest: the sha256 of each member (the JSON document and
every array, with its dtype and shape) in the member ``__digest__``, and one digest over
them all. :func:`read` checks each member against it, so a hand-edited value, a removed,
added or swapped member is refused naming the file and the member. It guards against
accidents and edits, not against someone who recomputes the digest (it is not a
signature).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from zipfile import BadZipFile

import numpy as np

from pipeline.io import atomic_write

META_KEY = "__meta__"  # the archive member holding the JSON document (UTF-8 bytes)
DIGEST_KEY = "__digest__"  # the archive member holding the members' sha256 (JSON)
DIGEST_FORMAT = "pinball-lab/datafile-digest/1"


class DataFileError(ValueError):
    """The file is not one of ours, or is damaged; the message names it."""


@dataclass(frozen=True)
class DataFile:
    """A file's document and its content digest (None: written before digests existed)."""

    document: dict
    digest: str | None


def encode(value, arrays: dict[str, np.ndarray]):
    """``value`` as JSON-able data; its arrays are moved into ``arrays`` under new keys."""
    if isinstance(value, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = value
        return {"__array__": key}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple):
        return {"__tuple__": [encode(v, arrays) for v in value]}
    if isinstance(value, list):
        return [encode(v, arrays) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError(f"only str keys can be stored, got {list(value)[:3]}")
        return {k: encode(v, arrays) for k, v in value.items()}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"cannot store a {type(value).__name__} in a data file")


def decode(data, arrays):
    """The structure :func:`encode` stored (arrays read from ``arrays``); a DataFileError
    (without the file's name: :func:`read` adds it) for a marker that points nowhere."""
    if isinstance(data, dict):
        if set(data) == {"__array__"}:
            key = data["__array__"]
            if not isinstance(key, str) or key not in arrays:
                raise DataFileError(f"the document refers to array {key!r}, which is not stored")
            return np.asarray(arrays[key])
        if set(data) == {"__tuple__"}:
            items = data["__tuple__"]
            if not isinstance(items, list):
                raise DataFileError(
                    f"a __tuple__ marker holds a {type(items).__name__}, not a list"
                )
            return tuple(decode(v, arrays) for v in items)
        return {k: decode(v, arrays) for k, v in data.items()}
    if isinstance(data, list):
        return [decode(v, arrays) for v in data]
    return data


def member_digest(name: str, value: np.ndarray) -> str:
    """sha256 of one member: its name, dtype, shape and bytes (C order), so that a reshaped
    or re-typed array with the same bytes is a different member."""
    a = np.ascontiguousarray(value)
    h = hashlib.sha256()
    h.update(f"{name}\0{a.dtype.str}\0{list(a.shape)}\0".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def content_digest(members: dict[str, str]) -> str:
    """The one digest of a file: sha256 over its members' digests, in name order."""
    text = json.dumps({"format": DIGEST_FORMAT, "members": dict(sorted(members.items()))})
    return hashlib.sha256(text.encode()).hexdigest()


def save(path: str | Path, document: dict) -> str:
    """Write ``document`` (encoded) to ``path`` atomically, with its content digest;
    returns that digest."""
    arrays: dict[str, np.ndarray] = {}
    meta = encode(document, arrays)
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)
    members = {META_KEY: blob, **arrays}
    digests = {name: member_digest(name, a) for name, a in members.items()}
    digest = content_digest(digests)
    record = {"format": DIGEST_FORMAT, "members": digests, "digest": digest}
    seal = np.frombuffer(json.dumps(record, sort_keys=True).encode(), dtype=np.uint8)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a name
            np.savez(f, **members, **{DIGEST_KEY: seal})

    atomic_write(Path(path), write)
    return digest


def _verify(path: Path, members: dict[str, np.ndarray], record) -> str:
    """The content digest of ``members`` after checking each against ``record`` (the
    ``__digest__`` document); a DataFileError names the member that differs."""
    if not (
        isinstance(record, dict)
        and record.get("format") == DIGEST_FORMAT
        and isinstance(record.get("members"), dict)
    ):
        raise DataFileError(f"{path}: damaged ({DIGEST_KEY} is not a {DIGEST_FORMAT} record)")
    listed = record["members"]
    missing = sorted(set(listed) - set(members))
    extra = sorted(set(members) - set(listed))
    if missing or extra:
        what = f"member(s) {missing} removed" if missing else f"member(s) {extra} added"
        raise DataFileError(f"{path}: changed after it was written: {what}")
    for name in sorted(members):
        if member_digest(name, members[name]) != listed[name]:
            what = "the JSON document" if name == META_KEY else f"array {name}"
            raise DataFileError(
                f"{path}: changed after it was written: {what} ({name}) does not match its "
                "content digest"
            )
    digest = content_digest(listed)
    if record.get("digest") != digest:
        raise DataFileError(f"{path}: damaged ({DIGEST_KEY}: its digest does not match)")
    return digest


def read(path: str | Path) -> DataFile:
    """The document saved at ``path`` and its content digest, checked; a
    :class:`DataFileError` names a file that is not one of ours (a pickle, a truncated
    archive, another format) or that was changed after it was written."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if META_KEY not in z.files:
                raise DataFileError(f"{path}: not a pinball-lab data file (no {META_KEY})")
            members = {k: z[k] for k in z.files if k != DIGEST_KEY}
            record = json.loads(bytes(z[DIGEST_KEY]).decode()) if DIGEST_KEY in z.files else None
        digest = None if record is None else _verify(path, members, record)
        meta = json.loads(bytes(members.pop(META_KEY)).decode())
        document = decode(meta, members)
    except DataFileError as e:
        text = str(e)
        named = text if text.startswith(f"{path}:") else f"{path}: damaged ({text})"
        raise DataFileError(named) from None
    except (BadZipFile, OSError, EOFError, ValueError, KeyError, TypeError) as e:
        raise DataFileError(
            f"{path}: not a readable pinball-lab data file ({type(e).__name__}: "
            f"{str(e).splitlines()[0] if str(e) else ''}); an old pickled predictor is "
            "refused: run the train stage again"
        ) from None
    return DataFile(document, digest)


def load(path: str | Path) -> dict:
    """The document saved at ``path`` (see :func:`read`, which also gives its digest)."""
    return read(path).document
