"""Arrays and JSON in one ``.npz`` file that never executes code when read.

A file a user may have been sent (a trained controller, a predictor) must not run code on
load, so nothing here is pickled: numpy arrays go into the archive as arrays (read with
``allow_pickle=False``), everything else into one JSON document stored beside them.
:func:`encode` turns a nested structure of dicts, lists, tuples, numbers, strings and
arrays into that JSON plus its arrays; :func:`decode` builds it back, tuples included.
"""

from __future__ import annotations

import json
from pathlib import Path
from zipfile import BadZipFile

import numpy as np

from pipeline.io import atomic_write

META_KEY = "__meta__"  # the archive member holding the JSON document (UTF-8 bytes)


class DataFileError(ValueError):
    """The file is not one of ours, or is damaged; the message names it."""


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
    """The structure :func:`encode` stored (arrays read from ``arrays``)."""
    if isinstance(data, dict):
        if set(data) == {"__array__"}:
            return np.asarray(arrays[data["__array__"]])
        if set(data) == {"__tuple__"}:
            return tuple(decode(v, arrays) for v in data["__tuple__"])
        return {k: decode(v, arrays) for k, v in data.items()}
    if isinstance(data, list):
        return [decode(v, arrays) for v in data]
    return data


def save(path: str | Path, document: dict) -> None:
    """Write ``document`` (encoded) to ``path`` atomically."""
    arrays: dict[str, np.ndarray] = {}
    meta = encode(document, arrays)
    blob = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a name
            np.savez(f, **{META_KEY: blob}, **arrays)

    atomic_write(Path(path), write)


def load(path: str | Path) -> dict:
    """The document saved at ``path``; a :class:`DataFileError` names a file that is not one
    (a pickle, a truncated archive, another format)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if META_KEY not in z.files:
                raise DataFileError(f"{path}: not a pinball-lab data file (no {META_KEY})")
            meta = json.loads(bytes(z[META_KEY]).decode())
            arrays = {k: z[k] for k in z.files if k != META_KEY}
    except DataFileError:
        raise
    except (BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
        raise DataFileError(
            f"{path}: not a readable pinball-lab data file ({type(e).__name__}: {e}); an old "
            "pickled predictor is refused: run the train stage again"
        ) from None
    return decode(meta, arrays)
