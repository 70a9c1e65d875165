"""The test tiers, by folder (see the README, Tests):

tests/unit/         pure functions and small classes against the papers' equations; no sockets, fast
tests/sim/          whole runs in one process (`camnet sim`, SimRun), no sockets
tests/integration/  real processes on loopback, scouting off, stopped with signals
tests/experiments/  the papers' experiments in their quick forms (`make test-experiments`)

Each test gets its tier's marker. Under pytest-xdist (`make test`), the
integration tests run one at a time on one worker (their processes keep
real time, and two such runs at once on two cores would starve each other),
while the other worker takes the in-process tests.
"""

import os
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("camnet", deadline=None, max_examples=60)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "camnet"))

TIERS = ("unit", "sim", "integration", "experiments")


def pytest_collection_modifyitems(config, items):
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier not in TIERS:
            continue
        item.add_marker(getattr(pytest.mark, "experiment" if tier == "experiments" else tier))
        if tier == "integration":
            item.add_marker(pytest.mark.xdist_group("processes"))
