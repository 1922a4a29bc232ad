"""Reading one section of ``params.yaml`` into a pydantic model, with errors that name the
file and the key (``simulate.games_per_playfield``) and say what is wrong."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def read_params(path: str | Path) -> dict:
    """The top-level mapping of the YAML file ``path``; a ValueError names a file that is
    missing, not YAML, or not a mapping of sections."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such params file") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: must be a mapping of sections, got a {type(raw).__name__}")
    return raw


def validate(raw, key: str, model: type[M], source: str | Path) -> M:
    """``raw`` validated as ``model``; errors say ``source: ... key 'key.sub': problem``."""
    try:
        return model.model_validate(raw)
    except ValidationError as e:
        lines = [f"{source}: {e.error_count()} problem(s) in section '{key}'"]
        for err in e.errors():
            where = ".".join([key, *(str(p) for p in err["loc"])])
            lines.append(f"  key '{where}': {err['msg']}")
        raise ValueError("\n".join(lines)) from None


def load_section(path: str | Path, key: str, model: type[M], required: bool = False) -> M:
    """Validate section ``key`` of the YAML file ``path`` (missing: all defaults, or an
    error when ``required``)."""
    raw = read_params(path)
    if key not in raw and required:
        raise ValueError(f"{path}: section '{key}' is missing (see the project's params.yaml)")
    return validate(raw.get(key, {}), key, model, path)
