"""How camnet processes reach each other: Zenoh session configs, and the
run's key expressions.

Zenoh's defaults bind every interface and find peers by multicast scouting;
camnet turns both off and uses explicit endpoints (127.0.0.1 unless a config
says otherwise), with a short transport lease so a frozen process is noticed
in about a second.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Sequence

import zenoh

from camnet.runtime.security import Credentials

# A client tries its router for this long before it gives up (Zenoh's default
# is one try): a router that is up but slow to accept, as on a loaded machine,
# is not a dead router.
CONNECT_TIMEOUT_MS = 5000
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
# The world takes a robot out only once its liveliness token has stayed gone this long while the world
# reached its router: a stall of the world's own session, or of the router, drops every token at once,
# and they come back as the sessions reconnect, within a client's longest retry period. [s wall]
LOSS_GRACE_S = CONNECT_RETRY["period_max_ms"] / 1000 + 0.5


def session_config(*, mode: str, endpoint: str, lease_ms: int = 1000,
                   connect_timeout_ms: int = CONNECT_TIMEOUT_MS, auth: Credentials | None = None,
                   users_file: str | None = None, acl: dict[str, object] | None = None,
                   tls_listen: tuple[str, str] | None = None, peers: Sequence[str] = (),
                   zenoh_file: str = "") -> zenoh.Config:
    """A router listens on `endpoint` and connects to `peers` (routers on
    other hosts, retried for as long as it runs); a client connects to
    `endpoint`, retrying for up to `connect_timeout_ms`. A secured run
    (runtime/security.py): `auth`, the session's user and password (and,
    TLS on, the run's certificate authority to trust); a router's
    `users_file` (the user-password dictionary it admits), `acl` (its
    access_control block) and `tls_listen` (its certificate's key and
    certificate files). `zenoh_file` (zenoh.config_file): a Zenoh config
    file to start from, whose settings stand where they differ from Zenoh's
    defaults; the mode and the endpoints are always these."""
    conf = zenoh.Config.from_file(zenoh_file) if zenoh_file else zenoh.Config()
    default = zenoh.Config() if zenoh_file else None

    def put(key: str, value: object) -> None:
        """camnet's setting, unless the user's file gave the key one of its own."""
        if default is None or conf.get_json(key) == default.get_json(key):
            conf.insert_json5(key, json.dumps(value))

    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint] if mode == "router" else []))
    conf.insert_json5("connect/endpoints", json.dumps(list(peers) if mode == "router" else [endpoint]))
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", False)
    if mode == "client":
        put("connect/timeout_ms", connect_timeout_ms)
        put("connect/retry", CONNECT_RETRY)
    elif peers:  # another host's router may be down or cut off for a while: keep trying
        put("connect/timeout_ms", -1)
        put("connect/exit_on_failure", False)
        put("connect/retry", CONNECT_RETRY)
    put("transport/link/tx/lease", lease_ms)
    put("transport/link/tx/keep_alive", 4)
    put("adminspace/enabled", False)
    if auth is not None or users_file is not None:
        usrpwd: dict[str, str] = {} if auth is None else {"user": auth.user, "password": auth.password}
        if users_file is not None:
            usrpwd["dictionary_file"] = users_file
        put("transport/auth/usrpwd", usrpwd)
    tls: dict[str, str] = {}
    if auth is not None and auth.ca_file is not None:
        tls["root_ca_certificate"] = auth.ca_file
    if tls_listen is not None:
        tls["listen_private_key"], tls["listen_certificate"] = tls_listen
    if tls:
        put("transport/link/tls", tls)
    if acl is not None:
        put("access_control", acl)
    return conf


# An agent's Zenoh runtime: its receive and transmit work on the one thread of the app pool, not threads of
# their own. A frame that arrives then wakes one thread instead of handing over between two; with a hundred
# agents on two cores that is a sixth to a third less of their CPU (benchmarks/bench_floor.py, issue 16).
# Read by Zenoh when a process opens its first session; a ZENOH_RUNTIME of the user's own stands.
AGENT_RUNTIME = "(rx: (handover: app), tx: (handover: app), app: (worker_threads: 1))"


def one_thread_runtime() -> None:
    """Before this process's first session: Zenoh's runtime on one thread (AGENT_RUNTIME)."""
    os.environ.setdefault("ZENOH_RUNTIME", AGENT_RUNTIME)


def open_client(endpoint: str, lease_ms: int, auth: Credentials | None = None, zenoh_file: str = "") -> zenoh.Session:
    """A client session to the run's router (use it in a `with` block)."""
    return zenoh.open(session_config(mode="client", endpoint=endpoint, lease_ms=lease_ms, auth=auth,
                                     zenoh_file=zenoh_file))


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that the kernel just handed out."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_loopback_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 with a port the kernel just handed out."""
    return f"tcp/127.0.0.1:{free_loopback_port()}"


def loopback_port_free(port: int) -> bool:
    """Nobody listens on 127.0.0.1:port (nor on every interface at it);
    connections of the past still in TIME_WAIT do not count."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def first_free_port(port: int, tries: int = 20) -> int | None:
    """`port`, or the first of the next `tries - 1` that is free on 127.0.0.1."""
    return next((p for p in range(port, min(port + tries, 65536)) if loopback_port_free(p)), None)


def endpoint_host_port(endpoint: str) -> tuple[str, int]:
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise ValueError(f"expected an endpoint like tcp/127.0.0.1:7447, got {endpoint!r}")
    return host, int(port)


class Keys:
    """Key expressions of one run, all under camnet/<run_id>/."""

    def __init__(self, run_id: str) -> None:
        self.root = f"camnet/{run_id}"
        self.clock = f"{self.root}/clock"
        self.air_all = f"{self.root}/air/*"
        self.cmd_all = f"{self.root}/cmd/*"
        self.telemetry_all = f"{self.root}/telemetry/*"
        self.exit_all = f"{self.root}/exit/*"
        self.world = f"{self.root}/world"
        self.event = f"{self.root}/event"
        self.ctl = f"{self.root}/ctl"
        self.roster = f"{self.root}/roster"
        self.vehicle = f"{self.root}/vehicle"
        self.alive_all = f"{self.root}/alive/**"

    def air(self, robot: str) -> str:
        return f"{self.root}/air/{robot}"

    def sense(self, robot: str) -> str:
        return f"{self.root}/sense/{robot}"

    def cmd(self, robot: str) -> str:
        return f"{self.root}/cmd/{robot}"

    def telemetry(self, robot: str) -> str:
        return f"{self.root}/telemetry/{robot}"

    def exit(self, robot: str) -> str:
        """Where a robot's agent says it is exiting (an event on a key of its own, so a secured run's
        access-control list lets each robot speak only for itself)."""
        return f"{self.root}/exit/{robot}"

    def alive(self, role: str, name: str = "") -> str:
        return f"{self.root}/alive/{role}" + (f"/{name}" if name else "")

    @staticmethod
    def parse_alive(key: str) -> tuple[str, str, int]:
        """(role, name, incarnation) of a liveliness key camnet/<run>/alive/<role>[/<name>[/<joined>]]
        (incarnation 0 where it has none)."""
        parts = key.split("/")
        name = parts[4] if len(parts) > 4 else ""
        incarnation = int(parts[5]) if len(parts) > 5 and parts[5].isdigit() else 0
        return parts[3], name, incarnation
