"""The pieces of a run across hosts that need no network: which processes a
host places (`camnet up --only`), the Zenoh settings a host's sessions
take (camnet's, a user's file, peer routers), the config digest every host
must share, and a lost robot taken back when its agent is heard again."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from camnet import registry
from camnet.launcher import Placement
from camnet.runtime.bus import CONNECT_RETRY, session_config

CONFIG = "configs/indoor_coverage.toml"


def test_only_names_the_processes_a_host_starts():
    assert Placement.parse(None) == Placement() and Placement.parse("").owns("anyone")
    world = Placement.parse("world,monitor,router")
    assert (world.router, world.world, world.monitor) == (True, True, True) and not world.owns("r1")
    agents = Placement.parse("r1, r2")
    assert not (agents.router or agents.world or agents.monitor)
    assert agents.owns("r1") and agents.owns("r2") and not agents.owns("r3")
    assert Placement.parse("router,agents").owns("x9")  # every robot, also one added during the run
    assert agents.describe() == "the agents of r1, r2"
    for bad in ("r1,bad id", ",", "r1;r2"):
        with pytest.raises(ValueError, match="--only"):
            Placement.parse(bad)


def test_a_zenoh_file_sets_what_it_gives_and_camnet_the_rest_but_never_the_mode_or_endpoints(tmp_path):
    path = tmp_path / "zenoh.json5"
    # JSON5, as Zenoh's own files are: comments, unquoted keys, trailing commas
    path.write_text("""{
      // the user's own: a longer lease, credentials, and endpoints camnet must not take
      mode: "peer",
      listen: { endpoints: ["tcp/0.0.0.0:9999"] },
      transport: { link: { tx: { lease: 3000, } }, auth: { usrpwd: { user: "team", password: "pw" } } },
    }""")
    conf = session_config(mode="client", endpoint="tcp/127.0.0.1:7447", zenoh_file=str(path))
    get = lambda key: json.loads(conf.get_json(key))  # noqa: E731
    assert get("mode") == "client"
    assert get("listen/endpoints") == [] and get("connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get("transport/link/tx/lease") == 3000  # the file's
    assert get("transport/auth/usrpwd/user") == "team"
    assert get("transport/link/tx/keep_alive") == 4 and get("scouting/multicast/enabled") is False  # camnet's
    plain = session_config(mode="client", endpoint="tcp/127.0.0.1:7447")
    assert json.loads(plain.get_json("transport/link/tx/lease")) == 1000
    assert json.loads(plain.get_json("scouting/multicast/enabled")) is False


def test_a_router_listens_on_its_endpoint_only_and_retries_its_peers_for_ever():
    conf = session_config(mode="router", endpoint="tcp/10.0.0.1:7447", peers=["tcp/10.0.0.2:7447"])
    get = lambda key: json.loads(conf.get_json(key))  # noqa: E731
    assert get("listen/endpoints") == ["tcp/10.0.0.1:7447"]
    assert get("connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert get("connect/timeout_ms") == -1 and get("connect/exit_on_failure") is False
    assert get("connect/retry")["period_max_ms"] == CONNECT_RETRY["period_max_ms"]
    assert get("scouting/multicast/enabled") is False and get("scouting/gossip/enabled") is False
    alone = session_config(mode="router", endpoint="tcp/127.0.0.1:7447")
    assert json.loads(alone.get_json("connect/endpoints")) == []


def test_the_config_digest_ignores_only_what_each_host_sets_for_itself():
    base = registry.load_config(CONFIG)
    same = registry.load_config(CONFIG, {"zenoh.router_endpoint": "tcp/10.0.0.1:7447", "security.mode": "off",
                                         "zenoh.connect": ["tcp/10.0.0.2:7447"], "zenoh.lease_ms": 2000})
    assert same.digest() == base.digest()
    for key, value in [("run.seed", 2), ("mesh.link.loss", 0.2), ("run.time_scale", 1.0), ("events", [])]:
        assert registry.load_config(CONFIG, {key: value}).digest() != base.digest(), key


def test_endpoints_in_the_config_are_tcp_host_port():
    for key, value in [("zenoh.router_endpoint", "10.0.0.1:7447"), ("zenoh.connect", ["udp/10.0.0.1:7447"]),
                       ("zenoh.router_endpoint", "tcp/10.0.0.1")]:
        with pytest.raises(ValueError, match="give it as tcp/HOST:PORT"):
            registry.load_config(CONFIG, {key: value})
    with pytest.raises(ValueError, match="certificates come from a zenoh.config_file"):
        registry.load_config(CONFIG, {"zenoh.connect": ["tls/10.0.0.1:7447"]})
    with pytest.raises(ValueError, match="no such file"):
        registry.load_config(CONFIG, {"zenoh.config_file": "/nonexistent/zenoh.json5"})


def test_a_lost_robot_is_taken_back_where_it_was_and_a_vehicle_robot_is_not():
    from camnet.scenarios.coverage.world import CoverageWorld

    cfg = registry.load_config(CONFIG, {"events": []})
    side = CoverageWorld(cfg)
    side.on_reply("r2", {"waypoint": [1.0, 1.0, 1.5]})
    for _ in range(40):
        side.advance()
    where = side.world.bodies["r2"].pos_m.copy()
    assert side.remove("r2", "lost")[0].action == "left"
    first = side.readmit("r2")
    assert [n.action for n in first] == ["waiting"]  # its slot is held for the staleness bound
    while side.t_s < 2 * cfg.mesh.staleness_s + 1:
        added = side.observe().notices
        side.advance()
        if added:
            break
    assert [n.robot for n in added] == ["r2"] and added[0].action == "added"
    assert side.world.bodies["r2"].pos_m == pytest.approx(where)  # where it was, not its start
    assert not np.allclose(where, cfg.start_state(cfg.robots[1]))
    assert side.readmit("r2")[0].action == "refused"  # in the world already

    sitl = CoverageWorld(registry.load_config("configs/indoor_coverage_sitl.toml"),
                         vehicle_factory=lambda robot: None)
    sitl.remove("r1", "lost")
    refused = sitl.readmit("r1")
    assert refused[0].action == "refused" and "landed" in refused[0].detail


def test_a_joining_host_takes_a_whole_copy_of_the_runs_secrets_and_not_the_routers_own(tmp_path):
    from camnet.runtime import security

    world_run = tmp_path / "20261217-000000-x-0000"
    world_run.mkdir()
    folder = security.provision(world_run, ["r1", "r2"], tls_host="10.0.0.1")
    here = tmp_path / "joining"
    here.mkdir()
    needed = [security.OPERATOR, security.agent_identity("r2")]
    assert security.adopt_copy(folder, here, needed, tls=True) == world_run.name
    copied = {p.name for p in (here / "secrets").iterdir()}
    assert {"operator.json", "agent-r2.json", "ca.pem"} <= copied
    assert not copied & {"users.txt", "router.key"}  # the router's dictionary and key stay on its host
    assert security.credentials(here, "agent-r2").ca_file == str(here / "secrets" / "ca.pem")
    for missing, why in [("agent-r2.json", "agent-r2.json"), ("ca.pem", "ca.pem"), ("run_id", "not a camnet run")]:
        partial = tmp_path / f"partial-{missing}"
        shutil.copytree(folder, partial)
        (partial / missing).unlink()
        target = tmp_path / f"into-{missing}"
        target.mkdir()
        with pytest.raises(ValueError, match=why):
            security.adopt_copy(partial, target, needed, tls=True)


@pytest.mark.parametrize("args, says", [
    (["--only", "r1"], "set zenoh.router_endpoint"),
    (["--only", "r1", "--set", "zenoh.router_endpoint=tcp/10.0.0.1:7447"], "--secrets"),
    (["--run-id", "x"], "for a host that joins"),
    (["--only", "world,bad id"], "--only"),
])
def test_up_refuses_a_part_it_cannot_run_before_starting_anything(args, says, tmp_path, capsys):
    from camnet.cli import main

    assert main(["up", CONFIG, "--runs-dir", str(tmp_path), *args]) == 2
    assert says in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # no run folder for a run that never started
