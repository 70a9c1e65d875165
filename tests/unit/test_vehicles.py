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
