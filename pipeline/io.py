"""Atomic file writes: a reader (or a killed run) sees the old file or the new one, never half."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call ``write(tmp_path)`` and move the result over ``path`` in one step."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file private (0600); the result is an ordinary output file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: Path, data) -> None:
    """Write ``data`` as indented JSON, atomically."""

    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")

    atomic_write(path, write)


def read_json(path: Path, what: str = "JSON file", expect: type | None = None):
    """The JSON document at ``path`` (when ``expect`` is given, of that type: ``dict``, a
    JSON object); a ValueError names a file that is a folder, not JSON or of another shape (a
    missing one is a FileNotFoundError naming it)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a {what}")
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable {what} ({e})") from None
    if expect is not None and not isinstance(doc, expect):
        shape = {dict: "an object", list: "a list"}.get(expect, expect.__name__)
        raise ValueError(f"{path}: a {what} is {shape}, this is a {type(doc).__name__}")
    return doc


def read_parquet(path: Path, what: str = "Parquet table", **kwargs):
    """The Parquet table at ``path`` as a pandas DataFrame (``pd.read_parquet``); a
    ValueError names a file that is a folder, cut short or not Parquet at all."""
    import pandas as pd

    with reading(path, what):
        return pd.read_parquet(path, **kwargs)


@contextmanager
def reading(path: Path, what: str):
    """Within: reading the table ``path`` (a ``what``); an unreadable one becomes a
    ValueError (a missing one a FileNotFoundError) that names the file."""
    import pyarrow as pa

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a {what}")
    try:
        yield
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what}") from None
    except (pa.ArrowException, OSError, ValueError) as e:
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ValueError(f"{path}: not a readable {what} ({first})") from None
