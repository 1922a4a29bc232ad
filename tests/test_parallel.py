"""Independent games in worker processes: same results, in task order, as a serial run."""

from __future__ import annotations

import math
import operator

import pytest

from pipeline.sim.parallel import run_parallel, start_method
from pipeline.sim.scripted import GameTask, play_scripted_game


def test_start_method_is_never_plain_fork():
    assert start_method() in ("forkserver", "spawn")


def test_results_come_back_in_seed_order():
    # Workers can only call functions importable by name: stdlib ones keep the test fast.
    assert run_parallel(operator.neg, range(7), processes=2) == [-i for i in range(7)]
    assert run_parallel(int, ["10", "ff", "7"], processes=2, base=16) == [16, 255, 7]
    assert run_parallel(operator.neg, [], processes=2) == []


def test_a_failing_job_raises_here():
    with pytest.raises(ValueError):
        run_parallel(math.sqrt, [4.0, -1.0, 9.0], processes=2)


def test_parallel_games_equal_serial_games():
    tasks = [GameTask("default", seed=s, game=i, max_seconds=2.0) for i, s in enumerate([5, 6, 7])]
    par = run_parallel(play_scripted_game, tasks, processes=2)
    ser = run_parallel(play_scripted_game, tasks, processes=1)
    assert [r.task for r in par] == tasks
    assert [r.events for r in par] == [r.events for r in ser]
    assert [r.score for r in par] == [r.score for r in ser]
