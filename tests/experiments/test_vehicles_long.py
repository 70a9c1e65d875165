"""Long vehicle runs: the indoor experiment flown over MAVLink by three
SITL endpoints that camnet starts, against the same run on world_sim's
kinematics (the vehicles take off before the clock starts); and the quad
dynamics in `camnet sim` against the integrator."""


from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from helpers import EQUILIBRIUM_TOL, check_stages, recorded_entities, world_time_s

from camnet.registry import load_config
from camnet.runtime.runfolder import read_events, read_metrics
from camnet.sim import run_sim

SITL_CONFIG = "configs/indoor_coverage_sitl.toml"
FLOWN_TOL = 0.015  # a flown first stage against the kinematic one, over processes in real time (see its test)


@pytest.mark.realtime
def test_indoor_coverage_flown_by_three_sitl_endpoints(start, tmp_path):
    """Three SITL endpoints fly the indoor experiment: the first stage ends
    where the same run on world_sim kinematics does (within 1.5 %); a removal lands its vehicle, a killed
    endpoint takes its robot out; the monitor has each vehicle's state."""
    events = '[{t_s = 20.0, action = "remove", robot = "r3"}]'
    run = start("--duration", "40", "--set", "run.time_scale=2", "--set", f"events={events}", config=SITL_CONFIG)
    run.wait_for(lambda: run.started(), 60, "the vehicles to take off and the clock to start")
    run.wait_for(lambda: any(e["action"] == "left" and e["robot"] == "r3" for e in read_events(run.run_dir)),
                 40, "r3 to be removed")
    victim = run.info()["pids"]["vehicle-r2"]
    run.wait_for(lambda: any(e["action"] == "vehicle" and e["robot"] == "r3" and e["detail"].startswith("landing")
                             for e in read_events(run.run_dir)), 10, "r3's vehicle to be landing")
    os.kill(victim, signal.SIGKILL)
    t_kill = time.monotonic()
    run.wait_for(lambda: any(e["action"] == "left" and e["robot"] == "r2" for e in read_events(run.run_dir)),
                 10, "r2 to leave when its endpoint dies")
    assert time.monotonic() - t_kill < 5.0
    rc = run.finish(timeout_s=60)
    assert rc == 0, run.output
    # a vehicle whose heartbeat is there before the world's first look skips "waiting for heartbeat"
    before = ("waiting for heartbeat", "checking failsafe", "setting mode", "arming")
    for rid in ("r1", "r2", "r3"):
        assert any(f"{rid} vehicle ({phase}" in run.output for phase in before) and \
            f"{rid} vehicle (flying, GUIDED, armed" in run.output, "the terminal shows each vehicle's way to the start"

    left = {e["robot"]: e["detail"] for e in read_events(run.run_dir) if e["action"] == "left"}
    assert left["r3"] == "removed" and "vehicle lost" in left["r2"], left
    vehicle_events = [e for e in read_events(run.run_dir) if e["action"] == "vehicle"]
    assert any(e["robot"] == "r1" and e["detail"].startswith("flying, GUIDED, armed") for e in vehicle_events)
    assert any(e["robot"] == "r3" and e["detail"].startswith("landing") for e in vehicle_events), \
        "a removed robot's vehicle is landed"
    states = final_states(run.run_dir, ["r1", "r3"])  # every endpoint still running ends landing or landed
    assert all("mode LAND" in s or "disarmed, on the ground" in s for s in states.values()), states
    rows = read_metrics(run.run_dir)
    err = [v for _, src, name, v in rows if src == "r1" and name == "vehicle_setpoint_error_m"]
    assert err and max(err[len(err) // 2:]) < 0.5, "r1 keeps close to its setpoints"
    assert {"/vehicles/r1", "/metrics/vehicles/heartbeat_age_s/r1", "/world/robots/r1/setpoint"} <= \
        recorded_entities(run.run_dir / "recording.rrd")

    base = load_config("configs/indoor_coverage.toml", {"run.duration_s": 40.0, "events": [
        {"t_s": 20.0, "action": "remove", "robot": "r3"}]})
    kinematic = run_sim(base, runs_root=tmp_path / "kinematic", quiet=True)["stages"][0]["H_end"]
    flown = json.loads((run.run_dir / "summary.json").read_text())["stages"][0]["H_end"]
    # both near the first stage's equilibrium (this allowed 10 %): in real time the flown team, slowed by the
    # quads' dynamics and 20 s short, was still settling, 0.44 % above it in a run here; the virtual-time test
    # below holds the dynamics to 0.3 %
    assert flown == pytest.approx(kinematic, rel=FLOWN_TOL), (flown, kinematic)


def final_states(run_dir: Path, robots: list[str]) -> dict[str, str]:
    """Each SITL endpoint's last word on its vehicle (`final state: ...`)."""
    out = {}
    for rid in robots:
        lines = [line for line in (run_dir / "logs" / f"vehicle-{rid}.log").read_text().splitlines()
                 if "final state:" in line]
        out[rid] = lines[-1] if lines else ""
    return out


@pytest.mark.realtime
def test_ctrl_c_mid_run_leaves_no_vehicle_flying(start):
    """Ctrl-C (SIGINT to the whole group) while three SITL vehicles fly: the
    world lands them as it closes, and every endpoint ends in LAND or on
    the ground, disarmed."""
    run = start("--duration", "600", "--set", "run.time_scale=2", config=SITL_CONFIG)
    run.wait_for(lambda: run.started(), 60, "the vehicles to take off and the clock to start")
    run.wait_for(lambda: world_time_s(run.run_dir) >= 6.0, 30, "6 s of the run flown")  # mid-run
    os.killpg(run.proc.pid, signal.SIGINT)
    run.finish(timeout_s=30)
    states = final_states(run.run_dir, ["r1", "r2", "r3"])
    assert all("mode LAND" in s or "disarmed, on the ground" in s for s in states.values()), states


@pytest.mark.realtime
def test_a_lost_vehicle_rejoins_its_team_over_processes(start, tmp_path):
    """r2's vehicle.on_recovery = "rejoin": its endpoint frozen past the
    heartbeat timeout, r2 leaves the world (lost) and its agent exits; the
    endpoint resumed, the world takes r2 back where its vehicle is, the
    launcher starts a new agent for it, and its vehicle follows that
    agent's waypoints again; the run ends with every vehicle landed."""
    text = Path(SITL_CONFIG).read_text()
    lines = text.splitlines(keepends=True)
    at = [k for k, line in enumerate(lines) if line.startswith('vehicle = { kind = "sitl" }')][1]  # r2's
    lines[at] = 'vehicle = { kind = "sitl", on_recovery = "rejoin" }\n'
    config = tmp_path / "rejoin.toml"
    config.write_text("".join(lines))
    assert load_config(config).robots[1].vehicle.on_recovery == "rejoin"

    run = start("--duration", "70", "--set", "run.time_scale=2", "--set", "events=[]", config=str(config))
    run.wait_for(lambda: run.started(), 60, "the vehicles to take off and the clock to start")
    run.wait_for(lambda: world_time_s(run.run_dir) >= 4.0, 30, "4 s of the run flown")  # mid-run
    victim = run.info()["pids"]["vehicle-r2"]
    os.kill(victim, signal.SIGSTOP)
    try:
        run.wait_for(lambda: any(e["action"] == "left" and e["robot"] == "r2" for e in read_events(run.run_dir)),
                     15, "r2 to leave when its vehicle goes silent")
        time.sleep(1.0)  # the subject, not a wait: the vehicle stays silent a while after its robot left
    finally:
        os.kill(victim, signal.SIGCONT)

    def back() -> list[dict]:
        return [e for e in read_events(run.run_dir) if e["source"] == "world" and e["action"] == "added"
                and e["robot"] == "r2"]

    run.wait_for(lambda: back(), 20, "the world to take r2 back")
    assert "its vehicle is back" in back()[0]["detail"]
    t_back = back()[0]["t_s"]
    run.wait_for(lambda: any(src == "r2" and name == "vehicle_setpoint_error_m" and t > t_back + 4.0
                             for t, src, name, _ in read_metrics(run.run_dir)), 20, "r2 to fly again")
    rc = run.finish(timeout_s=90)
    assert rc == 0, run.output
    assert "r2 joined: agent process" in run.output, "a new agent for the robot that came back"
    log = (run.run_dir / "logs" / "agent-r2.log").read_text()
    assert "up, slot" in log
    err = [v for t, src, name, v in read_metrics(run.run_dir)
           if src == "r2" and name == "vehicle_setpoint_error_m" and t > t_back + 4.0]
    assert err and max(err) < 0.5, "r2's vehicle follows its new agent's setpoints"
    states = final_states(run.run_dir, ["r1", "r2", "r3"])
    assert all("mode LAND" in s or "disarmed, on the ground" in s for s in states.values()), states


def test_coverage_flown_by_the_quad_dynamics_matches_the_integrator(tmp_path):
    """Issue 6's comparison in virtual time: the indoor experiment with every
    robot on the SITL quadrotor's dynamics settles where the same run on
    world_sim's integrator does (both at rest at the same equilibrium, within
    the controller's rest-point spread: 0.3 %), each stage at the exact
    equilibrium from its start, and a removal works as it does there."""
    events = [{"t_s": 30.0, "action": "remove", "robot": "r3"}]
    base = load_config("configs/indoor_coverage.toml", {"run.duration_s": 50.0, "events": events})
    sitl = load_config("configs/indoor_coverage_sitl.toml", {"run.duration_s": 50.0, "events": events})
    assert {r.vehicle.kind for r in sitl.robots} == {"sitl"}
    H = {}
    for name, cfg in (("integrator", base), ("sitl", sitl)):
        summary = run_sim(cfg, runs_root=tmp_path / name, quiet=True)
        H[name] = [s["H_end"] for s in check_stages(Path(summary["run_dir"]), 2)]
    for a, b in zip(H["sitl"], H["integrator"], strict=True):  # two rest points of the same descent
        assert a == pytest.approx(b, rel=EQUILIBRIUM_TOL), H  # the quad's horizontal speed / 20: 0.57 %
