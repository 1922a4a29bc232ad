"""dvc stage ``rl_image``: the image-based DQN of thesis section 3.4 (Figure 3.3)."""

import sys

from pipeline.rl.experiments import image_dqn
from stages._rl_stage import main

if __name__ == "__main__":
    sys.exit(main("image", image_dqn))
