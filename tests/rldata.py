"""What the RL tests share: ``rl`` params that train every agent in a second or so."""

from __future__ import annotations

from pathlib import Path

import yaml

#: Tiny ``rl`` params over two seeds (a band, but no claim: a verdict needs three).
TINY = {
    "seeds": [3, 4],
    "image": {"samples": 400, "save_every": 200, "eval_games": 1},
    "features": {"samples": 400, "save_every": 200, "eval_games": 2},
    "modular": {"samples": 400, "save_every": 200, "eval_games": 1},
    "long_game_s": 2.0,
    "long_game_points": 2,
}


def rl_params(tmp_path: Path, **over) -> Path:
    """A params file in ``tmp_path`` with :data:`TINY`'s ``rl`` section, ``over`` merged in."""
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"rl": {**TINY, **over}}))
    return path
