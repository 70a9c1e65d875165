"""What every camnet process shell shares: stop on SIGINT/SIGTERM, die with
the launcher, log lines with a name, Zenoh subscriptions that only enqueue,
and a guard that keeps a bad message out of the loop."""

from __future__ import annotations

import ctypes
import logging
import os
import queue
import shutil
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


NOTE = 25  # between INFO and WARNING: what `camnet -q` still shows (where to look, how the run ended)
logging.addLevelName(NOTE, "NOTE")
LOG_LEVEL_ENV = "CAMNET_LOG_LEVEL"  # DEBUG (`camnet -v`, inherited by every child) or INFO (default)


class _Format(logging.Formatter):
    """`HH:MM:SS [world] text`, as camnet's logs have always read; a warning
    or an error says so."""

    def format(self, record: logging.LogRecord) -> str:
        name = record.name.removeprefix("camnet.")
        level = "" if record.levelno == logging.INFO else f"{record.levelname}: "
        return f"{self.formatTime(record, '%H:%M:%S')} [{name}] {level}{record.getMessage()}"


class StatusBar:
    """A line kept at the bottom of a terminal and redrawn in place; every
    line camnet logs to the console is printed above it (the bar is taken
    down, the line written, the bar put back). Only for a terminal: `open`
    gives None where stdout is a pipe or a file, or TERM is dumb."""

    def __init__(self, stream: Any) -> None:
        self.stream, self.text, self.lock = stream, "", threading.RLock()

    @classmethod
    def open(cls, stream: Any = None) -> StatusBar | None:
        global _bar
        stream = stream or sys.stdout
        if not (hasattr(stream, "isatty") and stream.isatty()) or os.environ.get("TERM") == "dumb":
            return None
        _bar = cls(stream)
        return _bar

    def show(self, text: str) -> None:
        width = shutil.get_terminal_size().columns - 1  # a line that wraps could not be redrawn in place
        with self.lock:
            self.text = text if len(text) <= width else text[:max(0, width - 3)] + "..."
            self.draw()

    def draw(self) -> None:
        self.stream.write("\r\x1b[2K" + self.text)
        self.stream.flush()

    def hide(self) -> None:
        self.stream.write("\r\x1b[2K")
        self.stream.flush()

    def close(self) -> None:
        """Take the bar down for good (the terminal's last line left empty)."""
        global _bar
        with self.lock:
            self.hide()
            if _bar is self:
                _bar = None


_bar: StatusBar | None = None  # the terminal's status bar while one is up


class _Console(logging.StreamHandler):  # type: ignore[type-arg]
    """sys.stderr (or stdout) as it is when a line is written, not as it was
    when logging was set up (a test's capture, a redirected stream); above
    the status bar, where one is up."""

    def __init__(self, out: bool = False) -> None:
        super().__init__()
        self.out = out

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stdout if self.out else sys.stderr
        bar = _bar
        if bar is None:
            super().emit(record)
            return
        with bar.lock:
            bar.hide()
            super().emit(record)
            self.stream.flush()
            bar.draw()


def configure_logging(level: str | None = None, log_file: str | None = None, quiet: bool = False) -> None:
    """The process's camnet loggers, once: stderr at `level` (else
    $CAMNET_LOG_LEVEL, else INFO), and `log_file` if given; the command's
    own lines (`say`) on stdout. `quiet` (`camnet -q`) leaves the terminal
    only NOTE and above; the log file, and every child's log (its stderr
    is its file in logs/), keep the routine lines."""
    root = logging.getLogger("camnet")
    if root.handlers:
        return
    name = (level or os.environ.get(LOG_LEVEL_ENV) or "INFO").upper()
    root.setLevel(logging.getLevelNamesMapping().get(name, logging.INFO))
    handler = _Console()
    handler.setFormatter(_Format())
    if quiet:
        handler.setLevel(NOTE)
    root.addHandler(handler)
    if log_file:
        file_handler = logging.FileHandler(log_file)
        file_handler.setFormatter(_Format())
        root.addHandler(file_handler)
    root.propagate = False
    terminal = logging.getLogger(TERMINAL)  # what the camnet command tells the person running it (stdout)
    out = _Console(out=True)
    out.setFormatter(logging.Formatter("camnet: %(message)s"))
    if quiet:
        out.setLevel(NOTE)
    terminal.addHandler(out)
    if log_file:
        terminal.addHandler(root.handlers[-1])
    terminal.propagate = False


TERMINAL = "camnet.launcher"  # the camnet command's own lines (the launcher's, under `camnet up`)


def terminal_quiet() -> bool:
    """Whether the terminal is left only NOTE and above (`camnet -q`)."""
    return any(isinstance(h, _Console) and h.level >= NOTE for h in logging.getLogger(TERMINAL).handlers)


def say(text: str, level: int = logging.INFO) -> None:
    """A line for the person at the terminal (`camnet: ...` on stdout);
    below the log level (`camnet -q`) left out; a warning always shown."""
    configure_logging()
    logging.getLogger(TERMINAL).log(level, text)


def log(name: str, text: str, level: int = logging.INFO) -> None:
    """A line of process `name`'s log (logs/<process>.log under `camnet up`)."""
    configure_logging()
    logging.getLogger(f"camnet.{name}").log(level, text)


class Inbox(queue.Queue):  # type: ignore[type-arg]
    """A process's queue of (tag, key, payload) from its Zenoh callbacks,
    bounded: past `limit` items a message is dropped and counted
    (`inbox_full` in `drops`), so a flood cannot grow the process without
    end. Liveliness changes are always taken (a lost one would hide a robot
    that is gone)."""

    def __init__(self, drops: Any, limit: int = 20_000) -> None:
        super().__init__()
        self.drops, self.limit = drops, limit

    def offer(self, item: tuple[str, str, bytes]) -> None:
        if item[0] != "alive" and self.qsize() >= self.limit:
            self.drops.count("inbox_full")
            return
        self.put(item)


def _putter(inbox: Any) -> Any:
    """How a Zenoh callback hands `inbox` an item: an Inbox's bounded offer, a queue's put (chosen once)."""
    return inbox.offer if isinstance(inbox, Inbox) else inbox.put


def subscribe_into(session: Any, key: str, inbox: Any, tag: str) -> Any:
    """Subscribe `key`; each sample's (tag, key, payload bytes) goes to `inbox`
    (an Inbox, or any queue.Queue). The callback only enqueues: the process's
    own loop does the work, never a Zenoh thread."""

    put = _putter(inbox)

    def on_sample(sample: Any) -> None:
        put((tag, str(sample.key_expr), sample.payload.to_bytes()))

    return session.declare_subscriber(key, on_sample)


def subscribe_stamped(session: Any, key: str, inbox: Any, tag: str) -> Any:
    """As `subscribe_into`, with the sample's arrival (time.monotonic(), as
    text) in place of its key: for a message whose age matters (a clock
    beacon), not when the loop gets to it."""

    put = _putter(inbox)

    def on_sample(sample: Any) -> None:
        put((tag, repr(time.monotonic()), sample.payload.to_bytes()))

    return session.declare_subscriber(key, on_sample)


def watch_liveliness(session: Any, key: str, inbox: Any) -> Any:
    """Liveliness tokens under `key`: ('alive', key, b'+') on join, b'-' on leave."""
    import zenoh

    put = _putter(inbox)

    def on_sample(sample: Any) -> None:
        joined = sample.kind == zenoh.SampleKind.PUT
        put(("alive", str(sample.key_expr), b"+" if joined else b"-"))

    return session.liveliness().declare_subscriber(key, on_sample, history=True)


def drain(inbox: Any, guard: Any, handle: Any) -> Any:
    """Handle every message queued in `inbox` now, each through `guard`; the first answer a handler gives
    that is not None (an agent's reason to exit) ends it and is returned."""
    import queue

    while True:
        try:
            item = inbox.get_nowait()
        except queue.Empty:
            return None
        why = guard(handle, *item)
        if why is not None:
            return why


# A resource error too (an input that asks for an array bigger than memory): one message's, not the process's
HANDLER_FAULTS = (ValueError, TypeError, KeyError, IndexError, OverflowError, ArithmeticError, MemoryError,
                  RecursionError)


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
                log(self.name, f"dropped a message its handler could not use: {type(err).__name__}: {err}",
                    logging.WARNING)
            return None
