"""The test tiers, by folder (see docs/testing.md):

tests/unit/         pure functions and small classes against the papers' equations; no sockets, fast
tests/sim/          whole runs in one process (`camnet sim`, SimRun), no sockets
tests/integration/  real processes on loopback, scouting off, stopped with signals
tests/experiments/  the long tier (`make test-long`): the papers' experiments in their quick
                    forms, and the viewer in a real browser

Each test gets its tier's marker. The tests marked `realtime` (a team of
processes that must keep real time: late replies, start-up within a bound,
stopping within 5 s) share one pytest-xdist worker (an xdist group), so two
of them never run at once; `make test` runs the process tests in a step of
their own, after the computing ones.
"""

import os
from pathlib import Path

import pytest
from helpers import Run
from hypothesis import Phase, settings

settings.register_profile("camnet", deadline=None, max_examples=60)
# make mutate: a failing example is enough to kill a mutant, its shrinking (minutes) is not needed
settings.register_profile("mutate", deadline=None, max_examples=60, phases=[p for p in Phase if p != Phase.shrink])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "camnet"))

TIERS = ("unit", "sim", "integration", "experiments")


def pytest_collection_modifyitems(config, items):
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier not in TIERS:
            continue
        item.add_marker(getattr(pytest.mark, "experiment" if tier == "experiments" else tier))
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.xdist_group("realtime"))


@pytest.fixture
def start(tmp_path):
    """`camnet up` runs in the test's folder; every process of each is gone at the end."""
    runs: list[Run] = []

    def _start(*args: str, config: str = "configs/indoor_coverage.toml") -> Run:
        run = Run(tmp_path / f"runs{len(runs)}", *args, config=config)
        runs.append(run)
        return run

    yield _start
    for run in runs:
        if run.proc.poll() is None:
            run.kill_all()
            run.proc.wait()
        left = run.survivors()
        for p in left:
            p.kill()
        assert not left, f"processes left behind: {left}"
