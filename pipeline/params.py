"""Reading one section of ``params.yaml`` into a pydantic model, with errors that name the
file and the key (``simulate.games_per_playfield``) and say what is wrong and what is allowed.

Strict on both levels: a top-level section that no stage or rig command reads is refused
(``pcaa:`` would otherwise leave the pca stage on its defaults), and so is an unknown key
inside a section (the models forbid extras); both with a "did you mean" when a known name is
close.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)

#: Every top-level section of params.yaml, and who reads it: the one list the check of
#: unknown sections knows. A new section is added here with the code that reads it.
SECTIONS: dict[str, str] = {
    "simulate": "stage simulate",
    "sim": "stage simulate (the physics step)",
    "rl": "stages rl_features, rl_image, rl_modular, rl_peer",
    "calibrate": "stage calibrate",
    "loop": "the loop profile (pipeline/profile.py): the chapter-5 stages and every rig command",
    "collect": "stage collect, rig collect",
    "camera": "the synthetic camera: stages background, tracking, collect; rig --render",
    "pca": "stage pca",
    "tune": "stage tune",
    "train": "stages train, evaluate",
    "evaluate": "stage evaluate",
    "background": "stages background, tracking; rig background",
    "tracking": "stage tracking",
    "learned_tracker": "stage learned_tracker",
}


def closest(name, known) -> str | None:
    """The known name ``name`` was most likely meant to be (difflib's closest), or None."""
    known = [str(k) for k in known]
    close = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
    if not close:
        # A case slip (RL, Pca) is no typo difflib scores as close.
        close = [k for k in known if k.lower() == str(name).lower()][:1]
    return close[0] if close else None


def did_you_mean(name, known) -> str:
    """`` (did you mean 'x'?)`` for the known name closest to ``name``, or ``""``."""
    close = closest(name, known)
    return f" (did you mean '{close}'?)" if close else ""


def check_sections(raw: dict, path: str | Path) -> None:
    """Refuse a top-level section of ``raw`` that nothing reads."""
    for name in raw:
        if name not in SECTIONS:
            raise ValueError(
                f"{path}: unknown section '{name}'{did_you_mean(name, SECTIONS)}; "
                f"the sections are {sorted(SECTIONS)}"
            )


class DuplicateKeyError(yaml.YAMLError):
    """A mapping of a YAML file that names one key twice (YAML's own loaders keep the later
    value without a word); the message names the key and both lines."""


class UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping (``camera_hz: 50`` and,
    further down, ``camera_hz: 100``): which one was meant is the writer's to say."""

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # `<<: *anchor` merges keys that the mapping's own may override
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: SafeLoader's own error says so
                break
            if first is not None:
                where = f"line {line}" if first == line else f"lines {first} and {line}"
                raise DuplicateKeyError(
                    f"key '{key}' is given twice, at {where} (the later would silently win): "
                    "keep one"
                )
            seen[key] = line
        return super().construct_mapping(node, deep=deep)


def load_yaml(data: bytes | str):
    """``data`` parsed as YAML safely (yaml.safe_load), a key given twice in one mapping
    refused (:class:`DuplicateKeyError`)."""
    return yaml.load(data, Loader=UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass


def check_regular_file(path: Path, what: str) -> None:
    """Refuse a ``path`` that exists but is no regular file (a FIFO, a device, a socket): a
    read of it would block forever or never end."""
    import stat

    try:
        mode = path.stat().st_mode
    except OSError:
        return  # missing or unreadable: the read says which
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        kind = "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
        raise ValueError(f"{path}: is {kind}, not a {what}: name the YAML file itself")


def read_params(path: str | Path) -> dict:
    """The top-level mapping of the YAML file ``path``; a ValueError names a file that is
    missing, not YAML, names a key twice, is not a mapping of sections, or has a section
    nothing reads."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a params file")
    check_regular_file(path, "params file")
    try:
        raw = load_yaml(path.read_bytes())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such params file") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the params file: {e.strerror}") from None
    except DuplicateKeyError as e:
        raise ValueError(f"{path}: {e}") from None
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML: {str(e).splitlines()[0]}") from None
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: must be a mapping of sections, got a {type(raw).__name__}")
    check_sections(raw, path)
    return raw


def validate(raw, key: str, model: type[M], source: str | Path) -> M:
    """``raw`` validated as ``model``; errors say ``source: key 'key.sub': problem`` in one
    line (:func:`problems_line`), an unknown key with the keys allowed there."""
    try:
        return model.model_validate(raw)
    except ValidationError as e:
        found = [([key, *loc], what) for loc, what in problems(model, e)]
        raise ValueError(problems_line(source, found)) from None


def problems_line(source, found) -> str:
    """``found`` (location parts, explanation) as one line: ``source: key 'a.b': what`` or,
    for several, ``source: 2 problems: key 'a': what; key 'b': what``."""
    parts = [f"key '{'.'.join(loc)}': {what}" if loc else what for loc, what in found]
    if len(parts) == 1:
        return f"{source}: {parts[0]}"
    return f"{source}: {len(parts)} problems: " + "; ".join(parts)


def problems(model: type[BaseModel], error: ValidationError, hidden=()) -> list:
    """(location parts, explanation) of each problem pydantic found in ``model``'s input.

    A misspelt key is ONE problem: the required key it was meant to be is not reported
    missing as well, since the "did you mean" names it."""
    errors = error.errors()
    meant = set()
    for err in errors:
        if err["type"] == "extra_forbidden":
            close = closest(err["loc"][-1], allowed_keys(model, err["loc"][:-1]))
            if close is not None:
                meant.add((*err["loc"][:-1], close))
    return [
        ([str(p) for p in err["loc"]], explain(model, err, hidden))
        for err in errors
        if not (err["type"] == "missing" and tuple(err["loc"]) in meant)
    ]


def explain(model: type[BaseModel], err: dict, hidden=()) -> str:
    """What a pydantic error of ``model`` means for the person who wrote the file: an unknown
    key names the allowed ones (and the closest; never those in ``hidden``), a bad value shows
    what was given."""
    if err["type"] == "extra_forbidden":
        allowed = [k for k in allowed_keys(model, err["loc"][:-1]) if k not in hidden]
        hint = did_you_mean(err["loc"][-1], allowed)
        return f"unknown key{hint}; allowed keys here: {allowed}"
    if err["type"] == "missing":
        return "required key is missing"
    if err["type"] in ("value_error", "assertion_error"):
        return err["msg"].removeprefix("Value error, ")
    return f"{err['msg']} (got {err.get('input')!r:.60})"


def allowed_keys(model: type[BaseModel], loc) -> list[str]:
    """The keys of the model found at pydantic error location ``loc`` under ``model``
    (mapping keys and list indices are stepped over); [] where no model is there."""
    for part in loc:
        if isinstance(part, int):
            continue
        field = model.model_fields.get(str(part))
        if field is None:
            continue  # dict[str, Model]: a key of the mapping; stay on the value model
        inner = _models_in(field.annotation)
        if not inner:
            return []
        model = inner[0]
    return sorted(model.model_fields)


def _models_in(ann) -> list[type[BaseModel]]:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    out = []
    for a in getattr(ann, "__args__", ()):
        out += _models_in(a)
    return out


def load_section(path: str | Path, key: str, model: type[M], required: bool = False) -> M:
    """Validate section ``key`` of the YAML file ``path`` (missing: all defaults, or an
    error when ``required``)."""
    if key not in SECTIONS:
        raise KeyError(f"section {key!r} is not in pipeline.params.SECTIONS: add it there")
    raw = read_params(path)
    if key not in raw and required:
        raise ValueError(f"{path}: section '{key}' is missing (see the project's params.yaml)")
    return validate(raw.get(key, {}), key, model, path)
