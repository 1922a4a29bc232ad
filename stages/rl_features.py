"""dvc stage ``rl_features``: the motion-feature DQN with three incentives (thesis 3.5)."""

import sys

from stages import _rl_stage


def main(argv=None) -> int:
    """Command line: ``python -m stages.rl_features [--params FILE] [--root DIR]``."""
    return _rl_stage.main("features", argv)


if __name__ == "__main__":
    sys.exit(main())
