"""A process that has imported what a robot's agent needs and forks one for
each agent `camnet up` starts, so a team of many shares one copy of numpy,
scipy, shapely, pydantic, zenoh and camnet (copy-on-write), and an agent is
up in milliseconds instead of the second of CPU its imports cost (issue 16:
a hundred agents spent about 20 s of both cores importing, and each held its
own 70 MiB).

    python -m camnet.forkserver        (started by the launcher; stdin and stdout are its pipes)

It forks before any Zenoh session exists (it opens none itself; each child
opens its own), from a single thread. The protocol is a JSON object per
line: the launcher sends {"id", "argv", "log", "module"} (the arguments of
`python -m module`, camnet.roles for an agent, and the log file for the
child's output), the server
answers {"id", "pid"} and, when the child ends, {"exit": pid, "rc"} (rc as
`subprocess` gives it: negative for a signal). A child gets a process group of
its own, as the launcher's other children do, and dies with the server
(its death signal), as the server dies with the launcher; the server ends
when its stdin closes, once its children are gone.

`ForkServer` is the launcher's side; `Forked` a child's handle, with the
part of `subprocess.Popen`'s interface the launcher uses.
"""

from __future__ import annotations

import ctypes
import gc
import json
import os
import queue
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from camnet.runtime.proc import LAUNCHER_PID_ENV, PR_SET_PDEATHSIG

PRELOAD = ("zenoh", "camnet.roles", "camnet.agents.process")  # and every scenario's config and robot side
# An agent runs at this niceness, below the world, the router, the monitor and the launcher: on a machine its
# team fills, the world's ticks and the router's deliveries come first (at 100 robots on 2 cores the world, one
# process among a hundred, ran at a third of the wall clock though it needed a tenth of a core)
AGENT_NICE = 5
START_TIMEOUT_S = 30.0  # the server's imports, on a machine busy with a starting team
FORK_TIMEOUT_S = 10.0


def _reply(obj: dict[str, Any]) -> None:
    os.write(1, (json.dumps(obj) + "\n").encode())  # unbuffered: nothing for a child to inherit and write again


def _child(argv: list[str], log: str, module: str, server: int) -> None:
    """In the forked child: its own process group, its log as stdout and
    stderr, the server's signal handling undone, then `python -m module
    argv` (camnet.roles: a role's main)."""
    rc = 1
    try:
        prctl = getattr(ctypes.CDLL(None, use_errno=True), "prctl", None)
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # dies with the server (an agent sets the same again)
        if os.getppid() != server:
            os._exit(1)  # the server died before the line above
        os.setpgid(0, 0)
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGINT, signal.SIGTERM, signal.SIGPIPE):
            signal.signal(sig, signal.SIG_DFL)
        out = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(out, 1)
        os.dup2(out, 2)
        os.closerange(3, 256)  # the server's pipes
        os.environ[LAUNCHER_PID_ENV] = str(server)  # the process whose death ends this one
        sys.argv = [f"python -m {module}", *argv]
        import random

        random.seed()
        if module == "camnet.roles":
            from camnet import roles

            os.nice(AGENT_NICE)

            rc = roles.main(argv)
        else:
            import runpy

            runpy.run_module(module, run_name="__main__", alter_sys=True)
            rc = 0
    except SystemExit as stop:
        rc = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
    except BaseException:  # noqa: BLE001 - whatever ends the child is written to its log
        import traceback

        traceback.print_exc()
        rc = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc if 0 <= rc < 256 else 1)


def serve() -> int:
    import importlib

    from camnet import registry

    launcher = int(os.environ.get(LAUNCHER_PID_ENV, os.getppid()))
    prctl = getattr(ctypes.CDLL(None, use_errno=True), "prctl", None)
    if prctl is not None:
        prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # a launcher killed outright takes the server, and so its children
    if os.getppid() != launcher:
        return 1  # the launcher died before the line above

    for name in PRELOAD:
        importlib.import_module(name)
    for module in registry.SCENARIOS.values():  # what an agent of any scenario imports
        importlib.import_module(module).SCENARIO.config_model()
        importlib.import_module(module + ".robot")
    gc.collect()
    gc.freeze()  # what is here now is never collected, so no child writes to its pages to look at it
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the terminal's Ctrl-C is the launcher's
    me = os.getpid()
    _reply({"ready": me})
    children: set[int] = set()
    buf = b""
    open_in = True
    while open_in or children:
        ready, _, _ = select.select([0, wake_r] if open_in else [wake_r], [], [], 0.5)
        if wake_r in ready:
            os.read(wake_r, 4096)
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            children.discard(pid)
            _reply({"exit": pid, "rc": -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)})
        if open_in and 0 in ready:
            chunk = os.read(0, 65536)
            if not chunk:
                open_in = False  # the launcher is done (or gone): end once the children are
                continue
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                req = json.loads(line)
                pid = os.fork()
                if pid == 0:
                    _child(req["argv"], req["log"], req.get("module", "camnet.roles"), me)
                try:
                    os.setpgid(pid, pid)  # as the child does: its group exists before the launcher hears its pid
                except OSError:
                    pass  # it has exec'd or exited already
                children.add(pid)
                _reply({"id": req["id"], "pid": pid})
    return 0


class Forked:
    """A child of the fork server, as the launcher handles a `Popen`."""

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid, self.args = pid, args
        self.returncode: int | None = None
        self._done = threading.Event()

    def _exited(self, rc: int) -> None:
        if self.returncode is None:
            self.returncode = rc
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class ForkServer:
    """The launcher's fork server: `start` it, `spawn` agents from it."""

    def __init__(self, log_path: Path, env: dict[str, str]) -> None:
        self.log_path, self.env = log_path, env
        self.proc: subprocess.Popen[bytes] | None = None
        self.children: dict[int, Forked] = {}
        self._replies: queue.Queue[dict[str, Any]] = queue.Queue()
        self._lock = threading.Lock()
        self._early: dict[int, int] = {}  # exits heard before their spawn took the pid (a child that died at once)
        self._next = 0

    def start(self) -> subprocess.Popen[bytes]:
        with self.log_path.open("ab") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", "camnet.forkserver"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=log, env=self.env, process_group=0)
        threading.Thread(target=self._read, daemon=True, name="forkserver").start()
        first = self._reply(START_TIMEOUT_S)
        if "ready" not in first:
            raise RuntimeError(f"the fork server said {first} instead of ready")
        return self.proc

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            msg = json.loads(line)
            if "exit" in msg:
                with self._lock:
                    child = self.children.pop(msg["exit"], None)
                    if child is None or child.returncode is not None:  # a child not yet handed out (a new
                        self._early[msg["exit"]] = int(msg["rc"])  # one that reused an old pid, or died at once)
                        child = None
                if child is not None:
                    child._exited(int(msg["rc"]))
            else:
                self._replies.put(msg)
        # the server is gone: its children died with it (their death signal), unheard
        with self._lock:
            for child in self.children.values():
                child._exited(-signal.SIGKILL)
            self.children.clear()
        self._replies.put({"gone": True})

    def _reply(self, timeout_s: float) -> dict[str, Any]:
        try:
            return self._replies.get(timeout=timeout_s)
        except queue.Empty:
            raise RuntimeError(f"the fork server did not answer within {timeout_s:.0f} s") from None

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def spawn(self, argv: list[str], log_path: Path, module: str = "camnet.roles") -> Forked:
        """A child running `python -m module argv`, its output appended to `log_path`."""
        assert self.proc is not None and self.proc.stdin is not None
        self._next += 1
        request = {"id": self._next, "argv": argv, "log": str(log_path), "module": module}
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        deadline = time.monotonic() + FORK_TIMEOUT_S
        while True:
            reply = self._reply(max(0.0, deadline - time.monotonic()))
            if reply.get("gone"):
                raise RuntimeError("the fork server exited")
            if reply.get("id") == self._next:
                break
        child = Forked(int(reply["pid"]), [module, *argv])
        with self._lock:
            self.children[child.pid] = child
            early = self._early.pop(child.pid, None)
        if early is not None:
            child._exited(early)
        return child

    def close(self) -> None:
        """No more children: the server ends once those it has are gone."""
        if self.proc is not None and self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.close()
            except OSError:
                pass


if __name__ == "__main__":
    raise SystemExit(serve())
