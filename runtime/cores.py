"""An experiment's independent trials on every core this process may use.

`map_cores(fn, chunks, say)` runs fn(chunk, report) for each chunk in its
own worker process (spawned: no state of the caller's is inherited, and a
worker holds no Zenoh session or thread of the parent's) and returns the
results in the chunks' order. What a worker passes to `report` reaches
`say` in the calling process, as it happens. A worker's exception is
raised in the caller (chunks not started are cancelled, running ones finish
first); Ctrl-C stops the workers
too (they share the caller's process group). One chunk, or one core, runs
in process.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

C = TypeVar("C")
Report = Callable[[str], None]

_reports: Any = None  # a worker's queue to the caller (set by _start)


def cores() -> int:
    """How many cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _start(q: Any) -> None:
    global _reports
    _reports = q


def _report(text: str) -> None:
    _reports.put(text)


def _call(fn: Callable[[C, Report], Any], chunk: C) -> Any:
    return fn(chunk, _report)


def map_cores(fn: Callable[[C, Report], Any], chunks: Sequence[C], say: Report, *,
              workers: int | None = None) -> list[Any]:
    """[fn(chunk, report) for chunk in chunks], on up to `workers` processes
    (default: `cores()`); fn must be importable (a module's function or a
    partial of one)."""
    n = min(len(chunks), workers or cores())
    if n <= 1:
        return [fn(c, say) for c in chunks]
    ctx = mp.get_context("spawn")
    q = ctx.SimpleQueue()  # a put is written before the worker's result is: no report lost at the end
    with cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_start, initargs=(q,)) as pool:
        futures = [pool.submit(_call, fn, c) for c in chunks]
        try:
            pending = set(futures)
            while pending:
                _, pending = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_EXCEPTION)
                _drain(q, say)
                if any(f.done() and f.exception() is not None for f in futures):
                    break
            _drain(q, say)
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _drain(q: Any, say: Report) -> None:
    while not q.empty():
        say(q.get())
