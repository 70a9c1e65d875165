"""A SITL-style quadrotor endpoint: one process per vehicle that speaks
MAVLink 2 like ArduPilot Copter in SITL, around `QuadAutopilot`.

    python -m camnet.vehicle_links.sitl_quad --listen tcp:127.0.0.1:5760 --sysid 1

`--listen tcp:HOST:PORT` serves one ground station over TCP (ArduPilot's
5760 + 10 per instance); `udp:HOST:PORT` listens for UDP and answers the
address that last wrote (PX4's 14540 + instance on the ground-station side).
Port 0 takes a free port; `--port-file` receives the address actually bound,
for whoever started the process. `--speedup` runs simulated time faster than
the wall, like SITL's option of that name.

What it does: a 1 Hz HEARTBEAT (quadrotor, ArduPilot, custom mode, armed
flag, system status); SYS_STATUS, GPS_RAW_INT, EKF_STATUS_REPORT,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE and
POSITION_TARGET_LOCAL_NED at default rates a client may change with
SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM; RC_CHANNELS_OVERRIDE (the
throttle, which LOITER climbs by); COMMAND_LONG (arm/disarm,
takeoff, land, RTL, set mode, set message interval, request message) each
answered with COMMAND_ACK; SET_MODE; SET_POSITION_TARGET_LOCAL_NED; a
fly-to point by latitude/longitude (COMMAND_INT DO_REPOSITION, or
MISSION_ITEM(_INT) with current = 2, as MAVProxy's `guided` sends);
PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET with PARAM_VALUE;
a ground station's HEARTBEAT, which the GCS failsafe watches (FS_GCS_ENABLE);
STATUSTEXT for what the autopilot says. Messages addressed to another system
are ignored, and bad bytes are skipped by the parser; both are counted.
With `--signing-key HEX` (32 bytes) it signs what it sends and drops
unsigned or wrongly signed messages.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from camnet.vehicle_links.quad import MODE_NAMES, MODES, PX4_MODE_NAMES, PX4_MODES, QuadAutopilot, Result  # noqa: E402

mav = mavutil.mavlink
PHYSICS_DT_S = 0.02  # 50 Hz: the position loop of a small copter
EARTH_RADIUS_M = 6378137.0
HOME = (-35.363261, 149.165230, 584.0)  # ArduPilot SITL's default home (CMAC), deg, deg, m AMSL

# default stream intervals [s of simulated time]; HEARTBEAT is always 1 Hz
DEFAULT_INTERVALS = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    mav.MAVLINK_MSG_ID_ATTITUDE: 0.25,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.5,
}
# REQUEST_DATA_STREAM groups (legacy, as MAVProxy asks) -> messages
STREAM_GROUPS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
                                          mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
    mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,),
}
POSITION_IGNORED = 0b0000_0000_0111  # type_mask bits 0-2: position ignored
YAW_IGNORED = 1 << 10


def log(text: str) -> None:
    from camnet.runtime.proc import log as process_log

    process_log("sitl_quad", text)


@dataclass
class Endpoint:
    conn: Any  # a pymavlink mavfile
    sysid: int
    ap: QuadAutopilot
    intervals: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_INTERVALS))
    next_send: dict[int, float] = field(default_factory=dict)
    next_heartbeat_s: float = 0.0
    dropped: Counter[str] = field(default_factory=Counter)
    boot_wall: float = field(default_factory=time.monotonic)

    # --- sending --------------------------------------------------------------

    def boot_ms(self) -> int:
        return int(self.ap.t_s * 1000) & 0xFFFFFFFF

    def heartbeat(self) -> None:
        ap = self.ap
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if ap.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        px4 = ap.flavor == "px4"
        if ap.mode in ("GUIDED", "OFFBOARD"):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR,
                                     mav.MAV_AUTOPILOT_PX4 if px4 else mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                     (PX4_MODES if px4 else MODES)[ap.mode], ap.system_status())

    def send(self, msg_id: int) -> None:
        ap, m = self.ap, self.conn.mav
        n, e, d = (float(v) for v in ap.pos)
        vn, ve, vd = (float(v) for v in ap.vel)
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                       | mav.MAV_SYS_STATUS_SENSOR_GPS)
            healthy = sensors if ap.ready() else sensors & ~mav.MAV_SYS_STATUS_SENSOR_GPS
            pct = ap.battery_pct()
            m.sys_status_send(sensors, sensors, healthy, 150, int(10500 + 2100 * pct / 100), -1, int(pct),
                              0, 0, 0, 0, 0, 0)
        elif msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            lat, lon, alt = self.global_position()
            m.gps_raw_int_send(int(ap.t_s * 1e6), ap.gps_fix_type(), int(lat * 1e7), int(lon * 1e7),
                               int(alt * 1000), 80, 120, int(math.hypot(vn, ve) * 100), 0,
                               12 if ap.ready() else 0)
        elif msg_id == mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            m.ekf_status_report_send(ap.ekf_flags(), 0.1, 0.1, 0.1, 0.1, 0.0)
        elif msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            m.local_position_ned_send(self.boot_ms(), n, e, d, vn, ve, vd)
        elif msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = self.global_position()
            heading = int(math.degrees(ap.yaw) % 360 * 100)
            m.global_position_int_send(self.boot_ms(), int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                       int(-d * 1000), int(vn * 100), int(ve * 100), int(vd * 100), heading)
        elif msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = ap.attitude()
            m.attitude_send(self.boot_ms(), roll, pitch, yaw, 0.0, 0.0, 0.0)
        elif msg_id == mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
            t = ap.target if ap.target is not None else ap.pos
            m.position_target_local_ned_send(self.boot_ms(), mav.MAV_FRAME_LOCAL_NED, 0xDF8,
                                             float(t[0]), float(t[1]), float(t[2]), 0, 0, 0, 0, 0, 0, 0, 0)
        elif msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = HOME
            m.home_position_send(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0)

    def global_position(self) -> tuple[float, float, float]:
        n, e, d = self.ap.pos
        lat = HOME[0] + math.degrees(n / EARTH_RADIUS_M)
        lon = HOME[1] + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(HOME[0]))))
        return lat, lon, HOME[2] - d

    def ack(self, command: int, result: int, to: Any = None) -> None:
        src = (to.get_srcSystem(), to.get_srcComponent()) if to is not None else (0, 0)
        self.conn.mav.command_ack_send(command, result, 0, 0, *src)

    def param_value(self, name: str, index: int) -> None:
        self.conn.mav.param_value_send(name.encode(), self.ap.params[name], mav.MAV_PARAM_TYPE_REAL32,
                                       len(self.ap.params), index)

    # --- receiving -----------------------------------------------------------

    def for_me(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            self.dropped["foreign_system"] += 1
            return False
        return True

    def handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.dropped["bad_data"] += 1
            return
        ap = self.ap
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS and (ap.flavor == "px4" or
                                                 msg.get_srcSystem() == int(ap.params["SYSID_MYGCS"])):
                ap.gcs_heartbeat()
            return
        if kind in ("SYSTEM_TIME", "TIMESYNC") or not self.for_me(msg):
            return
        if kind == "COMMAND_LONG":
            self.command(msg)
        elif kind == "SET_MODE":
            names = PX4_MODE_NAMES if ap.flavor == "px4" else MODE_NAMES
            self.ack(mav.MAV_CMD_DO_SET_MODE, ap.set_mode(names.get(msg.custom_mode, "?")), msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or msg.type_mask & POSITION_IGNORED:
                self.dropped["unsupported_target"] += 1
                return
            yaw = None if msg.type_mask & YAW_IGNORED else float(msg.yaw)
            if not ap.set_target([msg.x, msg.y, msg.z], yaw):
                self.dropped["target_not_in_guided_flight"] += 1
        elif kind == "COMMAND_INT":
            if msg.command == mav.MAV_CMD_DO_REPOSITION:  # "fly to here" by latitude/longitude (MAVProxy's guided)
                if int(msg.param2) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE and ap.mode != "GUIDED":
                    ap.set_mode("GUIDED")
                ok = self.global_target(msg.frame, msg.x * 1e-7, msg.y * 1e-7, msg.z)
                self.ack(msg.command, Result.ACCEPTED if ok else Result.FAILED, msg)
            else:
                self.ack(msg.command, Result.UNSUPPORTED, msg)
        elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT") and msg.current == 2:
            self.guided_item(msg)  # a ground station's "fly to here" (ArduPilot's guided waypoint)
        elif kind == "PARAM_REQUEST_LIST":
            for k, name in enumerate(ap.params):
                self.param_value(name, k)
        elif kind == "PARAM_REQUEST_READ":
            names = list(ap.params)
            name = msg.param_id if msg.param_index < 0 else (names[msg.param_index]
                                                              if msg.param_index < len(names) else "")
            if name in ap.params:
                self.param_value(name, names.index(name))
        elif kind == "PARAM_SET":
            if ap.set_param(msg.param_id, msg.param_value):
                self.param_value(msg.param_id, list(ap.params).index(msg.param_id))
                if msg.param_id == "SYSID_THISMAV":
                    log("SYSID_THISMAV changed: takes effect at the next start")
        elif kind == "RC_CHANNELS_OVERRIDE":  # the throttle stick (LOITER's climb rate); 0 / 65535: released
            pwm = int(msg.chan3_raw)
            ap.throttle_pwm = pwm if 1000 <= pwm <= 2000 else 1000
        elif kind == "REQUEST_DATA_STREAM":
            groups = list(STREAM_GROUPS) if msg.req_stream_id == mav.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
            for g in groups:
                for msg_id in STREAM_GROUPS.get(g, ()):
                    self.set_interval(msg_id, 1.0 / msg.req_message_rate if msg.start_stop and
                                      msg.req_message_rate > 0 else -1.0)
        else:
            self.dropped[f"unhandled_{kind}"] += 1

    def guided_item(self, msg: Any) -> None:
        """MISSION_ITEM(_INT) with current = 2: a position target by latitude,
        longitude and altitude above home (or local NED), answered with
        MISSION_ACK as ArduPilot does."""
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
        if msg.frame == mav.MAV_FRAME_LOCAL_NED:
            ok = self.ap.set_target([float(msg.x), float(msg.y), float(msg.z)])
        else:
            ok = self.global_target(msg.frame, msg.x * scale, msg.y * scale, msg.z)
        self.conn.mav.mission_ack_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                       mav.MAV_MISSION_ACCEPTED if ok else mav.MAV_MISSION_ERROR)

    def global_target(self, frame: int, lat: float, lon: float, alt: float) -> bool:
        """A target by latitude, longitude [deg] and altitude above home [m]."""
        if frame not in (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            self.dropped["unsupported_frame"] += 1
            return False
        n = math.radians(lat - HOME[0]) * EARTH_RADIUS_M
        e = math.radians(lon - HOME[1]) * EARTH_RADIUS_M * math.cos(math.radians(HOME[0]))
        return self.ap.set_target([n, e, -float(alt)])

    def set_interval(self, msg_id: int, interval_s: float) -> None:
        if interval_s < 0:
            self.intervals.pop(msg_id, None)
        else:
            self.intervals[msg_id] = interval_s
            self.next_send[msg_id] = self.ap.t_s

    def command(self, msg: Any) -> None:
        ap, c = self.ap, msg.command
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(msg.param2) == 21196
            self.ack(c, ap.arm(force=force) if msg.param1 >= 0.5 else ap.disarm(force=force), msg)
        elif c == mav.MAV_CMD_NAV_TAKEOFF:
            self.ack(c, ap.takeoff(float(msg.param7)), msg)
        elif c == mav.MAV_CMD_NAV_LAND:
            self.ack(c, ap.land(), msg)
        elif c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.ack(c, ap.rtl(), msg)
        elif c == mav.MAV_CMD_DO_SET_MODE:
            custom = int(msg.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if ap.flavor == "px4":  # param2 the main mode, param3 the sub mode
                name = PX4_MODE_NAMES.get((int(msg.param2) << 16) | (int(msg.param3) << 24), "?")
            else:
                name = MODE_NAMES.get(int(msg.param2), "?")
            name = name if custom else "?"
            self.ack(c, ap.set_mode(name), msg)
        elif c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, us = int(msg.param1), float(msg.param2)
            if msg_id not in DEFAULT_INTERVALS:
                self.ack(c, Result.UNSUPPORTED, msg)
                return
            self.set_interval(msg_id, DEFAULT_INTERVALS[msg_id] if us == 0 else (-1.0 if us < 0 else us / 1e6))
            self.ack(c, Result.ACCEPTED, msg)
        elif c == mav.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(msg.param1)
            if msg_id in DEFAULT_INTERVALS or msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
                self.ack(c, Result.ACCEPTED, msg)
                self.send(msg_id)
            else:
                self.ack(c, Result.UNSUPPORTED, msg)
        else:
            self.ack(c, Result.UNSUPPORTED, msg)

    # --- the loop --------------------------------------------------------------

    def poll(self) -> None:
        while True:
            try:
                msg = self.conn.recv_msg()
            except Exception as err:  # a parser fault on hostile bytes: skip them, go on
                self.dropped[f"parse_{type(err).__name__}"] += 1
                continue
            if msg is None:
                return
            try:
                self.handle(msg)
            except Exception as err:  # a well-formed message with absurd fields
                self.dropped[f"handler_{type(err).__name__}"] += 1

    def emit(self) -> None:
        t = self.ap.t_s
        if t >= self.next_heartbeat_s:
            self.next_heartbeat_s = t + 1.0
            self.heartbeat()
        for msg_id, interval in list(self.intervals.items()):
            if t >= self.next_send.get(msg_id, 0.0):
                self.next_send[msg_id] = t + max(interval, PHYSICS_DT_S)
                self.send(msg_id)
        while self.ap.texts:
            severity, text = self.ap.texts.popleft()
            self.conn.mav.statustext_send(severity, text.encode())
            log(f"STATUSTEXT {text}")


def open_listener(listen: str, sysid: int) -> tuple[Any, str]:
    """A pymavlink listener on tcp:HOST:PORT or udp:HOST:PORT, and the
    address it bound (the port filled in)."""
    proto, _, addr = listen.partition(":")
    if proto not in ("tcp", "udp") or ":" not in addr:
        raise ValueError(f"--listen: expected tcp:HOST:PORT or udp:HOST:PORT, got {listen!r}")
    conn = mavutil.mavlink_connection(f"{proto}in:{addr}", source_system=sysid, source_component=1)
    sock = conn.listen if proto == "tcp" else conn.port
    host, port = sock.getsockname()[:2]
    return conn, f"{proto}:{host}:{port}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m camnet.vehicle_links.sitl_quad", description=__doc__.split("\n")[0])
    p.add_argument("--listen", default="tcp:127.0.0.1:5760", help="tcp:HOST:PORT or udp:HOST:PORT (port 0: free)")
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--flavor", choices=["ardupilot", "px4"], default="ardupilot",
                   help="whose conventions: ArduPilot Copter (GUIDED) or PX4 (OFFBOARD, no EKF_STATUS_REPORT)")
    p.add_argument("--port-file", type=Path, help="write the bound address here once listening")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--startup-s", type=float, default=3.0, help="simulated seconds before EKF and GPS are ready")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="set a parameter at start")
    p.add_argument("--signing-key", help="MAVLink 2 signing key, 64 hex digits")
    p.add_argument("--duration", type=float, default=None, help="exit after this many simulated seconds")
    a = p.parse_args(argv)
    if not 1 <= a.sysid <= 255 or a.speedup <= 0:
        p.error("--sysid must be 1..255 and --speedup > 0")
    ap = QuadAutopilot(startup_s=a.startup_s, flavor=a.flavor)
    ap.params["SYSID_THISMAV"] = float(a.sysid)
    for pair in a.param:
        name, _, value = pair.partition("=")
        try:
            ok = ap.set_param(name, float(value))
        except ValueError:
            ok = False
        if not ok:
            p.error(f"--param {pair!r}: unknown parameter or not a number")
    try:
        conn, bound = open_listener(a.listen, a.sysid)
    except (ValueError, OSError) as err:
        p.error(str(err))
    if a.signing_key:
        key = bytes.fromhex(a.signing_key)
        if len(key) != 32:
            p.error("--signing-key must be 32 bytes (64 hex digits)")
        conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False)
    if a.port_file:
        tmp = a.port_file.with_suffix(".tmp")
        tmp.write_text(bound + "\n")
        tmp.replace(a.port_file)  # whoever waits for it never reads half a line
    log(f"sysid {a.sysid} ({a.flavor}) listening on {bound}, x{a.speedup} time, ready after {a.startup_s:.1f} s")
    from camnet.runtime.proc import LAUNCHER_PID_ENV, stop_event

    stop = stop_event(death_signal=signal.SIGKILL)  # SIGTERM/SIGINT, or the launcher gone
    if LAUNCHER_PID_ENV in os.environ:
        # Started by `camnet up`: a terminal's Ctrl-C reaches the whole group, and a vehicle must outlive the
        # world that lands it as it closes, as a real autopilot would; the launcher stops us after the world.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    ep = Endpoint(conn, a.sysid, ap)
    if a.flavor == "px4":
        ep.intervals.pop(mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, None)  # PX4 reports ESTIMATOR_STATUS instead
    wall0 = time.monotonic()
    try:
        while not stop.is_set() and (a.duration is None or ap.t_s < a.duration):
            ep.poll()
            ap.step(PHYSICS_DT_S)
            ep.emit()
            lag = wall0 + ap.t_s / a.speedup - time.monotonic()
            if lag > 0:
                time.sleep(lag)
            elif lag < -1.0:
                wall0 -= lag  # fell behind (a stopped process): slip, do not burst
    finally:
        log(f"stopping at t={ap.t_s:.1f}s: {dict(ep.dropped)} dropped")
        log(f"final state: mode {ap.mode}, {'armed' if ap.armed else 'disarmed'}, "
            f"{'on the ground' if ap.landed else 'in the air'}, altitude {-ap.pos[2]:.2f} m")
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
