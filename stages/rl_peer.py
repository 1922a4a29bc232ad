"""dvc stage ``rl_peer``: our DQN against Stable-Baselines3's on the same env and budget."""

import sys

from stages import _rl_stage


def main(argv=None) -> int:
    """Command line: ``python -m stages.rl_peer [--params FILE] [--root DIR]``."""
    return _rl_stage.main("peer", argv)


if __name__ == "__main__":
    sys.exit(main())
