"""The MAVLink adapter: one vehicle, driven the way a careful ground station
drives a real autopilot, on a thread of its own so a slow or silent vehicle
never stalls the world clock.

Sequence (each wait bounded):
connect -> first HEARTBEAT of the vehicle (its system id, its autopilot:
ArduPilot or PX4) -> request telemetry rates (SET_MESSAGE_INTERVAL) -> wait
until the vehicle reports itself ready (HEARTBEAT system status STANDBY,
EKF_STATUS_REPORT position flags where the autopilot sends them, a 3-D GPS
fix where it reports GPS) -> guided mode (ArduPilot GUIDED; PX4 OFFBOARD,
after a second of setpoints, as PX4 requires), confirmed in two successive
HEARTBEATs and requested again when the vehicle reverted it -> arm, retried
while a pre-arm check refuses it (its STATUSTEXT is the reason reported) ->
takeoff at once (ArduPilot MAV_CMD_NAV_TAKEOFF; PX4 a setpoint above) -> when
at altitude, `flying`: SET_POSITION_TARGET_LOCAL_NED streamed at
`setpoint_hz` (>= 4 Hz, so PX4 stays in OFFBOARD) with the latest waypoint;
LOCAL_POSITION_NED and ATTITUDE are the robot's state.

A HEARTBEAT silence longer than `heartbeat_timeout_s` is `lost`; the link
keeps listening (and reconnecting, over TCP), and a lost vehicle that comes
back is `recovered` and landed at once: its robot has left the team, and
nothing else would command it. With `on_recovery = "rejoin"` one that comes
back still armed in the air in GUIDED / OFFBOARD is held where it is
(`rejoining`) until the world takes its robot back (`rejoined`, then
`flying`) or asks it to land; the landing asked for while it was lost (its
robot leaving for the loss) is not acted on. A step that fails after its retries is
handled per `on_failure`: `land`, `hold` (ArduPilot BRAKE, which holds
position and altitude without RC input, where LOITER would descend at the
pilot's full rate; PX4 AUTO.LOITER), or `retry` the sequence. A failure says
what was missing (the readiness conditions by name, other systems heard,
signed traffic camnet cannot sign) and what the vehicle said since the step
began. ENU <-> NED is `vehicle_links.frames.LocalFrame`.

camnet's 1 Hz HEARTBEAT is the vehicle's ground-station link, and the
autopilot's own GCS failsafe is the one thing that can land it should camnet
stop without a word (its world process killed, its host gone): before the
vehicle is armed, `gcs_failsafe = "set"` reads ArduPilot's FS_GCS_ENABLE
(PX4: NAV_DLL_ACT) and, where it is off, sets it to land; `"require"` refuses
to fly a vehicle whose failsafe is off, saying what to set; `"ignore"` leaves
it alone.
"""

from __future__ import annotations

import math
import os
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from camnet.vehicle_links.frames import LocalFrame  # noqa: E402
from camnet.vehicle_links.status import VehicleStatus  # noqa: E402

mav = mavutil.mavlink
FloatArray = npt.NDArray[np.float64]

POS_ONLY_MASK = 0xDF8  # SET_POSITION_TARGET_LOCAL_NED: position only (velocity, acceleration, yaw ignored)
POS_YAW_MASK = 0x9F8  # position and yaw
EKF_READY = 1 | 2 | 8 | 16 | 32  # attitude, horizontal velocity, horizontal position (rel, abs), vertical position
EKF_FLAG_NAMES = {1: "ATTITUDE", 2: "VELOCITY_HORIZ", 4: "VELOCITY_VERT", 8: "POS_HORIZ_REL", 16: "POS_HORIZ_ABS",
                  32: "POS_VERT_ABS", 64: "POS_VERT_AGL", 128: "CONST_POS_MODE", 256: "PRED_POS_HORIZ_REL",
                  512: "PRED_POS_HORIZ_ABS"}
GPS_FIX_NAMES = {0: "NO_GPS", 1: "NO_FIX", 2: "2D_FIX", 3: "3D_FIX", 4: "DGPS", 5: "RTK_FLOAT", 6: "RTK_FIXED"}
STATE_NAMES = {0: "UNINIT", 1: "BOOT", 2: "CALIBRATING", 3: "STANDBY", 4: "ACTIVE", 5: "CRITICAL", 6: "EMERGENCY",
               7: "POWEROFF", 8: "FLIGHT_TERMINATION"}
ARDUPILOT_MODES = {"GUIDED": 4, "LOITER": 5, "LAND": 9, "RTL": 6, "STABILIZE": 0, "BRAKE": 17}
HOLD_MODE = {"ardupilot": "BRAKE", "px4": "LOITER"}  # on_failure = "hold": position and altitude, no RC needed
REACH_MARGIN_S = 10.0  # the flight to the start: climb-out, acceleration, settling within 0.3 m
# The ground-station failsafe, per autopilot: its parameter, the value that lands, and its timeout parameter.
GCS_FAILSAFE = {"ardupilot": ("FS_GCS_ENABLE", 5, "FS_GCS_TIMEOUT"), "px4": ("NAV_DLL_ACT", 3, "COM_DL_LOSS_T")}
INT_PARAM_TYPES = range(mav.MAV_PARAM_TYPE_UINT8, mav.MAV_PARAM_TYPE_INT32 + 1)
PX4_MODES = {"OFFBOARD": 6 << 16, "LOITER": (4 << 16) | (3 << 24), "LAND": (4 << 16) | (6 << 24),
             "RTL": (4 << 16) | (5 << 24), "POSCTL": 3 << 16, "MANUAL": 1 << 16}


class LinkFailure(Exception):
    """A step of the sequence failed after its retries; the message says why."""


@dataclass(frozen=True)
class LinkSettings:
    url: str  # pymavlink: tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, or a serial device
    frame: LocalFrame
    takeoff_alt_m: float  # above the local origin
    sysid: int | None = None  # the vehicle's system id; None takes the first vehicle heard
    flavor: str = "auto"  # auto | ardupilot | px4
    setpoint_hz: float = 10.0
    heartbeat_timeout_s: float = 3.0
    ready_timeout_s: float = 60.0
    command_timeout_s: float = 2.0
    retries: int = 3
    on_failure: str = "land"  # land | hold | retry
    signing_key: bytes | None = None
    use_yaw: bool = False
    start_enu: tuple[float, float, float] | None = None  # flown to after the takeoff, before `flying`
    speed_mps: float = 0.0  # the vehicle's horizontal speed (WPNAV_SPEED) for the flight to the start; 0: unknown
    gcs_failsafe: str = "set"  # set | require | ignore: the autopilot's own landing should camnet stop
    on_recovery: str = "land"  # land | rejoin: a lost vehicle heard again
    rejoin_within_s: float = 30.0  # on_recovery = "rejoin": lost longer than this, it is landed instead

    def reach_timeout_s(self, distance_m: float) -> float:
        """How long the flight to the start may take: twice the distance at
        the configured speed, plus REACH_MARGIN_S (with no speed known,
        `ready_timeout_s`)."""
        if self.speed_mps <= 0.0:
            return self.ready_timeout_s
        return REACH_MARGIN_S + 2.0 * distance_m / self.speed_mps

    def sequence_bound_s(self) -> float:
        """The longest the whole sequence (connect to flying at the start)
        can take with every wait at its bound, every command at its
        retries, and (`retry`) every round: the world's wait before its
        clock starts."""
        command = self.retries * self.command_timeout_s
        mode = self.retries * (command + 3.0 * self.heartbeat_timeout_s + 1.0) + 1.0
        arm = self.retries * (command + 2.0) + 2.0 * self.command_timeout_s
        takeoff_point = self.frame.to_enu(np.array([0.0, 0.0, -self.takeoff_alt_m]))
        reach = 0.0 if self.start_enu is None else \
            self.reach_timeout_s(float(np.linalg.norm(np.asarray(self.start_enu) - takeoff_point)))
        one = 3.0 * self.ready_timeout_s + 9 * command + mode + arm + command + self.ready_timeout_s + reach
        rounds = self.retries if self.on_failure == "retry" else 1
        return rounds * one + (rounds - 1) * 2.0


@dataclass
class MavlinkVehicle:
    name: str
    settings: LinkSettings
    phase: str = "starting"
    error: str = ""
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _land: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _conn: Any = None
    _target_sys: int = 0
    _target_comp: int = 1
    _flavor: str = ""
    _hb_mono: float = 0.0
    _hb: Any = None
    _mode: str = "?"
    _armed: bool = False
    _system_status: int = 0
    _ekf_flags: int | None = None
    _gps_fix: int | None = None
    _pos_ned: FloatArray | None = None
    _yaw_ned: float | None = None
    _setpoint_enu: FloatArray | None = None
    _setpoint_yaw_enu: float | None = None
    _acks: dict[int, int] = field(default_factory=dict)
    _params: dict[str, tuple[float, int]] = field(default_factory=dict)  # PARAM_VALUE: (value, MAV_PARAM_TYPE)
    _texts: deque[str] = field(default_factory=lambda: deque(maxlen=8))
    _text_times: deque[float] = field(default_factory=lambda: deque(maxlen=8))  # monotonic, one per text
    _phase_since: float = 0.0  # monotonic time the current phase began
    _foreign_systems: set[int] = field(default_factory=set)  # other systems' heartbeats heard
    _signed_seen: bool = False  # the vehicle signs what it sends
    _last_gcs_hb: float = 0.0
    foreign: int = 0
    bad: int = 0
    _eof: bool = False
    _streaming: bool = False  # setpoints go out at setpoint_hz from every wait, once started
    _last_setpoint: float = 0.0
    _warned_others: bool = False
    _battery_pct: float = -1.0
    _sensors_healthy: bool = True
    _failed: bool = False  # sticky: a step failed for good (whatever was done after)
    _land_acked: threading.Event = field(default_factory=threading.Event)
    _blind_land_sent: threading.Event = field(default_factory=threading.Event)  # LAND sent to it while lost
    _lost_since: float = 0.0  # monotonic time it was last declared lost

    # --- the world's side (any thread) ---------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=f"mavlink-{self.name}", daemon=True)
        self._thread.start()

    def set_waypoint(self, p_enu: FloatArray, yaw_enu: float | None = None) -> None:
        p = np.asarray(p_enu, float)[:3]
        if np.all(np.isfinite(p)):
            with self._lock:
                self._setpoint_enu = p.copy()
                self._setpoint_yaw_enu = yaw_enu

    def land(self, *, for_loss: bool = False) -> None:
        """Bring it down (the robot is removed, the world closes); the link
        stays until it has landed. With `on_recovery = "rejoin"`, the
        landing of a robot leaving because this vehicle is lost
        (`for_loss`) is not acted on: the vehicle rejoins when it is back
        (within `rejoin_within_s`; after that it is landed)."""
        if for_loss and self.settings.on_recovery == "rejoin":
            return
        self._land.set()

    def rejoined(self) -> bool:
        """The world takes a `rejoining` vehicle's robot back: it follows the
        waypoints again. False (and nothing changes) when it is not
        rejoining any more or a landing has been asked for."""
        with self._lock:
            if self.phase != "rejoining" or self._land.is_set():
                return False
            self.phase, self._phase_since, self._failed = "flying", time.monotonic(), False
            return True

    def landing_confirmed(self) -> bool:
        """The vehicle acknowledged the landing, or is down, or gone; a lost
        one once the LAND has gone out to it at least once, unacknowledged."""
        if self.phase == "lost":
            return self._blind_land_sent.is_set() or self._thread is None or not self._thread.is_alive()
        return self._land_acked.is_set() or self.phase == "landed" or self._thread is None \
            or not self._thread.is_alive()

    def stop(self, timeout_s: float = 1.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def status(self) -> VehicleStatus:
        with self._lock:
            pos = None if self._pos_ned is None else self.settings.frame.to_enu(self._pos_ned)
            yaw = None if self._yaw_ned is None else LocalFrame.yaw_to_enu(self._yaw_ned)
            age = math.inf if not self._hb_mono else time.monotonic() - self._hb_mono
            sp = None if self._setpoint_enu is None else self._setpoint_enu.copy()
            return VehicleStatus(self.phase, self._mode, self._armed, age, pos, yaw, sp, self.error,
                                 tuple(self._texts), self._battery_pct, self._sensors_healthy, self._failed)

    # --- the link thread -----------------------------------------------------

    def _set_phase(self, phase: str, error: str = "") -> None:
        with self._lock:
            if phase != self.phase:
                self._phase_since = time.monotonic()
            self.phase = phase
            if error:
                self.error = error

    def _run(self) -> None:
        s = self.settings
        rounds = 0
        try:
            while not self._stop.is_set():
                try:
                    self._connect()
                    self._sequence()
                    self._serve()  # flying: streams the waypoints, lands on request, recovers when lost
                    return
                except LinkFailure as err:
                    lost = self.phase == "lost"
                    self._set_phase("lost" if lost else "failed", str(err))
                    if self._conn is None or self._stop.is_set() or lost:
                        with self._lock:
                            self._failed = True
                        if self._stop.is_set() and self._armed and not lost:
                            self._land_now()  # stopped mid-sequence: do not leave it in the air
                        self._serve()
                        return
                    rounds += 1
                    if s.on_failure == "retry" and rounds < s.retries and not self._land.is_set():
                        self._sleep(2.0)
                        continue
                    with self._lock:
                        self._failed = True
                    self._handle_failure()
                    self._serve()
                    return
        except Exception as err:  # a bug or an OS error: reported, never silent
            self._set_phase("failed", f"{type(err).__name__}: {err}")
        finally:
            if self._conn is not None:
                try:
                    self._conn.close()
                except OSError:
                    pass

    def _serve(self) -> None:
        """From `flying` (or however the sequence ended) until the link is
        stopped: keep the link (and camnet's heartbeat, and the setpoint
        stream while flying) up, so a landing asked for later (the robot
        removed, the world closing) still reaches a vehicle that is armed;
        a vehicle that goes silent is `lost` (its robot leaves) and recovered."""
        period = min(0.1, 1.0 / max(self.settings.setpoint_hz, 4.0))
        while self._conn is not None:
            # the land request before the stop: a world that ends lands what it flies
            if self._land.is_set() and self._armed and self.phase not in ("landing", "landed", "lost"):
                self._land_now()
                continue
            if self._stop.is_set():
                return
            silent = self._eof or (self._hb_mono and
                                   time.monotonic() - self._hb_mono > self.settings.heartbeat_timeout_s)
            if silent and self.phase != "lost":
                self._set_phase("lost", self._silence())
            if self.phase == "lost":
                with self._lock:
                    self._failed = True
                self._recover()
                continue
            self._pump(period)  # streams the setpoints while flying

    def _recover(self) -> None:
        """A lost vehicle: keep listening (reconnecting where the link
        closed) until it is heard again or the link is stopped; one that
        comes back is landed, since its robot has left the team. Meanwhile
        a landing asked for (the robot removed, the world closing) goes out
        unacknowledged once a second, for a link that is lost one way only."""
        last_blind = 0.0
        self._lost_since = time.monotonic()
        while not self._stop.is_set():
            if self._eof:
                self._reconnect()
                continue
            if self.settings.on_recovery == "rejoin" and not self._land.is_set() and \
                    time.monotonic() - self._lost_since > self.settings.rejoin_within_s:
                self._land.set()  # not back in time (or heard one way only): it lands
            if self._land.is_set() and time.monotonic() - last_blind >= 1.0:
                last_blind = time.monotonic()
                self._send_land()
            before = self._hb_mono
            self._pump(0.2)
            if self._hb_mono != before and time.monotonic() - self._hb_mono < self.settings.heartbeat_timeout_s:
                self._sleep(0.5)  # a heartbeat or two: its mode and armed state as it now is
                if self.settings.on_recovery == "rejoin" and self._can_rejoin() and not self._land.is_set():
                    self._hold_here()
                    self._streaming = True
                    self._set_phase("rejoining", f"{self.error}; heard again: holding where it is, to rejoin")
                    return
                self._set_phase("recovered", f"{self.error}; heard again: landing it")
                if self._armed:
                    self._land_now()
                else:
                    self._set_phase("landed")
                return
        if self._land.is_set() and self._conn is not None and not self._eof:
            self._send_land()  # stopped (the world closing) right after the landing was asked for

    def _can_rejoin(self) -> bool:
        """Back as it left: armed, in the air, in the mode that takes camnet's setpoints."""
        guided = "OFFBOARD" if self._flavor == "px4" else "GUIDED"
        return self._armed and self._mode == guided and self._pos_ned is not None \
            and -self._pos_ned[2] >= 0.5 * self.settings.takeoff_alt_m

    def _reconnect(self) -> None:
        """A fresh connection after the peer closed this one (retried every
        0.5 s until it opens or the link is stopped)."""
        try:
            self._conn.close()
        except OSError:
            pass
        self._conn, self._eof = None, False
        while not self._stop.is_set() and self._conn is None:
            try:
                self._connect(quiet=True)
            except LinkFailure:
                self._stop.wait(0.5)

    def _connect(self, quiet: bool = False) -> None:
        if self._conn is not None:
            return
        if not quiet:
            self._set_phase("connecting")
        deadline = time.monotonic() + (0.0 if quiet else self.settings.ready_timeout_s)
        while True:
            try:
                self._conn = mavutil.mavlink_connection(self.settings.url, source_system=255, retries=0,
                                                        source_component=mav.MAV_COMP_ID_MISSIONPLANNER)
                break
            except OSError as err:  # TCP refused: the vehicle is not up yet
                if time.monotonic() > deadline or self._stop.is_set():
                    raise LinkFailure(f"cannot connect to {self.settings.url}: {err}") from None
                self._stop.wait(0.5)  # nothing to read yet: no link
        if self.settings.signing_key is not None:
            self._conn.setup_signing(self.settings.signing_key, sign_outgoing=True)
        if hasattr(self._conn, "handle_eof"):  # TCP: a closed peer is a lost vehicle (pymavlink would print per read)
            self._conn.handle_eof = self._conn.handle_disconnect = self._closed_by_peer

    def _closed_by_peer(self) -> None:
        self._eof = True

    def _sleep(self, seconds: float) -> None:
        """Wait while still reading the link (and sending GCS heartbeats)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not self._stop.is_set():
            self._pump(min(0.05, end - time.monotonic()))

    def _pump(self, timeout_s: float) -> None:
        """Read what has arrived (at most timeout_s of waiting) and keep our
        own 1 Hz heartbeat going, as a ground station does."""
        now = time.monotonic()
        if now - self._last_gcs_hb >= 1.0:
            self._last_gcs_hb = now
            self._conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)
        deadline = now + max(timeout_s, 0.0)
        while True:
            if self._streaming and time.monotonic() - self._last_setpoint >= 1.0 / self.settings.setpoint_hz:
                self._last_setpoint = time.monotonic()
                self._send_setpoint()
            try:
                msg = self._conn.recv_msg()
            except Exception:  # hostile bytes the parser chokes on
                self.bad += 1
                msg = None
            if msg is None:
                if time.monotonic() >= deadline:
                    return
                time.sleep(0.005)
                continue
            self._on_message(msg)
            if time.monotonic() >= deadline:  # a busy link must not keep us from our own deadlines
                return

    def _on_message(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad += 1
            return
        src = msg.get_srcSystem()
        header = getattr(msg, "_header", None)
        if header is not None and header.incompat_flags & mav.MAVLINK_IFLAG_SIGNED:
            self._signed_seen = True
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
                return
            if not self._target_sys:
                if self.settings.sysid is not None and src != self.settings.sysid:
                    self.foreign += 1
                    self._foreign_systems.add(src)
                    return
                self._target_sys, self._target_comp = src, msg.get_srcComponent()
                self._flavor = self._flavor_of(msg.autopilot)
            if src != self._target_sys:
                self.foreign += 1
                if self.settings.sysid is None and not self._warned_others:
                    self._warned_others = True
                    self._note(f"camnet: system {src} also on this link; following {self._target_sys} "
                               "(set vehicle.sysid to choose)")
                return
            with self._lock:
                self._hb, self._hb_mono = msg, time.monotonic()
                self._armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                self._mode = self._mode_name(msg.custom_mode)
                self._system_status = msg.system_status
            return
        if not self._target_sys or src != self._target_sys:
            self.foreign += 1
            return
        if kind == "COMMAND_ACK":
            self._acks[msg.command] = msg.result
        elif kind == "LOCAL_POSITION_NED":
            with self._lock:
                self._pos_ned = np.array([msg.x, msg.y, msg.z], float)
        elif kind == "ATTITUDE":
            with self._lock:
                self._yaw_ned = float(msg.yaw)
        elif kind == "EKF_STATUS_REPORT":
            self._ekf_flags = int(msg.flags)
        elif kind == "GPS_RAW_INT":
            self._gps_fix = int(msg.fix_type)
        elif kind == "SYS_STATUS":
            enabled = msg.onboard_control_sensors_enabled
            with self._lock:
                self._battery_pct = float(msg.battery_remaining)
                self._sensors_healthy = enabled & ~msg.onboard_control_sensors_health == 0
        elif kind == "PARAM_VALUE":
            value = float(msg.param_value)
            if self._flavor == "px4" and msg.param_type in INT_PARAM_TYPES:  # PX4 sends integers bytewise
                value = float(struct.unpack("<i", struct.pack("<f", value))[0])
            self._params[str(msg.param_id)] = (value, int(msg.param_type))
        elif kind == "STATUSTEXT":
            with self._lock:
                self._texts.append(str(msg.text))
                self._text_times.append(time.monotonic())

    def _flavor_of(self, autopilot: int) -> str:
        if self.settings.flavor != "auto":
            return self.settings.flavor
        return "px4" if autopilot == mav.MAV_AUTOPILOT_PX4 else "ardupilot"

    def _mode_name(self, custom_mode: int) -> str:
        table = PX4_MODES if self._flavor == "px4" else ARDUPILOT_MODES
        return next((k for k, v in table.items() if v == custom_mode), str(custom_mode))

    # --- commands --------------------------------------------------------------

    def _command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG until acknowledged (confirmation counting up); the
        result, or LinkFailure when no answer comes."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(self.settings.retries):
            self._acks.pop(cmd, None)
            self._conn.mav.command_long_send(self._target_sys, self._target_comp, cmd, confirmation, *p)
            deadline = time.monotonic() + self.settings.command_timeout_s
            while time.monotonic() < deadline and cmd not in self._acks:
                if self._stop.is_set():  # sent once; a stopping link does not wait for answers
                    raise LinkFailure("stopped")
                self._pump(0.05)
            if cmd in self._acks:
                return self._acks[cmd]
        raise LinkFailure(f"no COMMAND_ACK for command {cmd} after {self.settings.retries} tries" + self._hints())

    def _wait(self, what: str, cond, timeout_s: float, explain=None) -> None:  # type: ignore[no-untyped-def]
        """Until `cond()`, at most `timeout_s`; a timeout says what was
        awaited, `explain()` (what is missing), the link's hints and what
        the vehicle said since the phase began."""
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self._stop.is_set():
                raise LinkFailure("stopped")
            if self._land.is_set() and self.phase != "landing":
                raise LinkFailure("landing requested before the vehicle was flying")
            if self._eof or (self._hb_mono and time.monotonic() - self._hb_mono > self.settings.heartbeat_timeout_s):
                self._set_phase("lost")
                raise LinkFailure(f"{self._silence()} while waiting for {what}")
            if time.monotonic() > deadline:
                raise LinkFailure(f"{what}: not within {timeout_s:.0f} s" + (explain() if explain else "")
                                  + self._hints() + self._last_text())
            self._pump(0.05)

    def _silence(self) -> str:
        if self._eof:
            return "the vehicle closed the connection"
        return f"no HEARTBEAT for {self.settings.heartbeat_timeout_s:.0f} s"

    def _last_text(self) -> str:
        """What the vehicle said since the current phase began (at most the
        last two texts), or nothing: an older text is not the reason."""
        with self._lock:
            recent = [t for t, at in zip(self._texts, self._text_times) if at >= self._phase_since][-2:]
        return f" (vehicle said since: {'; '.join(repr(t) for t in recent)})" if recent else ""

    def _not_ready(self) -> str:
        """Which readiness conditions are not met, and what to change if the
        vehicle is only slow."""
        missing = self._ready_missing()
        return (f": {'; '.join(missing)}" if missing else "") + (
            f" (a vehicle that is only slow: raise vehicle.ready_timeout_s, now {self.settings.ready_timeout_s:.0f} s;"
            " ArduCopter takes about 40 s from boot)")

    def _hints(self) -> str:
        """What was seen on the link that explains silence: other systems'
        heartbeats, or signed traffic camnet does not sign."""
        out = []
        if self._foreign_systems and not self._target_sys:
            heard = ", ".join(str(s) for s in sorted(self._foreign_systems))
            out.append(f"heard HEARTBEATs from system {heard}, but vehicle.sysid = {self.settings.sysid}: "
                       f"set vehicle.sysid to the vehicle's SYSID_THISMAV")
        if self._signed_seen and self.settings.signing_key is None:
            out.append("the vehicle signs its messages (MAVLink 2 signing) and camnet does not, so it may ignore "
                       "camnet's: set vehicle.signing_key, or use the autopilot's first serial port, which "
                       "ArduPilot accepts unsigned messages on")
        return "".join(f"; {h}" for h in out)

    def _param_exchange(self, name: str, send, wanted: float | None = None) -> float | None:  # type: ignore[no-untyped-def]
        """`send()` (a PARAM_REQUEST_READ or PARAM_SET for `name`) until the
        vehicle's PARAM_VALUE for it comes (holding `wanted`, if given),
        `retries` times at most; its value, or None."""
        for _ in range(self.settings.retries):
            self._params.pop(name, None)
            send()
            deadline = time.monotonic() + self.settings.command_timeout_s
            while time.monotonic() < deadline and name not in self._params and not self._stop.is_set():
                self._pump(0.05)
            if name in self._params and (wanted is None or self._params[name][0] == wanted):
                return self._params[name][0]
        return None

    def _param(self, name: str) -> float | None:
        """A parameter's value, or None when the vehicle does not answer for it."""
        return self._param_exchange(name, lambda: self._conn.mav.param_request_read_send(
            self._target_sys, self._target_comp, name.encode(), -1))

    def _set_param(self, name: str, value: float) -> bool:
        """PARAM_SET until the vehicle's PARAM_VALUE echoes `value` (an
        integer parameter of PX4's sent bytewise, as PX4 reads it)."""
        ptype = self._params.get(name, (0.0, mav.MAV_PARAM_TYPE_REAL32))[1]
        wire_value = float(value)
        if self._flavor == "px4" and ptype in INT_PARAM_TYPES:
            wire_value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return self._param_exchange(name, lambda: self._conn.mav.param_set_send(
            self._target_sys, self._target_comp, name.encode(), wire_value, ptype), wanted=float(value)) is not None

    def _check_gcs_failsafe(self) -> None:
        """Before arming: the autopilot's ground-station failsafe lands the
        vehicle should camnet's HEARTBEAT stop (per `gcs_failsafe`)."""
        policy = self.settings.gcs_failsafe
        if policy == "ignore":
            return
        name, land, timeout_name = GCS_FAILSAFE.get(self._flavor, GCS_FAILSAFE["ardupilot"])
        if self._flavor == "ardupilot":
            mygcs = self._param("SYSID_MYGCS")
            if mygcs is not None and int(mygcs) != 255:
                self._note(f"camnet: SYSID_MYGCS = {int(mygcs)}: the vehicle's GCS failsafe watches system "
                           f"{int(mygcs)}, not camnet (255); set SYSID_MYGCS = 255 for it to land if camnet stops")
        value = self._param(name)
        if value is None:
            if policy == "require":
                raise LinkFailure(f"the vehicle does not answer for {name}, so whether it lands should camnet stop "
                                  f"is unknown (vehicle.gcs_failsafe = \"ignore\" flies it anyway)")
            self._note(f"camnet: no answer for {name}; if camnet stops, the vehicle's own failsafes decide")
            return
        if value != 0:
            return
        if policy == "require":
            raise LinkFailure(f"{name} = 0: the vehicle would keep flying should camnet stop; set {name} = {land} "
                              f"(land) on the vehicle, or vehicle.gcs_failsafe = \"set\" to let camnet set it")
        if not self._set_param(name, land):
            raise LinkFailure(f"{name} = 0 and the vehicle did not take {name} = {land}" + self._last_text())
        timeout = self._param(timeout_name)
        self._note(f"camnet: set {name} = {land}: the vehicle lands if camnet's HEARTBEAT stops"
                   + (f" for {timeout:g} s ({timeout_name})" if timeout is not None else ""))

    def _note(self, text: str) -> None:
        """What camnet itself has to say about the vehicle, beside its STATUSTEXTs."""
        with self._lock:
            self._texts.append(text)
            self._text_times.append(time.monotonic())

    def _mode_params(self, name: str) -> tuple[int, int, int]:
        """MAV_CMD_DO_SET_MODE's params 1-3 for a mode: ArduPilot's custom mode
        number, or PX4's main and sub mode."""
        if self._flavor == "px4":
            m = PX4_MODES[name]
            return mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (m >> 16) & 0xFF, (m >> 24) & 0xFF
        return mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_MODES[name] & 0xFFFF, 0

    def _set_mode(self, name: str) -> None:
        """Request a mode, confirm it in two successive HEARTBEATs, request
        again when the vehicle reverted it."""
        for _ in range(self.settings.retries):
            result = self._command(mav.MAV_CMD_DO_SET_MODE, *self._mode_params(name))
            if result != mav.MAV_RESULT_ACCEPTED:
                self._sleep(1.0)
                continue
            seen = 0
            last = self._hb
            deadline = time.monotonic() + 3.0 * self.settings.heartbeat_timeout_s
            while time.monotonic() < deadline and seen < 2:
                self._pump(0.05)
                if self._hb is not last:
                    last = self._hb
                    seen = seen + 1 if self._mode == name else -1
                    if seen < 0:
                        break  # reverted
            if seen >= 2:
                return
            self._sleep(1.0)
        raise LinkFailure(f"mode {name} did not hold after {self.settings.retries} requests" + self._last_text())

    def _ready(self) -> bool:
        return not self._ready_missing()

    def _ready_missing(self) -> list[str]:
        """The readiness conditions not met, each named: system status
        STANDBY or ACTIVE, (ArduPilot) the EKF's position flags, a 3-D GPS
        fix where the vehicle reports GPS (0: none at all, e.g. motion capture)."""
        out = []
        if self._system_status not in (mav.MAV_STATE_STANDBY, mav.MAV_STATE_ACTIVE):
            out.append(f"system status {STATE_NAMES.get(self._system_status, self._system_status)} "
                       "(wants STANDBY)")
        if self._flavor == "ardupilot":
            if self._ekf_flags is None:
                out.append("no EKF_STATUS_REPORT")
            elif self._ekf_flags & EKF_READY != EKF_READY:
                lacking = [n for bit, n in EKF_FLAG_NAMES.items() if EKF_READY & bit and not self._ekf_flags & bit]
                out.append(f"EKF flags 0x{self._ekf_flags:x} lack {', '.join(lacking)}")
        if self._gps_fix not in (None, 0) and self._gps_fix < 3:
            out.append(f"GPS fix {GPS_FIX_NAMES.get(self._gps_fix, self._gps_fix)} (wants 3D_FIX)")
        return out

    def _sequence(self) -> None:
        s = self.settings
        self._set_phase("waiting for heartbeat")
        self._wait("the vehicle's HEARTBEAT", lambda: self._target_sys != 0, s.ready_timeout_s)
        for msg_id, hz in ((mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0), (mav.MAVLINK_MSG_ID_ATTITUDE, 10.0),
                           (mav.MAVLINK_MSG_ID_SYS_STATUS, 1.0), (mav.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
                           (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0)):
            self._command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)  # UNSUPPORTED is fine
        self._set_phase("checking failsafe")
        self._check_gcs_failsafe()
        self._set_phase("waiting until ready")
        self._wait("the vehicle to report ready", self._ready, s.ready_timeout_s, explain=self._not_ready)
        self._set_phase("setting mode")
        if self._flavor == "px4":  # PX4 takes OFFBOARD only while setpoints already stream
            self._hold_here()
            self._streaming = True
            self._sleep(1.0)
            self._set_mode("OFFBOARD")
        else:
            self._set_mode("GUIDED")
        self._set_phase("arming")
        for attempt in range(s.retries):
            if self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED:
                break
            if attempt == s.retries - 1:
                raise LinkFailure("arming refused" + self._last_text())
            self._sleep(2.0)
        self._wait("the armed flag", lambda: self._armed, s.command_timeout_s * 2)
        self._set_phase("taking off")

        def at_altitude() -> bool:
            return self._pos_ned is not None and -self._pos_ned[2] >= 0.95 * s.takeoff_alt_m - 0.05

        if at_altitude():
            pass  # already up (a retry after a later step failed)
        elif self._flavor == "px4":
            self._hold_here(altitude=s.takeoff_alt_m)
        elif self._command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, s.takeoff_alt_m) != mav.MAV_RESULT_ACCEPTED:
            raise LinkFailure("takeoff refused" + self._last_text())
        self._wait("takeoff altitude", at_altitude, s.ready_timeout_s)
        if s.start_enu is not None:  # then to the robot's start, before the clock may run
            self._set_phase("flying to start")
            start = np.asarray(s.start_enu, float)
            with self._lock:
                self._setpoint_enu = start.copy()
            self._streaming = True
            here = None if self._pos_ned is None else self.settings.frame.to_enu(self._pos_ned)
            distance = 0.0 if here is None else float(np.linalg.norm(here - start))
            self._wait(f"the robot's start, {distance:.1f} m away", lambda: self._pos_ned is not None and
                       float(np.linalg.norm(self.settings.frame.to_enu(self._pos_ned) - start)) < 0.3,
                       s.reach_timeout_s(distance))
        self._set_phase("flying")
        self._streaming = True

    def _hold_here(self, altitude: float | None = None) -> None:
        """Setpoint at the current position (or straight above it)."""
        with self._lock:
            if self._pos_ned is None:
                return
            p = self._pos_ned.copy()
            if altitude is not None:
                p[2] = -altitude
            self._setpoint_enu = self.settings.frame.to_enu(p)

    def _send_setpoint(self) -> None:
        with self._lock:
            sp, yaw = self._setpoint_enu, self._setpoint_yaw_enu
        if sp is None:
            return
        n, e, d = self.settings.frame.to_ned(sp)
        use_yaw = self.settings.use_yaw and yaw is not None
        self._conn.mav.set_position_target_local_ned_send(
            0, self._target_sys, self._target_comp, mav.MAV_FRAME_LOCAL_NED,
            POS_YAW_MASK if use_yaw else POS_ONLY_MASK, n, e, d, 0, 0, 0, 0, 0, 0,
            LocalFrame.yaw_to_ned(yaw) if use_yaw else 0.0, 0)

    def _send_land(self) -> None:
        """LAND, sent once and not waited for (a vehicle that may not hear)."""
        self._blind_land_sent.set()
        if self._flavor == "px4":
            self._conn.mav.command_long_send(self._target_sys, self._target_comp, mav.MAV_CMD_DO_SET_MODE, 0,
                                             *self._mode_params("LAND"), 0, 0, 0, 0)
        else:
            self._conn.mav.command_long_send(self._target_sys, self._target_comp, mav.MAV_CMD_NAV_LAND, 0,
                                             0, 0, 0, 0, 0, 0, 0)

    def _land_now(self) -> None:
        self._set_phase("landing")
        self._streaming = False
        try:
            if self._flavor == "px4":
                self._set_mode("LAND")
            elif self._command(mav.MAV_CMD_NAV_LAND) != mav.MAV_RESULT_ACCEPTED:
                raise LinkFailure("landing refused" + self._last_text())
            self._land_acked.set()
            self._wait("landing", lambda: not self._armed, 120.0)
            self._set_phase("landed")
        except LinkFailure as err:
            if not self._stop.is_set():
                self._set_phase("failed", (f"{self.error}; then landing: " if self.error else "") + str(err))

    def _handle_failure(self) -> None:
        """After a failed step: land or hold, per settings (retry is the loop)."""
        try:
            if not self._armed:
                return
            if self.settings.on_failure == "hold":
                self._hold_here()  # where it is, should the autopilot read setpoints in its hold mode
                self._set_mode(HOLD_MODE.get(self._flavor, "LOITER"))
            else:
                self._land_now()
        except LinkFailure as err:
            with self._lock:
                self.error += f"; then {err}"
