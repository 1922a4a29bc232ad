"""dvc stage ``rl_image``: the image-based DQN of thesis section 3.4 (Figure 3.3)."""

import sys

from stages import _rl_stage


def main(argv=None) -> int:
    """Command line: ``python -m stages.rl_image [--params FILE] [--root DIR]``."""
    return _rl_stage.main("image", argv)


if __name__ == "__main__":
    sys.exit(main())
