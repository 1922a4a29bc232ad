"""Where an artefact came from: the checkout's commit, whether it was dirty, when it was made,
the params file's and the lock's digests, and the installed packages that differ from the lock.

An output that DVC hashes holds only what its inputs decide, so that the same commit gives
the same bytes (DESIGN: "outputs are bytes of their inputs"). What changes from run to run
(commit, dates, machine) therefore lies *beside* the hashed outputs: each stage writes
``datasets/provenance/<stage>.json`` (:func:`record_stage`), which is no DVC output and
git-ignored, and names the md5 of every output it describes, so a reader can tell whether it
still describes the bytes in the workspace (:func:`stale_outputs`).
"""

from __future__ import annotations

import hashlib
import platform
import re
import subprocess
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import yaml

from pipeline.io import write_json

#: The checkout this code runs from: its dvc.yaml names each stage's outputs, its lock the
#: versions the environment should have.
REPO = Path(__file__).resolve().parents[1]
LOCK = Path("requirements.lock")
PROVENANCE_DIR = Path("datasets/provenance")
#: Tracked files that the pipeline itself rewrites: a checkout is not "dirty" for them, or
#: every stage after the first of a ``dvc repro`` would say so (DVC writes dvc.lock as it goes).
PIPELINE_WRITES = ("dvc.lock",)
_COMMENT = re.compile(r"(^|\s)#.*$")
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def _git(root: Path, *args: str) -> str:
    out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise OSError(out.stderr)
    return out.stdout


def stage_outputs(stage: str, dvc_yaml: Path = REPO / "dvc.yaml") -> list[str]:
    """The outs, metrics and plots that ``dvc_yaml`` declares for ``stage`` (repository-
    relative paths; [] when the file or the stage is not there)."""
    try:
        doc = yaml.safe_load(dvc_yaml.read_text()) or {}
    except (OSError, yaml.YAMLError):
        return []
    spec = (doc.get("stages") or {}).get(stage) or {}
    paths = []
    for kind in ("outs", "metrics", "plots"):
        for entry in spec.get(kind) or []:
            paths.extend([entry] if isinstance(entry, str) else list(entry))
    return paths


def _all_outputs(dvc_yaml: Path) -> list[str]:
    try:
        stages = (yaml.safe_load(dvc_yaml.read_text()) or {}).get("stages") or {}
    except (OSError, yaml.YAMLError):
        return []
    return [p for name in stages for p in stage_outputs(name, dvc_yaml)]


def git_state(root: str | Path = REPO) -> dict:
    """The checkout's full commit and whether tracked files differ from it, leaving out what
    the pipeline itself rewrites (dvc.lock, the stages' git-tracked metrics and plots):
    ``{"commit", "dirty", "dirty_files"}`` (the first 20); commit None outside git."""
    root = Path(root)
    try:
        head = _git(root, "rev-parse", "HEAD").strip()
        status = _git(root, "status", "--porcelain", "-z", "--untracked-files=no")
    except OSError:
        return {"commit": None, "dirty": None, "dirty_files": []}
    written = [*PIPELINE_WRITES, *_all_outputs(root / "dvc.yaml")]
    changed = []
    entries = iter(status.split("\0"))
    for entry in entries:
        path = entry[3:]
        if entry[:1] in ("R", "C"):  # a rename or copy: its source path follows, unprefixed
            next(entries, None)
        if path and not any(path == w or path.startswith(w.rstrip("/") + "/") for w in written):
            changed.append(path)
    return {"commit": head, "dirty": bool(changed), "dirty_files": sorted(changed)[:20]}


def git_commit(root: str | Path = ".") -> str:
    """The checkout's short commit, with ``-dirty`` for uncommitted changes to tracked
    files other than the pipeline's own outputs; "unknown" outside a git checkout."""
    state = git_state(root)
    if state["commit"] is None:
        return "unknown"
    return state["commit"][:7] + ("-dirty" if state["dirty"] else "")


def file_digest(path: str | Path) -> str | None:
    """A short sha256 of the file at ``path`` (None when it does not exist)."""
    path = Path(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None


def normalise(name: str) -> str:
    """A distribution's name as PEP 503 compares them (``ruamel.yaml`` = ``ruamel-yaml``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: str | Path) -> dict[str, str]:
    """The exact versions of a hashed requirements lock (``name==version --hash=...``), by
    normalised name. A requirement that is not pinned with ``==`` is a ValueError naming the
    file and the line: a lock must leave nothing to the resolver."""
    path = Path(path)
    pins: dict[str, str] = {}
    logical, first = "", 0
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        text = _COMMENT.sub("", raw).strip()
        if not logical:
            first = number
        logical += " " + text.removesuffix("\\")
        if text.endswith("\\"):
            continue
        line, logical = logical.strip(), ""
        if not line or line.startswith("-"):  # options (--hash of an ended entry, -i, ...)
            continue
        match = _PIN.match(line)
        if not match:
            raise ValueError(
                f"{path}:{first}: {line.split()[0]!r} is not pinned with '==': "
                "run `make lock` to write the lock"
            )
        pins[normalise(match.group(1))] = match.group(2)
    return pins


def installed_versions() -> dict[str, str]:
    """Every distribution importable here, by normalised name, with its version."""
    found = {}
    for dist in metadata.distributions():
        name = dist.metadata["Name"]
        if name:  # a broken or half-removed install has no name: it is no package
            found.setdefault(normalise(name), dist.version)
    return found


def lock_mismatches(lock: dict[str, str], installed: dict[str, str]) -> list[str]:
    """What the environment has that ``lock`` does not say: one phrase per locked package
    that is missing or at another version."""
    out = []
    for name, version in sorted(lock.items()):
        have = installed.get(name)
        if have != version:
            out.append(f"{name} {have or 'missing'} (locked {version})")
    return out


def output_digest(path: Path) -> dict:
    """The md5 and size of a file; of a folder, the md5 of its sorted listing of
    ``relative-path md5`` lines, its size and file count; ``{"missing": True}`` if absent."""
    if path.is_file():
        return {"md5": _md5(path), "size": path.stat().st_size}
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
        listing = "".join(f"{p.relative_to(path).as_posix()} {_md5(p)}\n" for p in files)
        return {
            "md5": hashlib.md5(listing.encode()).hexdigest() + ".dir",
            "size": sum(p.stat().st_size for p in files),
            "nfiles": len(files),
        }
    return {"missing": True}


def _md5(path: Path) -> str:
    h = hashlib.md5()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def provenance_path(stage: str) -> Path:
    """Where stage ``stage`` records its provenance, relative to the stage's root."""
    return PROVENANCE_DIR / f"{stage}.json"


def _stamp(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def record_stage(
    stage: str,
    root: Path,
    started: datetime,
    params: Path | None = None,
    repo: Path = REPO,
) -> dict:
    """Write ``<root>/datasets/provenance/<stage>.json`` for a stage that has just written
    its outputs: the code's commit and dirty flag, start and end (UTC), Python and machine,
    the params file's and the lock's sha256, the locked packages that are missing or at
    another version here, and the digest of each output dvc.yaml declares. Returns it."""
    lock_file = repo / LOCK
    lock = read_lock(lock_file) if lock_file.is_file() else None
    record = {
        "stage": stage,
        **git_state(repo),
        "started": _stamp(started),
        "finished": _stamp(datetime.now(UTC)),
        "python": sys.version.split()[0],
        "machine": f"{platform.system()} {platform.machine()}",
        "params_sha256": file_digest(params) if params is not None else None,
        "lock_sha256": file_digest(lock_file),
        "lock_mismatches": None if lock is None else lock_mismatches(lock, installed_versions()),
        "outputs": {p: output_digest(root / p) for p in stage_outputs(stage, repo / "dvc.yaml")},
    }
    write_json(root / provenance_path(stage), record)
    return record


def stale_outputs(record: dict, root: Path) -> list[str]:
    """The outputs of a provenance ``record`` whose bytes under ``root`` are no longer the
    ones it describes (changed, made by a later run, or gone)."""
    return [p for p, d in record["outputs"].items() if output_digest(root / p) != d]
