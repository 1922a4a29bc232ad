"""dvc stage ``rl_modular``: cradle, shoot and direct agents, and modular vs direct (thesis 3.6)."""

import sys

from stages import _rl_stage


def main(argv=None) -> int:
    """Command line: ``python -m stages.rl_modular [--params FILE] [--root DIR]``."""
    return _rl_stage.main("modular", argv)


if __name__ == "__main__":
    sys.exit(main())
