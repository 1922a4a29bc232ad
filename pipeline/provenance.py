"""Where an artefact came from: the checkout's commit and the params file's digest, for the
bundles and result files that must say what made them."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path


def git_commit(root: str | Path = ".") -> str:
    """The checkout's short commit, with ``-dirty`` for uncommitted changes to tracked
    files; "unknown" outside a git checkout."""

    def git(*args: str) -> str:
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True)
        if out.returncode != 0:
            raise OSError(out.stderr)
        return out.stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except OSError:
        return "unknown"
    return head + ("-dirty" if dirty else "")


def file_digest(path: str | Path) -> str | None:
    """A short sha256 of the file at ``path`` (None when it does not exist)."""
    path = Path(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else None
