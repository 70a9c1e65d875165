"""What every camnet process shell shares: stop on SIGINT/SIGTERM, die with
the launcher, log lines with a name, Zenoh subscriptions that only enqueue,
and a guard that keeps a bad message out of the loop."""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from typing import Any

PR_SET_PDEATHSIG = 1
LAUNCHER_PID_ENV = "CAMNET_LAUNCHER_PID"


def stop_event(death_signal: int = signal.SIGTERM) -> threading.Event:
    """An event set by SIGINT or SIGTERM, or when the launcher dies.

    On Linux the kernel also sends `death_signal` when the parent dies:
    SIGKILL for processes that hold no data (agents, world), which also ends
    one that is frozen (SIGSTOP) and could never act on a SIGTERM.
    """
    stop = threading.Event()

    def handler(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, death_signal)
    except (OSError, AttributeError):
        pass
    # The launcher passes its pid: if it died before prctl above was armed,
    # the parent is already someone else.
    parent = int(os.environ.get(LAUNCHER_PID_ENV, os.getppid()))

    def watch_parent() -> None:
        while not stop.is_set():
            if os.getppid() != parent:
                if death_signal == signal.SIGKILL:
                    os.kill(os.getpid(), signal.SIGKILL)
                stop.set()
            time.sleep(0.5)

    threading.Thread(target=watch_parent, daemon=True).start()
    return stop


def log(name: str, text: str) -> None:
    print(f"{time.strftime('%H:%M:%S')} [{name}] {text}", file=sys.stderr, flush=True)


def subscribe_into(session: Any, key: str, inbox: Any, tag: str) -> Any:
    """Subscribe `key`; each sample's (tag, key, payload bytes) goes to `inbox`
    (a queue.Queue). The callback only enqueues: the process's own loop does
    the work, never a Zenoh thread."""

    def on_sample(sample: Any) -> None:
        inbox.put((tag, str(sample.key_expr), sample.payload.to_bytes()))

    return session.declare_subscriber(key, on_sample)


def watch_liveliness(session: Any, key: str, inbox: Any) -> Any:
    """Liveliness tokens under `key`: ('alive', key, b'+') on join, b'-' on leave."""
    import zenoh

    def on_sample(sample: Any) -> None:
        joined = sample.kind == zenoh.SampleKind.PUT
        inbox.put(("alive", str(sample.key_expr), b"+" if joined else b"-"))

    return session.liveliness().declare_subscriber(key, on_sample, history=True)


def drain(inbox: Any, guard: Any, handle: Any) -> None:
    """Handle every message queued in `inbox` now, each through `guard`."""
    import queue

    while True:
        try:
            guard(handle, *inbox.get_nowait())
        except queue.Empty:
            return


HANDLER_FAULTS = (ValueError, TypeError, KeyError, IndexError, OverflowError, ArithmeticError)


class Guard:
    """Runs one message's handling; a fault that a validated message still
    sets off is counted (in the process's DropCounter, as 'handler') and
    logged the first few times, never raised into the process's loop."""

    def __init__(self, name: str, drops: Any, log_first: int = 5) -> None:
        self.name, self.drops, self.log_first = name, drops, log_first

    def __call__(self, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except HANDLER_FAULTS as err:
            self.drops.count("handler")
            if self.drops.by_reason["handler"] <= self.log_first:
                log(self.name, f"dropped a message its handler could not use: {type(err).__name__}: {err}")
            return None
