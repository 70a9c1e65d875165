"""A team across three hosts: network namespaces (tests/netns.py) joined
by a bridge, each host with its own Zenoh router and `camnet up --only`
for its part, as docs/deployment.md sets a deployment up:

    w 10.77.0.1   router on 10.77.0.1:7447 (TLS), world, monitor
    a 10.77.0.2   router on 127.0.0.1:7447 peering with w's, agents r1, r2
    b 10.77.0.3   router on 127.0.0.1:7447 peering with w's, agent r3

Every session of every host takes a Zenoh config file with the team's user
and password (the routers admit only those) and its certificate authority
(the link to w's router is TLS), so the test also checks that Zenoh
settings given in a file pass through, and that nothing listens
beyond loopback but w's router, and that every link decision an agent
made on its host is the one the run's seed gives (mesh.link_log), as it
would be on one host. The run is the indoor coverage scenario at x4; b's
cable is pulled once the team has converged, and put back later.
"""

from __future__ import annotations

import csv
import json
import math
import secrets
import sys
from pathlib import Path

import pytest
from exact_coverage import exact_H
from helpers import stage_positions, wait_until
from netns import Hosts, unavailable

from camnet import registry
from camnet.mesh.links import LinkEmulator
from camnet.runtime.bus import LOSS_GRACE_S
from camnet.runtime.runfolder import read_events, read_metrics
from camnet.runtime.security import tls_certificates

# Not one of the `realtime` tests that take turns on one worker: its bounds are the lease, the grace and the
# staleness, with margins of a second, and its team of three is light (about 0.8 of a core, most of it the
# processes' start-up), so it runs on the other worker, beside the vehicle tests, in a group of its own.
pytestmark = pytest.mark.xdist_group("hosts")

PORT = 7447  # each host is a namespace of its own: nothing else listens there
TIME_SCALE = 4.0  # world seconds per wall second: 16 s of wall for the run (three robots at 4 Hz frames: light)
DURATION_S = 64.0  # world seconds
CUT_AT_S = 24.0  # world time b's cable is pulled: the team has settled by then (the indoor stage 1 converges in
# about 20 s of world time)
CUT_FOR_S = 24.0  # world seconds b stays cut off: r3 is out about 2.6 s of wall (10 s of world) after the cut,
# its slot free 2 s of world later, and the two left re-cover


def _run_dirs(root: Path) -> list[Path]:
    return [p for p in root.glob("*") if (p / "run.json").exists()] if root.exists() else []


def _world_time(run_dir: Path) -> float:
    return max((t for t, src, *_ in read_metrics(run_dir) if src == "world"), default=0.0)


def _events(run_dir: Path, action: str, robot: str) -> list[dict]:
    return [e for e in read_events(run_dir) if e["source"] == "world" and e["action"] == action
            and e["robot"] == robot]


def _zenoh_file(folder: Path, password: str, certificates: Path, listen_tls: bool) -> Path:
    """The team's Zenoh settings for one host: its user and password, the dictionary its router admits, the
    team's certificate authority to trust, and (`listen_tls`: the world's host) its router's certificate."""
    folder.mkdir(parents=True)
    users = folder / "users.txt"
    users.write_text(f"team:{password}\n")
    tls = {"root_ca_certificate": str(certificates / "ca.pem")}
    if listen_tls:
        tls |= {"listen_certificate": str(certificates / "router.pem"),
                "listen_private_key": str(certificates / "router.key")}
    path = folder / "zenoh.json5"
    path.write_text(json.dumps({"transport": {
        "auth": {"usrpwd": {"user": "team", "password": password, "dictionary_file": str(users)}},
        "link": {"tls": tls}}}))
    return path


def test_a_team_across_three_hosts_converges_drops_a_cut_off_host_and_takes_it_back(tmp_path):
    reason = unavailable()
    if reason:
        pytest.skip(f"the multi-host test needs network namespaces: {reason}")
    password = secrets.token_urlsafe(12)
    with Hosts(["w", "a", "b"]) as hosts:
        certificates = tmp_path / "certificates"
        certificates.mkdir()
        tls_certificates(certificates, hosts.address("w"))  # the team's CA, and w's router's certificate
        w_router = f"tls/{hosts.address('w')}:{PORT}"
        common = ["configs/indoor_coverage.toml", "--duration", str(DURATION_S), "--set", "events=[]",
                  "--set", f"run.time_scale={TIME_SCALE}",
                  "--set", "mesh.link_log=true"]
        parts = {"w": ["--only", "router,world,monitor", "--set", f"zenoh.router_endpoint={w_router}"],
                 "a": ["--only", "router,r1,r2", "--set", f"zenoh.router_endpoint=tcp/127.0.0.1:{PORT}",
                       "--set", f"zenoh.connect=[\"{w_router}\"]"],
                 "b": ["--only", "router,r3", "--set", f"zenoh.router_endpoint=tcp/127.0.0.1:{PORT}",
                       "--set", f"zenoh.connect=[\"{w_router}\"]"]}
        procs, logs = {}, {}
        for host, args in parts.items():  # the world's host first, as the docs say; the others join it
            zfile = _zenoh_file(tmp_path / f"{host}-zenoh", password, certificates, listen_tls=host == "w")
            logs[host] = tmp_path / f"{host}.out"
            with logs[host].open("wb") as log:
                procs[host] = hosts.popen(host, [sys.executable, "-m", "camnet", "up", *common, *args,
                                                 "--set", f"zenoh.config_file={zfile}",
                                                 "--runs-dir", str(tmp_path / host)], log)

        def out(host: str) -> str:
            return logs[host].read_text(errors="replace")

        try:
            w_dir = wait_until(lambda: _run_dirs(tmp_path / "w"), 30, "the world host's run folder")[0]
            wait_until(lambda: _world_time(w_dir) > 1.0, 60, "the world's clock running with every agent")
            assert "starting without" not in (w_dir / "logs" / "world.log").read_text()
            # nothing listens beyond loopback but the world host's router
            assert hosts.listening("w") - {f"{hosts.address('w')}:{PORT}"} <= {
                a for a in hosts.listening("w") if a.startswith("127.")}
            for host in ("a", "b"):
                assert all(a.startswith("127.") for a in hosts.listening(host)), (host, hosts.listening(host))
            # a's router admits only the team's user: a client without the file's credentials is refused
            probe = hosts.refuses_without_credentials("a", f"tcp/127.0.0.1:{PORT}")
            assert probe.returncode == 3, probe.stdout + probe.stderr

            wait_until(lambda: _world_time(w_dir) >= CUT_AT_S, 60, f"world time {CUT_AT_S} s")
            hosts.set_link("b", up=False)
            t_cut = _world_time(w_dir)
            left = wait_until(lambda: _events(w_dir, "left", "r3"), 30, "the world taking r3 out")[0]
            wait_until(lambda: _world_time(w_dir) >= t_cut + CUT_FOR_S, 60, "the team re-covering without r3")
            hosts.set_link("b", up=True)
            t_restore = _world_time(w_dir)
            back = wait_until(lambda: _events(w_dir, "added", "r3"), 30, "r3 taken back")[0]
            rcs = {host: proc.wait(timeout=DURATION_S / TIME_SCALE + 60) for host, proc in procs.items()}
        except BaseException:
            for host in procs:
                print(f"--- host {host} ---\n{out(host)[-4000:]}")
            raise
        assert rcs == {"w": 0, "a": 0, "b": 0}, {h: out(h)[-2000:] for h in rcs}
        for host in ("a", "b"):
            assert f"joined run {w_dir.name}" in out(host)

    cfg = registry.load_config(w_dir / "config.toml")
    rows = read_metrics(w_dir)
    staleness, frame = cfg.mesh.staleness_s, cfg.mesh.frame_s(cfg.n_slots)
    # t_cut is the world time of the last metric recorded as the cable went: up to one metrics interval early
    cut_early = 1 / cfg.world.metrics_rate_hz
    scale = cfg.run.time_scale

    def H(t0: float, t1: float) -> list[float]:
        return [v for t, src, name, v in rows if src == "world" and name == "H" and t0 <= t <= t1]

    def held(observer: str, robot: str) -> list[float]:
        return [t for t, src, name, _ in rows if src == observer and name == f"age/{robot}"]

    # converged as on one host: stage 1 (three robots) lowers H as `make demo`'s does (0.70 of its start)
    stage1 = H(0.0, t_cut)
    assert stage1[-1] < 0.75 * stage1[0], stage1[::10]
    # the cut: r3 is taken out as lost once its agent has been silent the lease, the grace and a second (the
    # world's silence bound: the w router keeps the token of a robot behind a cut peer router), plus one of its
    # 1 Hz waypoints and a second of margin for the world's tick and the cut's time read from the metrics
    assert left["detail"] == "lost"
    drop_s = left["t_s"] - t_cut
    assert drop_s <= (cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + 1.0 + 1.0 + 1.0) * scale, drop_s
    # r1 and r2 let r3 go within the staleness bound of their last frame from it: held before, not after
    for observer in ("r1", "r2"):
        during = [t for t in held(observer, "r3") if t_cut < t < t_restore]
        assert held(observer, "r3")[0] < t_cut and during, observer
        assert max(during) <= t_cut + cut_early + staleness + 2 * frame, (observer, max(during) - t_cut)
    # the rest re-cover: from the cut (r3's entries stale in their tables 2 s later) the two move into its part,
    # which lowers the H of the two alone, an exact computation from their recorded positions (tests/exact_coverage)
    (poly,) = cfg.world.environment.polygons
    cam = cfg.camera

    def H_of_two(t_s: float) -> float:
        at = stage_positions(rows, t_s)
        return exact_H([at["r1"], at["r2"]], poly.vertices, poly.phi, a=cam.a, b=cam.b_m,
                       half_angle_rad=math.radians(cam.half_angle_deg), w=cam.w_m2)

    without = (H_of_two(t_cut), H_of_two(t_restore))
    assert without[1] < 0.98 * without[0], without
    assert H(left["t_s"] + 0.5, left["t_s"] + 1.0)[0] > stage1[-1]  # the world's H rises as r3 leaves it
    # the link back: r3 heard again, taken back where it was, and heard by the others once more
    assert "heard again" in back["detail"]
    rehear_s = back["t_s"] - t_restore
    assert rehear_s < 10 * scale, rehear_s
    for observer in ("r1", "r2"):
        assert [t for t in held(observer, "r3") if t > back["t_s"]], f"{observer} never heard r3 again"
    assert [t for t, src, name, _ in rows if src == "r3" and name == "frames_sent" and t > back["t_s"]]
    # the link emulator across hosts: every decision each agent made (logs/links-<robot>.csv on its host) is
    # the one its seed gives that sender, receiver, frame and distance, as it would be on one host
    emulator = LinkEmulator(cfg.mesh.link.params(), cfg.run.seed)
    decisions = lost = 0
    for host, robots in (("a", ("r1", "r2")), ("b", ("r3",))):
        (part,) = _run_dirs(tmp_path / host)
        for robot in robots:
            with (part / "logs" / f"links-{robot}.csv").open() as fh:
                for row in csv.DictReader(fh):
                    want = emulator.decide(row["sender"], robot, int(row["frame"]), float(row["distance_m"]))
                    got = (row["delivered"] == "1", row["reason"], float(row["latency_s"]))
                    assert got == (want.delivered, want.reason, want.latency_s), (host, robot, row)
                    decisions += 1
                    lost += not got[0]
    assert decisions > 500, decisions
    loss = cfg.mesh.link.loss
    assert abs(lost / decisions - loss) < 4 * math.sqrt(loss * (1 - loss) / decisions), (lost, decisions)
    let_go = max(max(t for t in held(o, "r3") if t < t_restore) for o in ("r1", "r2")) - t_cut
    print(f"hosts: stage 1 H {stage1[0]:.4e} -> {stage1[-1]:.4e}; r3 taken out {drop_s / scale:.1f} s wall after "
          f"the cut; the others' tables let it go {let_go:.2f} s of world after it; the two's H "
          f"{without[0]:.4e} at the cut -> {without[1]:.4e} at the restore; r3 back {rehear_s / scale:.1f} s wall "
          f"after the link came back; "
          f"{decisions} link decisions as the seed gives them, {lost / decisions:.3f} lost")
