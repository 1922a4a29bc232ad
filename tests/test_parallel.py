"""Independent games in worker processes: same results, in task order, as a serial run."""

from __future__ import annotations

import math
import operator
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc)."""
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    parent[int(d)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                pass
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out.update(kids)
        todo.extend(kids)
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_sigterm_stops_the_workers_too():
    script = (
        "import time\n"
        "from pipeline.sim.parallel import run_parallel\n"
        "run_parallel(time.sleep, [120.0] * 4, processes=2)\n"
    )
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=root)
    try:
        deadline = time.monotonic() + 60
        while len(_descendants(proc.pid)) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)  # the forkserver and both workers, sleeping in their jobs
        kids = _descendants(proc.pid)
        assert len(kids) >= 3, kids
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 60
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if _alive(k)], "workers outlived a SIGTERM"
    finally:
        proc.kill()
