"""The run's Zenoh router: a session opened in router mode (no zenohd needed),
listening on one endpoint and peering with the routers of other hosts
(`--connect`, retried for as long as it runs: docs/deployment.md); for a
secured run (`--secrets DIR`), it admits only the users of
DIR/users.txt and applies DIR/acl.json, and with DIR/router.key listens
with TLS (runtime/security.py)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from camnet.runtime.proc import log, stop_event
from camnet.runtime.security import folder_credentials


def run(endpoint: str, lease_ms: int, secrets: Path | None = None, peers: Sequence[str] = (),
        zenoh_file: str = "") -> int:
    import zenoh  # here, not at the top: `camnet router --help` (the CLI's parser) does without it

    from camnet.runtime.bus import session_config

    zenoh.try_init_log_from_env()  # RUST_LOG=info (or debug) puts Zenoh's own log lines in logs/router.log
    stop = stop_event()
    secured = {}
    if secrets is not None:
        secured = {"auth": folder_credentials(secrets, "router"),
                   "users_file": str(secrets / "users.txt"), "acl": json.loads((secrets / "acl.json").read_text())}
        if (secrets / "router.key").exists():
            secured["tls_listen"] = (str(secrets / "router.key"), str(secrets / "router.pem"))
    with zenoh.open(session_config(mode="router", endpoint=endpoint, lease_ms=lease_ms, peers=peers,
                                   zenoh_file=zenoh_file, **secured)):
        log("router", f"listening on {endpoint}" + (" (secured: credentials and an access-control list"
                                                    + (", TLS" if "tls_listen" in secured else "") + ")"
                                                    if secured else "")
            + (f"; peering with {', '.join(peers)}" if peers else ""))
        stop.wait()
    log("router", "stopped")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="camnet router", description="Run a camnet Zenoh router.")
    add_arguments(p)
    p.add_argument("--run-id", default="", help="the run it serves (for process listings)")
    p.add_argument("--secrets", type=Path, default=None, help="a secured run's secrets folder")
    a = p.parse_args(argv)
    return run(a.endpoint, a.lease_ms, a.secrets, a.connect, a.zenoh_config)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options `camnet router` and `python -m camnet.router` share."""
    p.add_argument("--listen", "--endpoint", dest="endpoint", default="tcp/127.0.0.1:7447",
                   help="where the router listens, tcp/ADDR:PORT (default tcp/127.0.0.1:7447, loopback only)")
    p.add_argument("--connect", action="append", default=[], metavar="tcp/ADDR:PORT",
                   help="a router on another host to peer with (repeatable; retried for as long as this one runs)")
    p.add_argument("--lease-ms", type=int, default=1000, help="the Zenoh transport lease (default 1000)")
    p.add_argument("--zenoh-config", default="", metavar="FILE",
                   help="a Zenoh config file (JSON5) to start from: TLS, user/password, interfaces")


if __name__ == "__main__":
    raise SystemExit(main())
