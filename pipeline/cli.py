"""What every command line of the project shares: refusals in one line."""

from __future__ import annotations

import argparse


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose refusals are one line (``prog: message (see prog --help)``),
    not the usage block: a bad flag reads like every other bad input. (argparse makes
    sub-command parsers of their parent's class: they refuse the same way.)"""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")
