"""The SITL-style quadrotor endpoint against an independent MAVLink client:
pymavlink's mavutil driven the way a ground station drives ArduPilot SITL.
Each endpoint listens on port 0 on 127.0.0.1 and is stopped by its fixture.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from camnet.vehicle_links.quad import DEFAULT_PARAMS  # noqa: E402

pytestmark = pytest.mark.integration
mav = mavutil.mavlink
SPEEDUP = 4.0
SYSID = 7


class Gcs:
    """A ground-station connection with the waits a careful one uses."""

    def __init__(self, url: str, *, key: bytes | None = None) -> None:
        self.c = mavutil.mavlink_connection(url, source_system=250, source_component=190)
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)
        if url.startswith("udp"):
            self.c.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait(self, kind: str, timeout_s: float = 5.0, cond=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.c.recv_match(type=kind, blocking=True, timeout=0.2)
            if m is not None and (cond is None or cond(m)):
                return m
        return None

    def command(self, cmd: int, *params: float, target: int = SYSID, tries: int = 3):
        """COMMAND_LONG, resent (confirmation counting up) until acknowledged."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            self.c.mav.command_long_send(target, 1, cmd, confirmation, *p)
            ack = self.wait("COMMAND_ACK", 1.0, lambda m: m.command == cmd)
            if ack is not None:
                return ack
        return None

    def heartbeat(self):
        return self.wait("HEARTBEAT", 3.0, lambda m: m.get_srcSystem() == SYSID)

    def set_mode(self, name: str):
        number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[name]  # pymavlink's own Copter table
        return self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def position(self):
        return self.wait("LOCAL_POSITION_NED", 3.0)

    def fly_until(self, cond, timeout_s: float):
        """LOCAL_POSITION_NED samples until cond(sample) (wall seconds bound)."""
        samples = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.wait("LOCAL_POSITION_NED", 1.0)
            if m is None:
                continue
            samples.append(m)
            if cond(m):
                return samples
        raise AssertionError(f"not reached in {timeout_s} s; last {samples[-1] if samples else None}")


def mode_of(hb) -> str:
    return mavutil.mode_mapping_acm.get(hb.custom_mode, "?")


@pytest.fixture
def endpoint(tmp_path):
    procs = []

    def _start(*extra: str, listen: str = "tcp:127.0.0.1:0") -> str:
        port_file = tmp_path / f"port{len(procs)}"
        proc = subprocess.Popen([sys.executable, "-m", "camnet.vehicle_links.sitl_quad", "--listen", listen,
                                 "--sysid", str(SYSID), "--speedup", str(SPEEDUP), "--port-file", str(port_file),
                                 *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        deadline = time.monotonic() + 10
        while not port_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline, "endpoint did not start"
            time.sleep(0.02)
        return port_file.read_text().strip()

    yield _start
    for p in procs:
        p.terminate()
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_a_ground_station_flies_it(endpoint):
    """Heartbeat, parameters, pre-arm refusal, a mode that does not stick
    before the vehicle is ready, arming, the disarm when no takeoff follows,
    takeoff, a guided waypoint reached over time within the speed limit,
    a changed telemetry rate, land and the disarm on touchdown."""
    g = Gcs(endpoint("--startup-s", "8"))  # 2 s of wall time: the pre-ready checks fit in it on a slow machine
    hb = g.heartbeat()
    assert hb.type == mav.MAV_TYPE_QUADROTOR and hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.system_status == mav.MAV_STATE_CALIBRATING and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED

    g.c.mav.param_request_list_send(SYSID, 1)
    params = {}
    while (m := g.wait("PARAM_VALUE", 2.0)) is not None:
        params[m.param_id] = m.param_value
        if len(params) == m.param_count:
            break
    assert params["SYSID_THISMAV"] == SYSID and "WPNAV_SPEED" in params and "DISARM_DELAY" in params

    # Before the EKF and GPS are ready: arming is refused with a reason, and
    # GUIDED is acknowledged but does not stick.
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_FAILED
    assert "PreArm" in g.wait("STATUSTEXT", 2.0).text
    assert g.set_mode("GUIDED").result == mav.MAV_RESULT_ACCEPTED
    modes = [mode_of(g.heartbeat()) for _ in range(3)]
    assert modes[-1] == "STABILIZE", modes

    # Ready: GUIDED sticks, arming works; with no takeoff it disarms itself.
    assert g.wait("EKF_STATUS_REPORT", 10.0, lambda m: m.flags & 16) is not None
    assert g.wait("GPS_RAW_INT", 3.0, lambda m: m.fix_type >= 3) is not None
    g.c.mav.param_set_send(SYSID, 1, b"DISARM_DELAY", 2.0, mav.MAV_PARAM_TYPE_REAL32)
    assert g.wait("PARAM_VALUE", 2.0, lambda m: m.param_id == "DISARM_DELAY").param_value == 2.0
    assert g.set_mode("GUIDED").result == mav.MAV_RESULT_ACCEPTED
    assert [mode_of(g.heartbeat()) for _ in range(3)] == ["GUIDED"] * 3
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    assert g.wait("STATUSTEXT", 3.0 / SPEEDUP + 2.0, lambda m: "no takeoff" in m.text) is not None
    assert not g.heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED

    # Takeoff to 2 m: climbs over time at no more than WPNAV_SPEED_UP.
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 2.0).result == mav.MAV_RESULT_ACCEPTED
    climb = g.fly_until(lambda m: m.z < -1.95, 20)
    assert len(climb) > 4, "the climb takes time"
    assert max(-m.vz for m in climb) <= params["WPNAV_SPEED_UP"] / 100 * 1.1

    # Telemetry at a requested rate: LOCAL_POSITION_NED at 10 Hz of simulated time.
    assert g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     100_000).result == mav.MAV_RESULT_ACCEPTED
    stamps = [g.position().time_boot_ms for _ in range(12)][2:]
    assert 80 <= (stamps[-1] - stamps[0]) / (len(stamps) - 1) <= 120

    # A guided waypoint 4 m away: reached over time, within the speed limit.
    g.c.mav.set_position_target_local_ned_send(0, SYSID, 1, mav.MAV_FRAME_LOCAL_NED, 0xDF8, 3.0, 2.0, -2.5,
                                               0, 0, 0, 0, 0, 0, 0, 0)
    path = g.fly_until(lambda m: math.dist((m.x, m.y, m.z), (3.0, 2.0, -2.5)) < 0.1, 30)
    assert len(path) > 20
    assert max(math.hypot(m.vx, m.vy) for m in path) <= params["WPNAV_SPEED"] / 100 * 1.1
    steps = [math.dist((a.x, a.y, a.z), (b.x, b.y, b.z)) for a, b in zip(path, path[1:])]
    assert max(steps) < 0.1 * params["WPNAV_SPEED"] / 100 * 1.5, "no jumps between 10 Hz samples"
    target = g.wait("POSITION_TARGET_LOCAL_NED", 3.0)
    assert (target.x, target.y, target.z) == pytest.approx((3.0, 2.0, -2.5))

    # Land: descends and disarms on touchdown.
    assert g.command(mav.MAV_CMD_NAV_LAND).result == mav.MAV_RESULT_ACCEPTED
    g.fly_until(lambda m: m.z > -0.01, 30)
    deadline = time.monotonic() + 5
    while g.heartbeat().base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED:
        assert time.monotonic() < deadline, "still armed after landing"


def test_foreign_and_malformed_traffic_is_ignored(endpoint):
    """Commands for another system get no answer; garbage bytes on the link
    and a truncated frame do not stop it; a command for it still works."""
    url = endpoint()
    host, port = url.split(":")[1], int(url.split(":")[2])
    g = Gcs(url)
    assert g.heartbeat() is not None
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=SYSID + 1) is None, "another system's command"
    g.c.write(bytes(range(256)) * 8 + b"\xfd\x09\x00\x00")  # noise, then half a MAVLink 2 frame
    g.c.write(os.urandom(4096))
    # A frame the noise seemed to start may swallow what follows, up to the
    # longest MAVLink 2 frame (280 bytes); zeros close it without starting another.
    g.c.write(bytes(300))
    assert g.heartbeat() is not None
    assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION).result == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_DO_SET_ROI).result == mav.MAV_RESULT_UNSUPPORTED
    # a second connection while the first holds the port is not served, and does not break the first
    with socket.create_connection((host, port), timeout=2):
        assert g.heartbeat() is not None


def test_udp_listener_answers_whoever_writes(endpoint):
    """PX4-style: the endpoint listens on UDP and talks to the address that wrote last."""
    g = Gcs(endpoint(listen="udp:127.0.0.1:0").replace("udp:", "udpout:"))
    assert g.heartbeat() is not None


def test_signing_drops_unsigned_commands(endpoint):
    key = bytes(range(32))
    url = endpoint("--signing-key", key.hex())
    unsigned = Gcs(url)
    assert unsigned.heartbeat() is not None  # it signs what it sends; an unsigned reader still parses it
    assert unsigned.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION) is None
    unsigned.c.close()
    signed = Gcs(url, key=key)
    ack = signed.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED


def test_bad_arguments_are_refused(tmp_path):
    out = subprocess.run([sys.executable, "-m", "camnet.vehicle_links.sitl_quad", "--listen", "serial:/dev/null"],
                         capture_output=True, text=True, timeout=20)
    assert out.returncode != 0 and "expected tcp:HOST:PORT" in out.stderr
    out = subprocess.run([sys.executable, "-m", "camnet.vehicle_links.sitl_quad", "--param", "NOPE=1"],
                         capture_output=True, text=True, timeout=20)
    assert out.returncode == 2 and "unknown parameter" in out.stderr
    assert not list(Path(tmp_path).iterdir())


class Console:
    """MAVProxy's console: its output read line by line as it comes, and
    commands typed into it once what a pilot would wait for has shown."""

    def __init__(self, proc: subprocess.Popen) -> None:
        import threading

        self.proc, self.lines = proc, []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def type(self, line: str) -> int:
        """Type `line`; the index of the first output line after it."""
        at = len(self.lines)
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return at

    def wait(self, seen, timeout_s: float, what: str, *, since: int = 0, ask: str | None = None) -> str:
        """The first line from `since` on for which `seen(line)` holds, typing
        `ask` (a status request) every 0.5 s while there is none."""
        deadline, asked = time.monotonic() + timeout_s, 0.0
        while time.monotonic() < deadline:
            for line in self.lines[since:]:
                if seen(line):
                    return line
            if ask is not None and time.monotonic() - asked > 0.5:
                asked = time.monotonic()
                self.type(ask)
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never showed {what} within {timeout_s} s:\n" + "\n".join(self.lines[-40:]))


def local_position(line: str) -> tuple[float, float, float] | None:
    """x, y, z [m; NED] of a printed LOCAL_POSITION_NED, None for another line."""
    if "LOCAL_POSITION_NED {" not in line:
        return None
    return tuple(float(line.split(f"{k} : ")[1].split(",")[0]) for k in ("x", "y", "z"))  # type: ignore[return-value]


@pytest.mark.long
def test_mavproxy_flies_it(endpoint, tmp_path):
    """MAVProxy, a ground station of its own, typed at like a pilot would:
    mode guided, arm, takeoff, a guided waypoint, land, each once the console
    shows what the one before it did; it fetches the parameter list by
    itself."""
    mavproxy = Path(sys.executable).with_name("mavproxy.py")
    if not mavproxy.exists():
        pytest.skip("MAVProxy is not installed (make test installs it)")
    from camnet.vehicle_links.sitl_quad import EARTH_RADIUS_M, HOME

    url = endpoint("--startup-s", "2")
    lat = HOME[0] + math.degrees(1.0 / EARTH_RADIUS_M)  # 1 m north and 1 m east of home
    lon = HOME[1] + math.degrees(1.0 / (EARTH_RADIUS_M * math.cos(math.radians(HOME[0]))))
    proc = subprocess.Popen([sys.executable, str(mavproxy), f"--master={url}", f"--state-basedir={tmp_path}"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    console = Console(proc)
    try:
        console.wait(lambda line: "Detected vehicle" in line, 20, "the vehicle")
        console.wait(lambda line: "fix_type : 3" in line, 20, "a 3D GPS fix", ask="status GPS_RAW_INT")
        at = console.type("mode guided")
        console.wait(lambda line: "Mode GUIDED" in line, 10, "GUIDED", since=at)
        at = console.type("arm throttle")
        console.wait(lambda line: line.endswith("ARMED") and not line.endswith("DISARMED"), 10, "ARMED", since=at)
        at = console.type("takeoff 2")
        console.wait(lambda line: (p := local_position(line)) is not None and abs(p[2] + 2.0) < 0.05, 20,
                     "the vehicle at 2 m", since=at, ask="status LOCAL_POSITION_NED")
        at = console.type(f"guided {lat:.9f} {lon:.9f} 2")
        console.wait(lambda line: (p := local_position(line)) is not None and math.hypot(p[0] - 1.0, p[1] - 1.0)
                     < 0.05, 20, "the vehicle at the guided point", since=at, ask="status LOCAL_POSITION_NED")
        at = console.type("mode land")
        console.wait(lambda line: line.endswith("DISARMED"), 20, "landed and DISARMED", since=at)
        console.wait(lambda line: f"Received {len(DEFAULT_PARAMS)} parameters" in line, 30, "the parameter list")
        console.type("exit")
        proc.stdin.close()
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out = "\n".join(console.lines)
    for seen in ("Detected vehicle", "DO_SET_MODE: ACCEPTED", "COMPONENT_ARM_DISARM: ACCEPTED", "ARMED",
                 "NAV_TAKEOFF: ACCEPTED", "Mode LAND", "Land complete", "DISARMED",
                 f"Received {len(DEFAULT_PARAMS)} parameters"):
        assert seen in out, f"{seen!r} not in MAVProxy's output:\n{out[-3000:]}"
    x, y, _ = [p for p in map(local_position, console.lines) if p is not None][-1]
    assert math.hypot(x - 1.0, y - 1.0) < 0.05, (x, y)  # reached the guided point
