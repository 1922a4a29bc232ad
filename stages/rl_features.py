"""dvc stage ``rl_features``: the motion-feature DQN with three incentives (thesis 3.5)."""

import sys

from pipeline.rl.experiments import feature_dqn
from stages._rl_stage import main

if __name__ == "__main__":
    sys.exit(main("features", feature_dqn))
