"""Vehicles without sockets: the ENU/NED frame, the SITL quadrotor's
autopilot and dynamics, and a coverage run flown by it in `camnet sim`."""

import math

import numpy as np
import pytest

from camnet.vehicle_links.frames import LocalFrame
from camnet.vehicle_links.quad import QuadAutopilot, Result
from camnet.vehicle_links.vehicles import QUAD_DT_S, QuadVehicle


def test_enu_ned_by_hand_and_round_trip():
    f = LocalFrame((10.0, 20.0, 1.0))
    assert f.to_ned([11.0, 20.0, 1.0]) == pytest.approx([0.0, 1.0, 0.0])  # 1 m east
    assert f.to_ned([10.0, 22.0, 1.0]) == pytest.approx([2.0, 0.0, 0.0])  # 2 m north
    assert f.to_ned([10.0, 20.0, 4.0]) == pytest.approx([0.0, 0.0, -3.0])  # 3 m up
    assert LocalFrame.yaw_to_ned(0.0) == pytest.approx(math.pi / 2)  # facing east
    assert LocalFrame.yaw_to_ned(math.pi / 2) == pytest.approx(0.0)  # facing north
    rng = np.random.default_rng(3)
    for p in rng.uniform(-50, 50, (20, 3)):
        assert f.to_enu(f.to_ned(p)) == pytest.approx(p)
    for yaw in rng.uniform(-math.pi, math.pi, 20):
        assert math.cos(LocalFrame.yaw_to_enu(LocalFrame.yaw_to_ned(yaw)) - yaw) == pytest.approx(1.0)


def fly(v: QuadVehicle, target_enu, seconds):
    out = []
    for _ in range(int(seconds / QUAD_DT_S)):
        v.command(np.asarray(target_enu, float), None)
        v.step(QUAD_DT_S)
        out.append((v.ap.pos.copy(), v.ap.vel.copy(), v.ap.acc.copy()))
    return out


def test_waypoint_reached_over_time_within_the_limits():
    """A 6 m move: the position controller gets there, never faster than
    WPNAV_SPEED (+10 % for the attitude lag), never harder than WPNAV_ACCEL,
    with no jump between 50 Hz steps."""
    v = QuadVehicle.hovering(np.array([0.0, 0.0, 2.0]), LocalFrame(), max_speed_mps=1.5)
    path = fly(v, [6.0, 0.0, 2.0], 12.0)
    pos = np.array([p for p, _, _ in path])
    speed = np.linalg.norm([w[:2] for _, w, _ in path], axis=1)
    acc = np.linalg.norm([a for _, _, a in path], axis=1)
    assert np.linalg.norm(pos[-1] - [0.0, 6.0, -2.0]) < 0.02
    assert speed.max() <= 1.5 * 1.1 and acc.max() <= 2.5 + 1e-9
    assert np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1)) <= 1.5 * 1.1 * QUAD_DT_S
    t_half = np.argmax(pos[:, 1] > 3.0) * QUAD_DT_S
    assert t_half > 3.0 / 1.5, "half way takes at least half the distance at full speed"


def test_autopilot_arming_modes_takeoff_and_landing():
    ap = QuadAutopilot(startup_s=2.0)
    assert ap.arm() == Result.FAILED and "PreArm" in ap.texts[-1][1]
    assert ap.set_mode("GUIDED") == Result.ACCEPTED and ap.mode == "GUIDED"
    for _ in range(100):
        ap.step(0.02)
    assert ap.mode == "STABILIZE", "GUIDED before ready is reverted"
    for _ in range(100):
        ap.step(0.02)
    assert ap.ready() and ap.set_mode("GUIDED") == Result.ACCEPTED
    ap.params["SIM_BATT_LOW"] = 1.0
    assert ap.arm() == Result.FAILED and "Battery" in ap.texts[-1][1]
    ap.params["SIM_BATT_LOW"] = 0.0
    assert ap.takeoff(2.0) == Result.FAILED, "no takeoff disarmed"
    assert ap.arm() == Result.ACCEPTED
    for _ in range(int((ap.params["DISARM_DELAY"] + 0.1) / 0.02)):
        ap.step(0.02)
    assert not ap.armed and "no takeoff" in ap.texts[-1][1]
    assert ap.arm() == Result.ACCEPTED and ap.takeoff(2.0) == Result.ACCEPTED
    assert not ap.set_target([1.0, 1.0, float("nan")])
    for _ in range(500):
        ap.step(0.02)
    assert ap.pos[2] == pytest.approx(-2.0, abs=0.02) and ap.armed
    assert ap.disarm() == Result.FAILED, "no disarm in flight"
    assert ap.set_target([3.0, 0.0, -2.0])
    ap.rtl()
    for _ in range(3000):
        ap.step(0.02)
        if not ap.armed:
            break
    assert not ap.armed and ap.landed, "RTL climbs, returns, lands and disarms"
    assert np.hypot(ap.pos[0], ap.pos[1]) < 0.35 and ap.pos[2] == 0.0
    assert ap.arm() == Result.FAILED and "not armable" in ap.texts[-1][1], "RTL is not a mode to arm in"
    assert ap.set_mode("GUIDED") == Result.ACCEPTED and ap.arm() == Result.ACCEPTED


def test_px4_offboard_needs_a_setpoint_stream():
    """PX4's rule: OFFBOARD is refused until setpoints arrive, entered while
    they stream (armed on the ground, one above takes it off), and left for
    a hold when they stop for more than 0.5 s."""
    ap = QuadAutopilot(startup_s=0.0, flavor="px4")
    assert ap.set_mode("GUIDED") == Result.UNSUPPORTED, "no GUIDED on PX4"
    assert ap.set_mode("OFFBOARD") == Result.TEMPORARILY_REJECTED
    ap.set_target([0.0, 0.0, -1.5])
    assert ap.set_mode("OFFBOARD") == Result.ACCEPTED and ap.arm() == Result.ACCEPTED
    for _ in range(200):  # 4 s of a 10 Hz stream
        if round(ap.t_s / 0.02) % 5 == 0:
            ap.set_target([0.0, 0.0, -1.5])
        ap.step(0.02)
    assert ap.mode == "OFFBOARD" and ap.pos[2] == pytest.approx(-1.5, abs=0.05)
    for _ in range(30):  # the stream stops
        ap.step(0.02)
    assert ap.mode == "LOITER" and any("offboard signal lost" in t for _, t in ap.texts)


def airborne(alt_m: float = 2.0) -> QuadAutopilot:
    ap = QuadAutopilot(startup_s=0.0)
    assert ap.set_mode("GUIDED") == Result.ACCEPTED and ap.arm() == Result.ACCEPTED
    assert ap.takeoff(alt_m) == Result.ACCEPTED
    for _ in range(500):
        ap.step(0.02)
    assert ap.pos[2] == pytest.approx(-alt_m, abs=0.02)
    return ap


def test_loiter_without_rc_descends_at_the_pilots_full_rate_and_brake_holds():
    """ArduCopter's LOITER climbs by the throttle stick; with no RC input the
    stick reads its minimum, so the copter comes down at PILOT_SPEED_UP
    (PILOT_SPEED_DN = 0) and hits the ground still armed, from 2 m in under
    2 s. Mid-stick holds; BRAKE holds whatever the stick."""
    ap = airborne()
    ap.set_mode("LOITER")
    t0, fastest = ap.t_s, 0.0
    while ap.pos[2] < 0.0 and ap.t_s - t0 < 5.0:
        ap.step(0.02)
        fastest = max(fastest, ap.vel[2])
    assert ap.t_s - t0 < 2.0 and ap.landed and ap.armed
    assert fastest == pytest.approx(ap.params["PILOT_SPEED_UP"] / 100.0, rel=0.1)

    ap = airborne()
    ap.throttle_pwm = 1500
    ap.set_mode("LOITER")
    for _ in range(250):
        ap.step(0.02)
    assert ap.pos[2] == pytest.approx(-2.0, abs=0.05), "mid-stick: altitude held"

    ap = airborne()
    ap.set_mode("BRAKE")
    for _ in range(500):
        ap.step(0.02)
    assert ap.mode == "BRAKE" and ap.pos == pytest.approx([0.0, 0.0, -2.0], abs=0.05)
    assert not ap.set_target([3.0, 0.0, -2.0]), "BRAKE takes no setpoints"


def run_for(ap: QuadAutopilot, seconds: float, gcs_every_s: float | None = None) -> None:
    """Step `seconds`, with a ground-station HEARTBEAT every `gcs_every_s` (None: silence)."""
    next_hb = ap.t_s
    for _ in range(round(seconds / 0.02)):
        if gcs_every_s is not None and ap.t_s >= next_hb:
            ap.gcs_heartbeat()
            next_hb += gcs_every_s
        ap.step(0.02)


def test_gcs_failsafe_lands_when_the_ground_station_falls_silent_and_only_then():
    """ArduCopter's FS_GCS_ENABLE: armed, a ground station heard and then
    silent for FS_GCS_TIMEOUT: LAND (5), RTL (1); off (0, Copter's default)
    it flies on; never heard, it never triggers; on the ground it disarms."""
    ap = airborne()
    ap.params["FS_GCS_ENABLE"] = 5.0
    run_for(ap, 10.0, gcs_every_s=1.0)
    assert ap.mode == "GUIDED", "a ground station heard at 1 Hz: no failsafe"
    t_last = ap.last_gcs_s
    while ap.mode == "GUIDED" and ap.t_s < t_last + 20.0:
        ap.step(0.02)
    assert ap.mode == "LAND" and ap.t_s - t_last == pytest.approx(ap.params["FS_GCS_TIMEOUT"], abs=0.03)
    assert any("GCS Failsafe" in t for _, t in ap.texts)
    run_for(ap, 15.0)
    assert ap.landed and not ap.armed, "landed and disarmed"

    ap = airborne()
    ap.params["FS_GCS_ENABLE"] = 1.0
    run_for(ap, 2.0, gcs_every_s=1.0)
    run_for(ap, 6.0)
    assert ap.mode == "RTL"

    ap = airborne()  # FS_GCS_ENABLE 0, as Copter ships
    run_for(ap, 2.0, gcs_every_s=1.0)
    run_for(ap, 30.0)
    assert ap.mode == "GUIDED" and not ap.landed

    ap = airborne()
    ap.params["FS_GCS_ENABLE"] = 5.0
    run_for(ap, 30.0)
    assert ap.mode == "GUIDED", "no ground station ever heard: nothing to lose"

    ap = QuadAutopilot(startup_s=0.0)
    ap.params["FS_GCS_ENABLE"] = 5.0
    ap.params["DISARM_DELAY"] = 60.0
    ap.gcs_heartbeat()
    assert ap.set_mode("GUIDED") == Result.ACCEPTED and ap.arm() == Result.ACCEPTED
    run_for(ap, 6.0)
    assert not ap.armed and ap.mode == "GUIDED", "armed on the ground: disarmed where it is"


def test_px4_data_link_loss_uses_its_own_parameters():
    ap = QuadAutopilot(startup_s=0.0, flavor="px4")
    assert "FS_GCS_ENABLE" not in ap.params and ap.params["NAV_DLL_ACT"] == 0.0
    ap.params["NAV_DLL_ACT"] = 3.0
    ap.gcs_heartbeat()
    for _ in range(60):
        ap.set_target([0.0, 0.0, -1.5])
        ap.step(0.02)
    assert ap.set_mode("OFFBOARD") == Result.ACCEPTED and ap.arm() == Result.ACCEPTED
    t0 = ap.last_gcs_s
    while ap.mode != "LAND" and ap.t_s < t0 + 30.0:
        ap.set_target([0.0, 0.0, -1.5])
        ap.step(0.02)
    assert ap.mode == "LAND" and ap.t_s - t0 == pytest.approx(ap.params["COM_DL_LOSS_T"], abs=0.03)


@pytest.mark.parametrize(("name", "value"), [("SIM_GPS1_ENABLE", 0.0), ("SIM_GPS_DISABLE", 1.0)])
def test_no_gps_never_ready_with_arducopters_flags(name, value):
    """ArduPilot 4.6+ SITL's SIM_GPS1_ENABLE = 0, or the older SIM_GPS_DISABLE = 1."""
    ap = QuadAutopilot(startup_s=1.0)
    ap.params[name] = value
    for _ in range(200):
        ap.step(0.02)
    assert not ap.ready() and ap.gps_fix_type() == 1 and ap.ekf_flags() == 0xA7
    assert ap.arm() == Result.FAILED


def test_link_names_what_is_missing_and_bounds_the_flight_by_distance():
    """The adapter's readiness report names each missing condition, and the
    flight to a start 40 m away at 0.5 m/s is given the time it needs."""
    from camnet.vehicle_links.mavlink_link import LinkSettings, MavlinkVehicle

    s = LinkSettings(url="tcp:127.0.0.1:1", frame=LocalFrame((0.0, 0.0, 0.0)), takeoff_alt_m=1.0,
                     start_enu=(40.0, 0.0, 1.0), speed_mps=0.5)
    v = MavlinkVehicle("r1", s)
    v._flavor, v._system_status, v._ekf_flags, v._gps_fix = "ardupilot", 3, 0xA7, 1
    missing = "; ".join(v._ready_missing())
    assert "POS_HORIZ_REL" in missing and "POS_HORIZ_ABS" in missing and "NO_FIX" in missing
    assert "ATTITUDE" not in missing and "system status" not in missing
    v._system_status, v._ekf_flags, v._gps_fix = 2, 0x33F, 3
    assert v._ready_missing() == ["system status CALIBRATING (wants STANDBY)"]
    assert s.reach_timeout_s(40.0) >= 40.0 / 0.5 > s.ready_timeout_s
    assert s.sequence_bound_s() > s.reach_timeout_s(40.0) + 4 * s.ready_timeout_s


class StuckVehicle:
    """A vehicle still waiting until ready: the world must not start its clock with it."""

    landed = False

    def command(self, waypoint_enu, yaw_enu) -> None: ...

    def step(self, dt_s: float) -> None: ...

    def pose(self):
        return None

    def status(self):
        from camnet.vehicle_links.status import VehicleStatus

        return VehicleStatus("waiting until ready", "STABILIZE", False, 0.5, None, None, None, "", ())

    def land(self, *, for_loss: bool = False) -> None:
        self.landed = True

    def landing_confirmed(self) -> bool:
        return True

    def ready_bound_s(self) -> float:
        return 42.0

    def close(self) -> None: ...


def test_world_waits_its_vehicles_bound_then_takes_out_a_robot_whose_vehicle_does_not_fly():
    from camnet import registry
    from camnet.scenarios.coverage.world import CoverageWorld

    cfg = registry.load_config("configs/indoor_coverage_sitl.toml")
    stuck = {}
    side = CoverageWorld(cfg, vehicle_factory=lambda robot: stuck.setdefault(robot.id, StuckVehicle()))
    assert side.ready_bound_s() == 42.0, "the wait is the vehicles' own bound"
    ready, waiting = side.ready()
    assert not ready and "waiting until ready" in waiting
    unready = side.unready()
    assert [r for r, _ in unready] == sorted(cfg.roster) and "not flying after 42 s" in unready[0][1]
    for robot, why in unready:
        assert side.remove(robot, why)[0].action == "left"
    assert all(v.landed for v in stuck.values()) and side.robots == []


class ComingBackVehicle(StuckVehicle):
    """A MAVLink vehicle as the world sees it, whose phase the test sets."""

    def __init__(self, at_enu) -> None:
        self.phase, self.at, self.rejoins, self.landed = "flying", np.asarray(at_enu, float), 0, False

    def status(self):
        from camnet.vehicle_links.status import VehicleStatus

        return VehicleStatus(self.phase, "GUIDED", True, 0.1, self.at.copy(), 0.3, None, "", (),
                             failed=self.phase == "lost")

    def land(self, *, for_loss: bool = False) -> None:
        if not for_loss:  # as the link with on_recovery = "rejoin": leaving for the loss lands nothing
            self.landed = True

    def rejoined(self) -> bool:
        if self.landed or self.phase != "rejoining":
            return False
        self.rejoins += 1
        self.phase = "flying"
        return True


def test_a_lost_vehicle_back_in_the_air_rejoins_where_it_is_or_lands_when_no_slot_is_free():
    """vehicle.on_recovery = "rejoin", the world's side: the lost robot
    leaves; when its vehicle is back (`rejoining`) it is taken in again once
    a TDMA slot is free (not while the one it left is held for the
    staleness bound), at the vehicle's position, with the same vehicle; when
    every slot has an owner, the vehicle is landed instead."""
    from camnet import registry
    from camnet.scenarios.coverage.world import CoverageWorld

    cfg = registry.load_config("configs/indoor_coverage_sitl.toml")
    fleet = {}
    side = CoverageWorld(cfg, vehicle_factory=lambda robot: fleet.setdefault(
        robot.id, ComingBackVehicle(cfg.start_state(robot)[:3])))
    assert side.watch()[1] == []
    fleet["r2"].phase = "lost"
    leaving = side.watch()[1]
    assert [r for r, _ in leaving] == ["r2"]
    assert side.remove("r2", leaving[0][1])[0].action == "left" and "r2" not in side.robots
    fleet["r2"].phase, fleet["r2"].at = "rejoining", np.array([2.5, 1.5, 1.1])
    assert not [n for n in side.watch()[0] if n.action == "added"], "its slot is held for the staleness bound"
    while side.t_s < cfg.mesh.staleness_s + 0.1:
        side.advance()
    added = [n for n in side.watch()[0] if n.action == "added"]
    assert [n.robot for n in added] == ["r2"] and "its vehicle is back" in added[0].detail
    assert "r2" in side.robots and fleet["r2"].rejoins == 1 and not fleet["r2"].landed
    assert side.world.bodies["r2"].pos_m[:3] == pytest.approx([2.5, 1.5, 1.1])
    assert side.roster.slot_of("r2") is not None

    if cfg.n_slots > len(cfg.roster):
        pytest.fail("the SITL config is expected to have one slot per robot")
    fleet["r3"].phase = "lost"
    side.remove("r3", side.watch()[1][0][1])
    while side.t_s < 2 * cfg.mesh.staleness_s + 0.5:
        side.advance()
    assert side.add("r4", ["at=1.0,1.0,1.0"])[0].action == "added"  # r3's slot goes to a newcomer
    fleet["r3"].phase = "rejoining"
    refused = [n for n in side.watch()[0] if n.robot == "r3"]
    assert refused and refused[0].action == "refused" and "no free TDMA slot" in refused[0].detail
    assert fleet["r3"].landed and "r3" not in side.robots

    # a vehicle that is back but told to land meanwhile (the world closing, a removal) is not taken back
    fleet["r1"].phase = "lost"
    side.remove("r1", side.watch()[1][0][1])
    while side.t_s < 3 * cfg.mesh.staleness_s + 1.0:
        side.advance()
    fleet["r1"].phase = "rejoining"
    fleet["r1"].land()
    assert not [n for n in side.watch()[0] if n.robot == "r1" and n.action == "added"] and "r1" not in side.robots
    assert side.roster.slot_of("r1") is None, "no slot taken for a vehicle that is landing"
