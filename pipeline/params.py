"""Reading one section of ``params.yaml`` into a pydantic model, with errors that name the
file and the key (``simulate.games_per_playfield``) and say what is wrong."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def load_section(path: str | Path, key: str, model: type[M]) -> M:
    """Validate section ``key`` of the YAML file ``path`` (missing: all defaults)."""
    raw = yaml.safe_load(Path(path).read_text()) or {}
    try:
        return model.model_validate(raw.get(key, {}))
    except ValidationError as e:
        lines = [f"{path}: {e.error_count()} problem(s) in section '{key}'"]
        for err in e.errors():
            where = ".".join([key, *(str(p) for p in err["loc"])])
            lines.append(f"  key '{where}': {err['msg']}")
        raise ValueError("\n".join(lines)) from None
