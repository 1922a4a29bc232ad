"""dvc stage ``rl_modular``: cradle, shoot and direct agents, and modular vs direct (thesis 3.6)."""

import sys

from pipeline.rl.experiments import modular_vs_direct
from stages._rl_stage import main

if __name__ == "__main__":
    sys.exit(main("modular", modular_vs_direct))
