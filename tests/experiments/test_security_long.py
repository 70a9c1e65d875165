"""A secured run (issue 21, finding 2 and deliverable 2), over processes:
each spoof the finding made from a client with no credentials is tried
again, without credentials (it cannot connect at all) and with a robot's
own credentials (r1's: what a compromised robot could do); none takes
effect. A replayed frame and a frame that claims another sender are
dropped by the agents. About 30 s. A TLS run: only a client that trusts
the run's own certificate authority (and has credentials) gets in."""

from __future__ import annotations

import json
import re
import time

import pytest
import zenoh
from helpers import left_times, wait_until

from camnet import registry
from camnet.mesh import wire
from camnet.runtime.bus import Keys, session_config
from camnet.runtime.runfolder import read_events, read_metrics
from camnet.runtime.security import Credentials

pytestmark = pytest.mark.realtime


def test_a_secured_run_refuses_every_spoof(start):
    run = start("--duration", "40", "--set", "run.time_scale=2", "--set", "events=[]",
                "--set", 'security.mode="on"')
    run.wait_for(run.started, 60, "the world's clock")
    info = json.loads((run.run_dir / "run.json").read_text())
    endpoint, keys = info["endpoint"], Keys(info["run_id"])

    for auth in (None, Credentials("agent-r1", "not-its-password"), Credentials("mallory", "x")):
        with pytest.raises(zenoh.ZError):
            zenoh.open(session_config(mode="client", endpoint=endpoint, auth=auth, connect_timeout_ms=1500))

    codec = registry.get("coverage").codec()
    r1 = json.loads((run.run_dir / "secrets" / "agent-r1.json").read_text())
    heard: list[bytes] = []
    own = Credentials(r1["user"], r1["password"])
    with zenoh.open(session_config(mode="client", endpoint=endpoint, auth=own)) as s:
        sub = s.declare_subscriber(keys.air("r1"), lambda sample: heard.append(sample.payload.to_bytes()))
        wait_until(lambda: heard, 10, "r1's frames, read with r1's credentials")  # one to replay below
        false_state = [0.1, 0.1, 2.9]
        spoofs = {  # finding 2's spoofs, from a robot's own credentials
            keys.ctl: wire.encode("ctl", "mallory", 0.0, action="remove", robot="r2", args=[], request="x"),
            keys.air("r2"): wire.encode("air", "r2", 5.0, frame=10**6, entries=[["r2", 5.0, false_state]]),
            keys.cmd("r2"): codec.encode("cmd", "r2", 5.0, waypoint=false_state),
            keys.roster: wire.encode("roster", "world", 5.0, version=10**6, n_slots=3,
                                     members=[[0, "r1", 0, ""], [1, "mallory", 0, ""], [2, "r3", 0, ""]]),
            keys.clock: wire.encode("clock", "world", 5.0, running=False),
            keys.sense("r2"): codec.encode("sense", "world", 5.0, pose=[0.6, 0.4, 1e9]),
        }
        for key, data in spoofs.items():
            for _ in range(5):
                s.put(key, data)
        # on its own key: a frame claiming r2, and r1's own last frame again (a replay)
        s.put(keys.air("r1"), wire.encode("air", "r2", 5.0, frame=1, entries=[["r2", 5.0, false_state]]))
        assert heard, "r1's frames are readable with r1's credentials"
        for _ in range(3):
            s.put(keys.air("r1"), heard[0])
        sub.undeclare()
    assert run.finish(timeout_s=90) == 0, run.output
    assert "secured run: credentials for 3 robots" in run.output

    assert left_times(run.run_dir) == {}, "a spoofed remove, roster or sense took a robot out"
    exits = {e["robot"]: e["detail"] for e in read_events(run.run_dir) if e["action"] == "exit"}
    assert exits == {r: "world clock stopped" for r in ("r1", "r2", "r3")}, exits  # none left before the end
    world_log = (run.run_dir / "logs" / "world.log").read_text()
    assert "mallory" not in world_log
    xs = [v for t, src, name, v in read_metrics(run.run_dir) if src == "world" and name == "z_m/r2"] or [0.5]
    assert max(xs) < 3.1, "a spoofed sense or waypoint moved r2"
    stages = json.loads((run.run_dir / "summary.json").read_text())["stages"]
    assert stages[0]["H_end"] < 0.75 * stages[0]["H_start"], stages
    drops = {}
    for rid in ("r2", "r3"):
        line = re.search(r"exiting .* (\{[^}]*\}) bad", (run.run_dir / "logs" / f"agent-{rid}.log").read_text())
        drops[rid] = line.group(1) if line else ""
    # r2 drops the frame that claims to be its own unseen; r3 counts it
    assert "'sender_mismatch'" in drops["r3"] and all("'replayed': 3" in d for d in drops.values()), drops
    assert not (run.run_dir / "secrets").exists(), "the run's credentials outlive it"


def test_a_tls_run_admits_only_clients_that_trust_its_certificate_authority(start, tmp_path):
    """security.tls = "on" on loopback: the run's endpoint is tls/, its
    router's certificate is signed by a CA made for the run; a client with
    a robot's credentials gets nothing without that CA, or with another,
    or over plain TCP; with it, it hears the team's frames; the run
    completes with its stages converged as an unencrypted one does."""
    from cryptography import x509

    from camnet.runtime.security import tls_certificates

    run = start("--duration", "30", "--set", "run.time_scale=2", "--set", "events=[]",
                "--set", 'security.mode="on"', "--set", 'security.tls="on"')
    run.wait_for(run.started, 60, "the world's clock")
    info = json.loads((run.run_dir / "run.json").read_text())
    endpoint, keys = info["endpoint"], Keys(info["run_id"])
    assert endpoint.startswith("tls/127.0.0.1:"), endpoint
    secrets = run.run_dir / "secrets"
    cert = x509.load_pem_x509_certificate((secrets / "router.pem").read_bytes())
    ca = x509.load_pem_x509_certificate((secrets / "ca.pem").read_bytes())
    cert.verify_directly_issued_by(ca)  # the router's certificate is the run CA's
    assert not (secrets / "ca.key").exists(), "the CA's key is not kept"
    r1 = json.loads((secrets / "agent-r1.json").read_text())
    other = tmp_path / "other"
    other.mkdir()
    tls_certificates(other, "127.0.0.1")  # a CA of its own, like another run's
    for auth, where in ((Credentials(r1["user"], r1["password"]), endpoint),
                        (Credentials(r1["user"], r1["password"], str(other / "ca.pem")), endpoint),
                        (Credentials(r1["user"], r1["password"]), "tcp/" + endpoint.partition("/")[2])):
        with pytest.raises(zenoh.ZError):
            zenoh.open(session_config(mode="client", endpoint=where, auth=auth, connect_timeout_ms=1500))
    heard: list[bytes] = []
    trusted = Credentials(r1["user"], r1["password"], str(secrets / "ca.pem"))
    with zenoh.open(session_config(mode="client", endpoint=endpoint, auth=trusted)) as s:
        sub = s.declare_subscriber(keys.air("r2"), lambda sample: heard.append(sample.payload.to_bytes()))
        deadline = time.monotonic() + 10
        while not heard and time.monotonic() < deadline:
            time.sleep(0.1)
        sub.undeclare()
    assert heard, "with the run's CA and credentials, r2's frames arrive over TLS"
    assert run.finish(timeout_s=60) == 0, run.output
    assert "TLS links" in run.output
    assert not secrets.exists(), "the secrets (the router's key among them) are removed at the end"
