"""`runtime.cores.map_cores`, which spreads an experiment's trials over the
cores (`camnet experiment nbv-*` in sim mode): results in the chunks'
order whatever order the workers finish in, a worker's progress reaching
the caller, a worker's error raised in the caller, and no worker left."""

from __future__ import annotations

import os
import time

import psutil
import pytest

from camnet.runtime.cores import map_cores


def square_all(chunk: list[int], report) -> list[int]:
    time.sleep(0.3 if chunk[0] == 0 else 0.0)  # the first chunk finishes last
    report(f"chunk {chunk[0]} in pid {os.getpid()}")
    return [x * x for x in chunk]


def fail_on_three(chunk: list[int], report) -> list[int]:
    if 3 in chunk:
        raise ValueError("three is not allowed")
    return chunk


def test_results_in_order_and_progress_from_each_worker():
    said: list[str] = []
    out = map_cores(square_all, [[0, 1], [2, 3], [4]], said.append, workers=2)
    assert out == [[0, 1], [4, 9], [16]]
    assert sorted(s.split(" in ")[0] for s in said) == ["chunk 0", "chunk 2", "chunk 4"]
    pids = {int(s.rsplit(" ", 1)[1]) for s in said}
    assert os.getpid() not in pids and len(pids) <= 2
    assert not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in pids)


def test_a_workers_error_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="three is not allowed"):
        map_cores(fail_on_three, [[1], [3], [5]], lambda s: None, workers=2)
    left = [c.cmdline() for c in psutil.Process().children(recursive=True) if c.status() != psutil.STATUS_ZOMBIE]
    # multiprocessing's resource tracker stays for the caller's lifetime (it ends with it): not a worker
    assert not [c for c in left if "resource_tracker" not in " ".join(c)], left


def test_one_chunk_runs_in_process():
    said: list[str] = []
    assert map_cores(square_all, [[5]], said.append) == [[25]]
    assert said == [f"chunk 5 in pid {os.getpid()}"]
