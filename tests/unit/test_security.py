"""A secured run's credentials and access-control list (runtime/security.py),
when a run is secured ([security]), and the mesh node's own checks on a
frame's sender and frame number (a replay)."""

from __future__ import annotations

import stat

import numpy as np
import pytest

from camnet.mesh import wire
from camnet.mesh.links import LinkParams
from camnet.mesh.node import MeshNode
from camnet.registry import load_config
from camnet.runtime import security

CONFIG = "configs/indoor_coverage.toml"


def test_credentials_are_private_per_identity_and_gone_at_the_end(tmp_path):
    folder = security.provision(tmp_path, ["r1", "r2"])
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    files = sorted(p.name for p in folder.iterdir())
    assert files == sorted(["agent-r1.json", "agent-r2.json", "world.json", "monitor.json", "operator.json",
                            "router.json", "users.txt", "run_id"])
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.iterdir())
    users = dict(line.split(":", 1) for line in (folder / "users.txt").read_text().splitlines())
    world = security.credentials(tmp_path, "world")
    assert world is not None and users[world.user] == world.password and "router" not in users
    assert world.ca_file is None  # no TLS asked
    assert len({p for p in users.values()}) == len(users)  # no two share a password
    with pytest.raises(PermissionError, match="no credentials for 'agent-r9'"):
        security.credentials(tmp_path, "agent-r9")
    security.forget(tmp_path)
    assert security.credentials(tmp_path, "world") is None  # an unsecured run: no credentials asked


@pytest.mark.parametrize("host", ["10.1.2.3", "camnet-base.local", "127.0.0.1"])
def test_tls_certificates_are_the_runs_own_and_name_the_routers_host(tmp_path, host):
    """security.tls: a CA made for the run (its key not kept) that signed
    the router's certificate for the endpoint's host, 127.0.0.1 and
    localhost; private files; every process is told to trust that CA."""
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec

    folder = security.provision(tmp_path, ["r1"], tls_host=host)
    assert {"ca.pem", "router.pem", "router.key"} <= {p.name for p in folder.iterdir()}
    assert not any("ca" in p.name and p.name.endswith(".key") for p in folder.iterdir())
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.iterdir())
    ca = x509.load_pem_x509_certificate((folder / "ca.pem").read_bytes())
    cert = x509.load_pem_x509_certificate((folder / "router.pem").read_bytes())
    cert.verify_directly_issued_by(ca)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    ips = {str(a) for a in san.get_values_for_type(x509.IPAddress)}
    dns = set(san.get_values_for_type(x509.DNSName))
    assert "127.0.0.1" in ips and "localhost" in dns
    try:
        assert str(ipaddress.ip_address(host)) in ips
    except ValueError:
        assert host in dns
    assert isinstance(cert.public_key(), ec.EllipticCurvePublicKey)
    (tmp_path / "other").mkdir()
    other = security.provision(tmp_path / "other", ["r1"], tls_host=host)
    assert (other / "ca.pem").read_bytes() != (folder / "ca.pem").read_bytes(), "each run its own CA"
    assert security.credentials(tmp_path, "agent-r1").ca_file == str(folder / "ca.pem")


def test_tls_needs_a_secured_run_and_is_on_by_default_beyond_loopback():
    cfg = load_config(CONFIG, {"zenoh.router_endpoint": "tcp/10.0.0.5:7447"})
    assert cfg.secured and cfg.tls
    assert not load_config(CONFIG, {"security.mode": "on"}).tls  # loopback: credentials, no TLS by default
    assert load_config(CONFIG, {"security.mode": "on", "security.tls": "on"}).tls
    assert not load_config(CONFIG, {"zenoh.router_endpoint": "tcp/10.0.0.5:7447", "security.tls": "off"}).tls
    with pytest.raises(ValueError, match="needs a secured run"):
        load_config(CONFIG, {"security.tls": "on"})
    with pytest.raises(ValueError, match="set security.tls"):
        load_config(CONFIG, {"zenoh.router_endpoint": "tls/10.0.0.5:7447"})


def test_the_acl_lets_each_identity_publish_only_its_own_keys():
    acl = security.access_control("RUN", ["r1", "r2"])
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}

    def may_put(who: str) -> set[str]:
        ids = [rid for p in acl["policies"] if who in p["subjects"] for rid in p["rules"]]
        return {k for rid in ids if "put" in rules[rid]["messages"] and "ingress" in rules[rid]["flows"]
                for k in rules[rid]["key_exprs"]}

    root = "camnet/RUN"
    assert may_put("agent-r1") == {f"{root}/air/r1", f"{root}/cmd/r1", f"{root}/telemetry/r1", f"{root}/exit/r1"}
    assert may_put("operator") == {f"{root}/ctl", f"{root}/event"}
    assert may_put("monitor") == set()
    assert {f"{root}/clock", f"{root}/roster", f"{root}/sense/*"} <= may_put("world")
    assert not any(k.endswith(("/clock", "/roster", "/ctl", "/event")) or "sense" in k or "/r2" in k
                   for k in may_put("agent-r1"))  # the event key is the world's and the operator's


@pytest.mark.parametrize(("overrides", "secured"), [
    ({}, False),
    ({"zenoh.router_endpoint": "tcp/127.0.0.1:7447"}, False),
    ({"zenoh.router_endpoint": "tcp/10.0.0.5:7447"}, True),
    ({"security.mode": "on"}, True),
    ({"security.mode": "off", "zenoh.router_endpoint": "tcp/10.0.0.5:7447"}, False),
])
def test_a_run_is_secured_by_default_when_its_router_listens_beyond_loopback(overrides, secured):
    assert load_config(CONFIG, overrides).secured is secured


def test_a_secured_run_takes_an_add_only_for_a_robot_with_credentials():
    cfg = load_config(CONFIG, {"security.mode": "on", "security.spare_ids": ["r4"], "mesh.slots": 5})
    assert cfg.credentialed_ids == ["r1", "r2", "r3", "r4"]
    cfg.check_request("add", "r4", ["at=1,1,1"])
    with pytest.raises(ValueError, match="r5 has no credentials in this secured run"):
        cfg.check_request("add", "r5", ["at=1,1,1"])


def node(own: str) -> MeshNode:
    node = MeshNode.create(own, ["r1", "r2", "r3"], selection="deterministic", slot_len=2, frame_s=0.3,
                           staleness_s=2.0, link=LinkParams(), seed=0)
    node.table.offer(own, 0.0, np.array([0.5, 0.5, 1.0]))
    return node


def frame(src: str, k: int) -> bytes:
    return wire.encode("air", src, 0.3 * k + 0.05, frame=k, entries=[[src, 0.3 * k, [1.0, 1.0, 1.0]]])


def test_a_frame_claiming_another_sender_or_repeating_a_frame_number_is_dropped():
    n = node("r3")
    n.receive(0.4, frame("r1", 1), "r1")
    n.receive(0.5, frame("r1", 1), "r1")  # the same frame again
    n.receive(0.5, frame("r2", 1), "r1")  # under r1's key, claiming r2
    n.receive(0.8, frame("r1", 2), "r1")
    n.deliver_due(1.0)
    assert n.stats.frames_heard == 2
    assert n.stats.wire_drops.by_reason == {"replayed": 1, "sender_mismatch": 1}


def test_certificates_of_your_own_are_used_instead_of_the_runs(tmp_path):
    """security.certificates: a folder with ca.pem, router.pem, router.key
    (say, your site's CA): checked at load (the key names what is missing),
    only for a TLS run, and copied into the run's secrets as they are."""
    own = tmp_path / "site-ca"
    own.mkdir()
    security.tls_certificates(own, "10.0.0.5")
    sets = {"zenoh.router_endpoint": "tcp/10.0.0.5:7447"}
    cfg = load_config(CONFIG, {**sets, "security.certificates": str(own)})
    run = tmp_path / "run"
    run.mkdir()
    folder = security.provision(run, cfg.credentialed_ids, "10.0.0.5", own)
    for name in ("ca.pem", "router.pem", "router.key"):
        assert (folder / name).read_bytes() == (own / name).read_bytes()
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o600
    (own / "router.key").unlink()
    with pytest.raises(ValueError, match="has no router.key"):
        load_config(CONFIG, {**sets, "security.certificates": str(own)})
    with pytest.raises(ValueError, match="are not TLS"):
        load_config(CONFIG, {**sets, "security.tls": "off", "security.certificates": str(folder)})
