"""Hosts for the multi-host tests: Linux network namespaces, each with one
interface on a bridge (in a namespace of its own), so that every host has
its own loopback, its own address on a shared link, and a cable that a test
can pull (`set_link`) without touching the machine's own network.

    with Hosts(["w", "a", "b"]) as hosts:       # 10.77.0.1, .2, .3
        proc = hosts.popen("a", [...], log)       # a command inside host a
        hosts.set_link("b", up=False)            # b's cable out

Every namespace made is deleted on exit, after every process inside it is
killed, also when the test fails; namespaces left by a test that was
itself killed are deleted by the next one (their owner's pid is gone).
Needs root and iproute2: `unavailable()` says why a machine cannot.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

_NO_CREDENTIALS = """
import sys, zenoh
from camnet.runtime.bus import session_config
try:
    zenoh.open(session_config(mode="client", endpoint="{endpoint}", connect_timeout_ms=1500))
except zenoh.ZError:
    sys.exit(3)
"""
PREFIX = "camnet-t"  # namespaces camnet-t<pid>-<host>; the bridge's is camnet-t<pid>-br
SUBNET = "10.77.0"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=check)


def unavailable() -> str | None:
    """Why this machine cannot make network namespaces (None: it can)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) to make network namespaces"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"{PREFIX}{os.getpid()}-probe"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"cannot make a network namespace here: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


def _namespaces() -> list[str]:
    out = _ip("netns", "list", check=False).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _kill_inside(ns: str) -> None:
    """SIGKILL every process in namespace `ns`, and wait until they are gone."""
    for _ in range(50):
        pids = [int(p) for p in _ip("netns", "pids", ns, check=False).stdout.split()]
        if not pids:
            return
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.1)


def _delete(ns: str) -> None:
    _kill_inside(ns)
    _ip("netns", "del", ns, check=False)


def clean_stale() -> None:
    """Delete the namespaces of earlier tests whose process is gone."""
    for ns in _namespaces():
        if not ns.startswith(PREFIX):
            continue
        owner = ns.removeprefix(PREFIX).split("-", 1)[0]
        if owner.isdigit() and not Path(f"/proc/{owner}").exists():
            _delete(ns)


class Hosts:
    """Namespaces for `names`, host k at 10.77.0.(k+1)/24 on one bridge."""

    def __init__(self, names: list[str]) -> None:
        self.names = list(names)
        self.tag = f"{PREFIX}{os.getpid()}"
        self.made: list[str] = []
        self.procs: list[subprocess.Popen[bytes]] = []

    def ns(self, host: str) -> str:
        return f"{self.tag}-{host}"

    def address(self, host: str) -> str:
        return f"{SUBNET}.{self.names.index(host) + 1}"

    def _veth(self, host: str, side: str) -> str:
        return f"v{os.getpid() % 100000}{host}{side}"[:15]

    def __enter__(self) -> Hosts:
        clean_stale()
        try:
            bridge = self.ns("br")
            _ip("netns", "add", bridge)
            self.made.append(bridge)
            _ip("-n", bridge, "link", "add", "br0", "type", "bridge")
            _ip("-n", bridge, "link", "set", "br0", "up")
            for host in self.names:
                ns, inner, outer = self.ns(host), self._veth(host, "h"), self._veth(host, "b")
                _ip("netns", "add", ns)
                self.made.append(ns)
                _ip("link", "add", inner, "type", "veth", "peer", "name", outer)
                _ip("link", "set", inner, "netns", ns)
                _ip("link", "set", outer, "netns", bridge)
                _ip("-n", bridge, "link", "set", outer, "master", "br0")
                _ip("-n", bridge, "link", "set", outer, "up")
                _ip("-n", ns, "link", "set", inner, "name", "eth0")
                _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
                _ip("-n", ns, "link", "set", "eth0", "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Every process started here killed, every namespace deleted (their veths go with them)."""
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        for ns in reversed(self.made):
            _delete(ns)
        self.made.clear()

    def popen(self, host: str, cmd: list[str], log: IO[bytes]) -> subprocess.Popen[bytes]:
        """`cmd` inside `host`, in a process group of its own, its output into `log`."""
        proc = subprocess.Popen(["ip", "netns", "exec", self.ns(host), *cmd], stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, process_group=0)
        self.procs.append(proc)
        return proc

    def run(self, host: str, cmd: list[str], timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
        """`cmd` inside `host` to its end."""
        return subprocess.run(["ip", "netns", "exec", self.ns(host), *cmd], capture_output=True, text=True,
                              timeout=timeout_s)

    def refuses_without_credentials(self, host: str, endpoint: str) -> subprocess.CompletedProcess[str]:
        """A Zenoh client inside `host` with no credentials opens `endpoint`:
        its return code is 3 where the router refused it."""
        return self.run(host, [sys.executable, "-c", _NO_CREDENTIALS.format(endpoint=endpoint)])

    def set_link(self, host: str, up: bool) -> None:
        """`host`'s cable to the bridge in (up) or out: its side of the veth on the bridge, up or down."""
        _ip("-n", self.ns("br"), "link", "set", self._veth(host, "b"), "up" if up else "down")

    def listening(self, host: str) -> set[str]:
        """The TCP addresses something listens on inside `host`: ADDR:PORT for IPv4, [HEX]:PORT for IPv6."""
        out = set()
        for table in ("tcp", "tcp6"):
            text = subprocess.run(["ip", "netns", "exec", self.ns(host), "cat", f"/proc/net/{table}"],
                                  capture_output=True, text=True, timeout=10, check=True).stdout
            for line in text.splitlines()[1:]:
                fields = line.split()
                if len(fields) > 3 and fields[3] == "0A":  # LISTEN
                    addr, port = fields[1].split(":")
                    if table == "tcp":
                        addr = ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
                    else:
                        addr = f"[{addr}]"
                    out.add(f"{addr}:{int(port, 16)}")
        return out
