"""Atomic file writes: a reader (or a killed run) sees the old file or the new one, never half."""

from __future__ import annotations

import errno
import json
import os
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path


class WriteError(OSError):
    """An output that cannot be written: its folder is read-only or not a folder, the disk is
    full, the file in the way cannot be replaced. The message names the output (not the
    temporary file beside it), why, and what to do; an ``except OSError`` still catches it."""

    def __init__(self, path: Path, cause: OSError):
        super().__init__(cause.errno, cause.strerror or str(cause), str(path))
        self.path = Path(path)
        why = cause.strerror or type(cause).__name__
        self.message = f"cannot write {path}: {why} ({remedy(cause.errno)})"

    def __str__(self) -> str:
        return self.message

    def __reduce__(self):
        # OSError pickles its args; a worker process hands this one back whole.
        return (_rebuild_write_error, (self.path, self.errno, self.strerror))


def _rebuild_write_error(path, errno_, strerror) -> WriteError:
    return WriteError(path, OSError(errno_, strerror))


def remedy(code: int | None) -> str:
    """What to do about a write refused with errno ``code``."""
    if code in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "the folder or the file there is read-only: write elsewhere or make it writable"
    if code in (errno.ENOSPC, errno.EDQUOT):
        return "the disk is full: free some space or write elsewhere"
    if code in (errno.ENOTDIR, errno.EEXIST):  # EEXIST: mkdir of a folder met a file
        return "a part of the path is a file, not a folder: write elsewhere"
    if code == errno.EISDIR:
        return "a folder is in the way: name a file"
    if code == errno.ENAMETOOLONG:
        return "the name is too long: choose a shorter one"
    return "write elsewhere"


def atomic_write(path: Path, write: Callable[[str], None]) -> None:
    """Call ``write(tmp_path)`` and move the result over ``path`` in one step. A write the
    file system refuses is a :class:`WriteError` naming ``path``; nothing is left behind."""
    path = Path(path)
    tmp = None
    writing = False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        writing = True
        write(tmp)
        writing = False
        # mkstemp makes the file private (0600); the result is an ordinary output file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        # The file system's refusals to write here; an OSError that ``write`` raises about
        # another file (an input it reads) keeps its own message.
        ours = not writing or getattr(e, "filename", None) in (None, tmp)
        if isinstance(e, OSError) and not isinstance(e, WriteError) and ours:
            raise WriteError(path, e) from e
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
