"""The MAVLink adapter against the SITL endpoint: the indoor experiment flown
over MAVLink, and the fault paths (arming refused, heartbeat lost, endpoint
killed, nothing listening, foreign and malformed traffic on the link).
Everything listens on 127.0.0.1, port 0; every process is stopped.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import wait_until

from camnet.vehicle_links.frames import LocalFrame
from camnet.vehicle_links.mavlink_link import LinkSettings, MavlinkVehicle

pytestmark = pytest.mark.integration
SITL_CONFIG = "configs/indoor_coverage_sitl.toml"


# --- the adapter alone, against one endpoint ---------------------------------


@pytest.fixture
def endpoint(tmp_path):
    procs = []

    def _start(*extra: str, listen: str = "tcp:127.0.0.1:0") -> tuple[str, subprocess.Popen]:
        port_file = tmp_path / f"port{len(procs)}"
        log = (tmp_path / f"endpoint{len(procs)}.log").open("w")
        proc = subprocess.Popen([sys.executable, "-m", "camnet.vehicle_links.sitl_quad", "--listen", listen,
                                 "--speedup", "4", "--startup-s", "2", "--port-file", str(port_file), *extra],
                                stdout=log, stderr=subprocess.STDOUT)
        log.close()
        procs.append(proc)
        deadline = time.monotonic() + 10
        while not port_file.exists():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        return port_file.read_text().strip(), proc

    yield _start
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
            p.kill()
        p.wait()


def link(url: str, **kw) -> MavlinkVehicle:
    kw = {"heartbeat_timeout_s": 2.0, "ready_timeout_s": 20.0, "command_timeout_s": 1.0, **kw}
    settings = LinkSettings(url=url, frame=LocalFrame((1.0, 2.0, 0.0)), takeoff_alt_m=1.0, **kw)
    v = MavlinkVehicle("test", settings)
    v.start()
    return v


def wait_phase(v: MavlinkVehicle, phases: tuple[str, ...], timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if v.status().phase in phases:
            return v.status().phase
        time.sleep(0.05)
    raise AssertionError(f"phase {v.status().phase!r} ({v.status().error}), wanted {phases}")


def wait_at(v: MavlinkVehicle, target: list[float], timeout_s: float, abs_m: float = 0.1) -> None:
    """Until the vehicle's reported position is within `abs_m` of `target` [m; ENU] on every axis."""
    wait_until(lambda: v.status().position_enu == pytest.approx(target, abs=abs_m), timeout_s,
               f"the vehicle at {target} (it is at {v.status().position_enu})")


def test_flies_then_reports_a_lost_heartbeat(endpoint):
    url, proc = endpoint()
    v = link(url)
    try:
        wait_phase(v, ("flying",), 30)
        st = wait_until(lambda: v.status() if v.status().battery_pct >= 0 else None, 5,
                        "a SYS_STATUS (1 Hz of simulated time)")
        assert st.mode == "GUIDED" and st.armed and st.sensors_healthy and 90 < st.battery_pct <= 100
        assert st.position_enu[2] == pytest.approx(1.0, abs=0.1)  # took off to 1 m above its origin
        v.set_waypoint([2.0, 2.5, 1.5])
        wait_at(v, [2.0, 2.5, 1.5], 10)
        proc.send_signal(signal.SIGSTOP)  # frozen: no more heartbeats
        t0 = time.monotonic()
        wait_phase(v, ("lost",), 5)
        assert 1.5 < time.monotonic() - t0 < 4.0 and "no HEARTBEAT" in v.status().error
    finally:
        v.stop()


def test_px4_conventions_offboard_over_udp(endpoint, tmp_path):
    """PX4 style: UDP, OFFBOARD entered only once setpoints stream, takeoff by
    a setpoint above, waypoints followed; when the stream stops the vehicle
    leaves OFFBOARD and holds."""
    url, proc = endpoint("--flavor", "px4", listen="udp:127.0.0.1:0")
    v = link(url.replace("udp:", "udpout:"))
    try:
        wait_phase(v, ("flying",), 30)
        assert v.status().mode == "OFFBOARD" and v.status().armed
        v.set_waypoint([1.5, 3.0, 1.2])
        wait_at(v, [1.5, 3.0, 1.2], 10)
    finally:
        v.stop()
    log = next(tmp_path.glob("endpoint*.log"))
    wait_log(log, "offboard signal lost", 5)  # no more setpoints
    assert "Mode OFFBOARD" in log.read_text()


def test_a_killed_endpoint_is_lost_at_once(endpoint):
    url, proc = endpoint()
    v = link(url)
    try:
        wait_phase(v, ("flying",), 30)
        proc.kill()
        t0 = time.monotonic()
        wait_phase(v, ("lost",), 5)
        assert time.monotonic() - t0 < 1.5 and "closed the connection" in v.status().error
    finally:
        v.stop()


def test_arming_refused_is_reported_with_the_vehicles_reason(endpoint):
    url, _ = endpoint("--param", "SIM_BATT_LOW=1")
    v = link(url, retries=2)
    try:
        wait_phase(v, ("failed",), 30)
        err = v.status().error
        assert "arming refused" in err and "Battery" in err, err
        assert not v.status().armed
    finally:
        v.stop()


def test_nothing_listening_fails_within_its_timeout():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    settings = LinkSettings(url=f"tcp:127.0.0.1:{port}", frame=LocalFrame(), takeoff_alt_m=1.0, ready_timeout_s=2.0)
    v = MavlinkVehicle("nobody", settings)
    t0 = time.monotonic()
    v.start()
    try:
        wait_phase(v, ("failed",), 10)
        assert time.monotonic() - t0 < 8.0 and "cannot connect" in v.status().error
    finally:
        v.stop()


class NoisyProxy:
    """Between adapter and endpoint: forwards both ways, and toward the
    adapter adds garbage bytes and another system's HEARTBEAT and position."""

    def __init__(self, target: tuple[str, int]) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.listen = socket.create_server(("127.0.0.1", 0))
        self.port = self.listen.getsockname()[1]
        self.target = target
        self.foreign = mavlink.MAVLink(None, srcSystem=99, srcComponent=1)
        self.stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        client, _ = self.listen.accept()
        upstream = socket.create_connection(self.target)
        for s in (client, upstream):
            s.settimeout(0.1)

        def pump(src: socket.socket, dst: socket.socket, noisy: bool) -> None:
            last = 0.0
            while not self.stop.is_set():
                try:
                    data = src.recv(4096)
                    if not data:
                        return
                    dst.sendall(data)
                except TimeoutError:
                    pass
                except OSError:
                    return
                if noisy and time.monotonic() - last > 0.2:
                    last = time.monotonic()
                    f = self.foreign
                    junk = (os.urandom(64) + bytes(300)
                            + f.heartbeat_encode(2, 3, 129, 4, 4).pack(f)
                            + f.local_position_ned_encode(0, 100.0, 100.0, -50.0, 0, 0, 0).pack(f))
                    try:
                        dst.sendall(junk)
                    except OSError:
                        return

        threading.Thread(target=pump, args=(upstream, client, True), daemon=True).start()
        pump(client, upstream, False)

    def close(self) -> None:
        self.stop.set()
        self.listen.close()


def test_foreign_and_malformed_traffic_on_the_link(endpoint):
    url, _ = endpoint()
    host, port = url.split(":")[1], int(url.split(":")[2])
    proxy = NoisyProxy((host, port))
    v = link(f"tcp:127.0.0.1:{proxy.port}", sysid=1)  # two systems on the link: the config names ours
    try:
        wait_phase(v, ("flying",), 40)
        wait_until(lambda: v.foreign >= 3, 5, "system 99's messages (the proxy adds them every 0.2 s)")
        st = v.status()
        assert st.position_enu[2] == pytest.approx(1.0, abs=0.15), "the position is the vehicle's, not system 99's"
    finally:
        v.stop()
        proxy.close()


def test_sim_refuses_an_external_vehicle(tmp_path):
    cfg_path = Path(tmp_path) / "ext.toml"
    text = Path(SITL_CONFIG).read_text().replace('vehicle = { kind = "sitl" }',
                                                 'vehicle = { kind = "mavlink", url = "tcp:127.0.0.1:5760" }', 1)
    cfg_path.write_text(text)
    out = subprocess.run([sys.executable, "-m", "camnet", "sim", str(cfg_path), "--runs-dir", str(tmp_path)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "cannot fly it; use `camnet up`" in out.stderr


def test_on_failure_retry_waits_out_a_slow_start(endpoint):
    """A vehicle that is not ready within the wait: `retry` goes round again
    and flies once it is; the failure it recovered from was reported."""
    url, _ = endpoint("--startup-s", "8")  # 2 s of wall time at x4
    v = link(url, on_failure="retry", ready_timeout_s=1.2)
    try:
        wait_phase(v, ("failed",), 10)
        assert "report ready" in v.status().error
        wait_phase(v, ("flying",), 30)
    finally:
        v.stop()


@pytest.mark.parametrize("policy, mode", [("hold", "BRAKE"), ("land", "LAND")])
def test_on_failure_holds_or_lands_an_airborne_vehicle(endpoint, policy, mode):
    """Takeoff that never reaches its altitude in time (a climb limited to
    2 cm/s): the vehicle is armed and in the air, so the policy holds it or
    lands it. A hold is BRAKE, which keeps its altitude: LOITER, with no RC
    throttle, would bring it down at the pilot's full rate."""
    url, _ = endpoint("--param", "WPNAV_SPEED_UP=2")
    v = link(url, on_failure=policy, ready_timeout_s=3.0)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and v.status().mode != mode:
            time.sleep(0.1)
        st = v.status()
        assert st.mode == mode and "takeoff altitude" in st.error, (st.phase, st.mode, st.error)
        assert st.failed, "the world takes a failed vehicle's robot out, whatever the policy did next"
        if policy == "hold":
            z0 = v.status().position_enu[2]
            time.sleep(2.0)  # the subject, not a wait: the hold keeps its altitude over 8 s of simulated time
            st = v.status()
            assert st.mode == "BRAKE" and st.armed and st.position_enu[2] == pytest.approx(z0, abs=0.05)
            v.land()  # the world removes the robot: the link, still up, lands what it holds
            wait_phase(v, ("landed",), 30)
            assert not v.status().armed
    finally:
        v.stop()


def test_a_lost_vehicle_that_comes_back_is_landed(endpoint):
    """Silent for longer than the heartbeat timeout, then back in GUIDED,
    armed, hovering: camnet declared it lost (its robot left the team), so
    the link, still listening, lands it and the endpoint ends on the ground,
    disarmed."""
    url, proc = endpoint()
    v = link(url)
    try:
        wait_phase(v, ("flying",), 30)
        proc.send_signal(signal.SIGSTOP)
        wait_phase(v, ("lost",), 5)
        time.sleep(1.0)  # the subject, not a wait: the vehicle stays silent a while after it was declared lost
        proc.send_signal(signal.SIGCONT)
        wait_phase(v, ("recovered", "landing", "landed"), 10)
        wait_phase(v, ("landed",), 30)
        st = v.status()
        assert not st.armed and st.failed and st.position_enu[2] == pytest.approx(0.0, abs=0.05)
        assert "heard again" in st.error
    finally:
        v.stop()


def wait_log(path: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text():
        assert time.monotonic() < deadline, f"{text!r} not in {path.name} within {timeout_s} s:\n{path.read_text()}"
        time.sleep(0.05)


@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_a_vehicle_lands_itself_when_camnet_stops_without_a_word(endpoint, tmp_path, flavor):
    """Issue 14, every path ends on the ground: camnet turns the autopilot's
    GCS failsafe on before it arms (FS_GCS_ENABLE / NAV_DLL_ACT, off as both
    autopilots ship), so a camnet that stops without landing anything (its
    world killed) leaves a vehicle that lands itself once camnet's
    HEARTBEAT has been silent for the failsafe's timeout."""
    px4 = flavor == "px4"
    name, value = ("NAV_DLL_ACT", 3) if px4 else ("FS_GCS_ENABLE", 5)
    url, proc = endpoint("--flavor", flavor, listen="udp:127.0.0.1:0" if px4 else "tcp:127.0.0.1:0")
    v = link(url.replace("udp:", "udpout:"))
    try:
        wait_phase(v, ("flying",), 30)
        assert any(f"set {name} = {value}" in t for t in v.status().texts), v.status().texts
    finally:
        v.stop()  # and nothing else: no landing asked for
    log = next(tmp_path.glob("endpoint*.log"))
    wait_log(log, "GCS Failsafe: LAND", 15)  # 5 s (ArduPilot) / 10 s (PX4) of simulated time at x4
    wait_log(log, "Land complete", 15)
    proc.terminate()
    proc.wait(10)
    assert "final state: mode LAND, disarmed, on the ground" in log.read_text()


class OneWayCut:
    """A UDP relay between camnet and an endpoint whose return path (vehicle
    to camnet) can be cut while camnet's path to the vehicle stays up."""

    def __init__(self, endpoint_url: str) -> None:
        _, host, port = endpoint_url.split(":")
        self.target = (host, int(port))
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # camnet sends here
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the endpoint answers here
        self.back.bind(("127.0.0.1", 0))
        self.camnet: tuple[str, int] | None = None
        self.cut = threading.Event()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.front.getsockname()[1]}"

    def _relay(self) -> None:
        import select

        while not self.done.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65536)
                if sock is self.front:
                    self.camnet = addr
                    self.back.sendto(data, self.target)
                elif self.camnet is not None and not self.cut.is_set():
                    self.front.sendto(data, self.camnet)

    def close(self) -> None:
        self.done.set()
        self.thread.join(2)
        self.front.close()
        self.back.close()


def test_a_removed_robots_vehicle_lost_one_way_is_still_told_to_land(endpoint, tmp_path):
    """camnet no longer hears the vehicle, but the vehicle hears camnet (its
    downlink failed): the robot leaves as lost, and the LAND its removal asks
    for still goes out, unacknowledged, and is flown."""
    url, _ = endpoint(listen="udp:127.0.0.1:0")
    relay = OneWayCut(url)
    v = link(relay.url)
    try:
        wait_phase(v, ("flying",), 30)
        relay.cut.set()
        wait_phase(v, ("lost",), 5)
        v.land()  # the world removes the lost robot
        log = next(tmp_path.glob("endpoint*.log"))
        wait_log(log, "Land complete", 15)
        assert v.status().phase == "lost", "camnet still hears nothing"
    finally:
        v.stop()
        relay.close()


def test_a_lost_vehicle_is_told_to_land_when_the_world_closes(endpoint, tmp_path):
    """The world closing lands what it flies, a lost vehicle too: its
    landing counts as confirmed only once the LAND has gone out to it, so
    the world's close waits for that before it stops the link."""
    url, proc = endpoint()
    v = link(url, gcs_failsafe="ignore")  # no failsafe to land it: only camnet's LAND can
    try:
        wait_phase(v, ("flying",), 30)
        proc.send_signal(signal.SIGSTOP)
        wait_phase(v, ("lost",), 5)
        v.land()  # World.close: land, at most 1 s for the confirmations, then stop
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and not v.landing_confirmed():
            time.sleep(0.02)
        assert v.landing_confirmed()
    finally:
        v.stop()
        proc.send_signal(signal.SIGCONT)
    wait_log(next(tmp_path.glob("endpoint*.log")), "Land complete", 15)


def test_gcs_failsafe_required_refuses_a_vehicle_whose_failsafe_is_off(endpoint):
    url, _ = endpoint()
    v = link(url, gcs_failsafe="require")
    try:
        wait_phase(v, ("failed",), 30)
        st = v.status()
        assert "FS_GCS_ENABLE = 0" in st.error and "set FS_GCS_ENABLE = 5" in st.error and not st.armed
    finally:
        v.stop()
    url, _ = endpoint("--param", "FS_GCS_ENABLE=1", "--param", "SYSID_MYGCS=200")  # on (RTL): left as set
    v = link(url, gcs_failsafe="require")
    try:
        wait_phase(v, ("flying",), 30)
        assert not any("set FS_GCS_ENABLE" in t for t in v.status().texts)
        assert any("SYSID_MYGCS = 200: the vehicle's GCS failsafe watches system 200, not camnet" in t
                   for t in v.status().texts), v.status().texts
    finally:
        v.stop()


def test_a_lost_vehicle_that_comes_back_rejoins_when_the_config_says_so(endpoint):
    """on_recovery = "rejoin": silent past the timeout, the robot leaves (the
    world's landing request for it is not acted on); back, armed, in
    GUIDED, in the air, the vehicle is held where it is (`rejoining`), and
    once the world takes it back it follows waypoints again."""
    url, proc = endpoint()
    v = link(url, on_recovery="rejoin")
    try:
        wait_phase(v, ("flying",), 30)
        proc.send_signal(signal.SIGSTOP)
        wait_phase(v, ("lost",), 5)
        v.land(for_loss=True)  # the world removing the robot because its vehicle is lost
        time.sleep(1.0)  # the subject, not a wait: still silent a while after the loss (and the landing request)
        proc.send_signal(signal.SIGCONT)
        wait_phase(v, ("rejoining",), 10)
        held = v.status().position_enu
        time.sleep(2.0)  # the subject, not a wait: held over 8 s of simulated time, with camnet's setpoint where
        # it was (BRAKE-like)
        st = v.status()
        assert st.mode == "GUIDED" and st.armed and st.position_enu == pytest.approx(held, abs=0.1)
        assert st.position_enu[2] > 0.5 and "heard again" in st.error
        assert v.rejoined() and v.status().phase == "flying" and not v.status().failed
        v.set_waypoint([1.5, 2.5, 1.2])
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and abs(v.status().position_enu[0] - 1.5) > 0.1:
            time.sleep(0.1)
        assert v.status().position_enu == pytest.approx([1.5, 2.5, 1.2], abs=0.1)
        v.land()  # and a landing asked for now is flown
        wait_phase(v, ("landed",), 30)
    finally:
        v.stop()


def test_a_wrong_system_id_says_which_systems_were_heard(endpoint):
    url, _ = endpoint("--sysid", "3")
    v = link(url, sysid=9, ready_timeout_s=3.0, retries=1)
    try:
        wait_phase(v, ("failed",), 20)
        err = v.status().error
        assert "HEARTBEAT" in err and "system 3" in err and "vehicle.sysid = 9" in err, err
    finally:
        v.stop()


def test_not_ready_names_the_missing_conditions_not_an_old_text(endpoint):
    """No GPS: the EKF never has a horizontal position. The failure names
    the flags that are missing and the fix type, and quotes nothing the
    vehicle said before the wait began."""
    url, _ = endpoint("--param", "SIM_GPS1_ENABLE=0")  # ArduPilot 4.6+ SITL's name
    v = link(url, ready_timeout_s=3.0, retries=1)
    try:
        wait_phase(v, ("failed",), 20)
        err = v.status().error
        assert "report ready" in err and "POS_HORIZ_ABS" in err and "GPS fix NO_FIX" in err, err
    finally:
        v.stop()


def test_signing_key_from_config(endpoint):
    key = bytes(range(1, 33))
    url, _ = endpoint("--signing-key", key.hex())
    signed = link(url, signing_key=key)
    try:
        wait_phase(signed, ("flying",), 30)
    finally:
        signed.stop()
    url2, _ = endpoint("--signing-key", key.hex())
    unsigned = link(url2, retries=1)
    try:
        wait_phase(unsigned, ("failed",), 20)
        err = unsigned.status().error
        assert "no COMMAND_ACK" in err, "an unsigned client is not obeyed"
        assert "signs its messages" in err and "signing_key" in err, err
    finally:
        unsigned.stop()
