"""dvc stage ``rl_peer``: our DQN against Stable-Baselines3's on the same env and budget."""

import sys

from pipeline.rl.experiments import peer_comparison
from stages._rl_stage import main

if __name__ == "__main__":
    sys.exit(main("peer", peer_comparison))
