"""Save points that are known to be readable before they count.

Figure 3.3 of the thesis lost a model to a save point PyTorch could not read back. Here a
checkpoint is written to a temporary file beside its destination, flushed to the disk
(fsync), *read back and compared* with what was meant to be saved, and only then moved over
the destination in one step (``os.replace``). A failed or garbled write raises and leaves
the previous file as it was.

:class:`SavePoints` keeps each save point of a run as its own file and an ``index.json``
beside them: for each file its sample count and SHA-256, and ``last_good``, the newest save
point that passed verification. The index is updated only after its checkpoint verified,
so it never points at a bad file; :meth:`SavePoints.load` checks the digest again, which
catches a file damaged later on the disk.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import torch

from pipeline.io import atomic_write

INDEX = "index.json"


class CheckpointError(RuntimeError):
    """A checkpoint could not be written, read, or verified; the message names the file."""


def _write(obj: Any, f) -> None:
    """Serialise ``obj`` into the open binary file ``f`` (a seam for the tests)."""
    torch.save(obj, f)


def _read(path: Path, map_location) -> Any:
    # weights_only: a checkpoint is data (tensors, numbers, strings, containers), never code.
    return torch.load(path, map_location=map_location, weights_only=True)


def save(path: str | Path, bundle: dict[str, Any]) -> str:
    """Write ``bundle`` (state dicts, numbers, strings) to ``path`` atomically and verified.

    Returns the file's SHA-256. Raises :class:`CheckpointError` if the written file does not
    read back equal to ``bundle``; then, as on any error, ``path`` keeps its old content.
    """
    path = Path(path)
    digest: list[str] = []

    def write_and_verify(tmp: str) -> None:
        with open(tmp, "wb") as f:
            _write(bundle, f)
            f.flush()
            os.fsync(f.fileno())
        try:
            back = _read(Path(tmp), "cpu")
        except Exception as e:
            raise CheckpointError(
                f"{path}: the checkpoint just written does not read back "
                f"({type(e).__name__}: {e}); the previous file is kept"
            ) from e
        where = _difference(bundle, back)
        if where is not None:
            raise CheckpointError(
                f"{path}: the checkpoint just written differs from the model at {where}; "
                "the previous file is kept"
            )
        digest.append(sha256(tmp))

    atomic_write(path, write_and_verify)
    _fsync_dir(path.parent)  # makes the rename itself durable
    return digest[0]


def load(path: str | Path, map_location="cpu", expected_sha256: str | None = None) -> Any:
    """Read a checkpoint written by :func:`save`; :class:`CheckpointError` naming the file if
    it is missing, unreadable, or (with ``expected_sha256``) not the file that was saved."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if expected_sha256 is not None:
        got = sha256(path)
        if got != expected_sha256:
            raise CheckpointError(
                f"{path}: SHA-256 {got[:12]}... is not the saved {expected_sha256[:12]}...: "
                "the file changed after it was saved"
            )
    try:
        return _read(path, map_location)
    except Exception as e:
        raise CheckpointError(f"{path}: cannot read checkpoint ({type(e).__name__}: {e})") from e


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class SavePoints:
    """A run's save points in directory ``root``: one verified file each, and an index.

    ``save_point_<samples>.pt`` holds the bundle saved after ``samples`` training samples;
    ``index.json`` lists them (file, samples, sha256 and any ``extra`` values such as the
    evaluation scores) and names ``last_good``.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def index_path(self) -> Path:
        return self.root / INDEX

    def index(self) -> dict[str, Any]:
        """The index; an empty one if none was written yet."""
        if not self.index_path.exists():
            return {"last_good": None, "save_points": []}
        try:
            with open(self.index_path) as f:
                index = json.load(f)
            if not isinstance(index.get("save_points"), list):
                raise ValueError("no 'save_points' list")
        except (OSError, ValueError) as e:
            raise CheckpointError(f"{self.index_path}: unreadable save-point index ({e})") from e
        return index

    def save(self, samples: int, bundle: dict[str, Any], extra: dict | None = None) -> Path:
        """Save ``bundle`` as the save point after ``samples`` samples; then, and only then,
        record it in the index as ``last_good``. Returns the checkpoint's path."""
        name = f"save_point_{int(samples):010d}.pt"
        digest = save(self.root / name, bundle)
        index = self.index()
        entry = {"file": name, "samples": int(samples), "sha256": digest, **(extra or {})}
        points = [p for p in index["save_points"] if p["file"] != name] + [entry]
        points.sort(key=lambda p: p["samples"])
        _write_json_durably(self.index_path, {"last_good": name, "save_points": points})
        return self.root / name

    def load(self, samples: int | None = None, map_location="cpu") -> Any:
        """The bundle of save point ``samples`` (default: ``last_good``), digest checked."""
        index = self.index()
        if samples is None:
            if index["last_good"] is None:
                raise CheckpointError(f"{self.index_path}: no save point recorded yet")
            entry = next(p for p in index["save_points"] if p["file"] == index["last_good"])
        else:
            found = [p for p in index["save_points"] if p["samples"] == samples]
            if not found:
                have = [p["samples"] for p in index["save_points"]]
                raise CheckpointError(f"{self.index_path}: no save point at {samples}; has {have}")
            entry = found[0]
        return load(self.root / entry["file"], map_location, expected_sha256=entry["sha256"])

    def verify(self) -> dict[str, str | None]:
        """Check every indexed save point: file name -> None if good, else what is wrong."""
        report: dict[str, str | None] = {}
        for p in self.index()["save_points"]:
            try:
                load(self.root / p["file"], expected_sha256=p["sha256"])
                report[p["file"]] = None
            except CheckpointError as e:
                report[p["file"]] = str(e)
        return report


def _difference(a: Any, b: Any, where: str = "bundle") -> str | None:
    """Where ``b`` differs from ``a`` (a path like ``bundle['q_network']['layers.0.weight']``)
    or None if they are equal: tensors bit for bit, containers item by item."""
    if isinstance(a, torch.Tensor):
        ok = (
            isinstance(b, torch.Tensor)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and torch.equal(a.detach().cpu(), b.detach().cpu())
        )
        return None if ok else where
    if isinstance(a, dict):
        if not isinstance(b, dict) or set(a) != set(b):
            return where
        for k in a:
            d = _difference(a[k], b[k], f"{where}[{k!r}]")
            if d is not None:
                return d
        return None
    if isinstance(a, list | tuple):
        if not isinstance(b, list | tuple) or len(a) != len(b):
            return where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = _difference(x, y, f"{where}[{i}]")
            if d is not None:
                return d
        return None
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    return None if a == b and type(a) is type(b) else where


def _write_json_durably(path: Path, data: Any) -> None:
    def write(tmp: str) -> None:
        with open(tmp, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())

    atomic_write(path, write)
    _fsync_dir(path.parent)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. a platform whose directories cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
