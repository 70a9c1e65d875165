"""Fixtures for the tests that start real processes."""

from __future__ import annotations

import pytest
from helpers import Run


@pytest.fixture
def start(tmp_path):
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
