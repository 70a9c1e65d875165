"""A quadrotor and its autopilot, as a SITL would simulate them: pure, no I/O.

The autopilot follows ArduPilot Copter where a ground station can tell:
modes STABILIZE, LOITER, GUIDED, LAND, RTL, BRAKE (Copter's custom-mode
numbers; LOITER takes its climb rate from the throttle stick, which without
RC input sits at its minimum, so it descends at PILOT_SPEED_UP; BRAKE holds
where it is), a start-up period before the estimator and GPS report ready
(never with SIM_GPS1_ENABLE = 0, or the older SIM_GPS_DISABLE = 1: no fix,
EKF flags 0xa7), pre-arm checks
that refuse arming with a reason, a disarm when no takeoff follows arming
within DISARM_DELAY, takeoff only in GUIDED and armed, position targets only
in GUIDED and in the air, and a mode change requested before the vehicle is
ready that is accepted but reverted a moment later, and the ground station
failsafe: with FS_GCS_ENABLE set (PX4: NAV_DLL_ACT), a vehicle armed that has
heard a ground station (SYSID_MYGCS) and then hears none for FS_GCS_TIMEOUT
(PX4: COM_DL_LOSS_T) lands, returns or brakes as the parameter says, or
disarms where it is still on the ground.

Dynamics in the vehicle's local NED frame [m, s]: a cascaded position
controller (position error -> velocity command, limited to WPNAV_SPEED
horizontally and WPNAV_SPEED_UP / _DN vertically; velocity error ->
acceleration command, limited to WPNAV_ACCEL), and a first-order lag of time
constant `attitude_tau_s` between the commanded and the achieved acceleration
(the time the airframe takes to tilt). So a waypoint is reached over time,
never teleported to. The ground is at down = 0.

`vehicle_links/sitl_quad.py` speaks MAVLink around this object.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from camnet.vehicle_links.frames import wrap_pi

FloatArray = npt.NDArray[np.float64]
GRAVITY = 9.80665

# ArduPilot Copter custom modes (the subset simulated).
MODES = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "BRAKE": 17}
MODE_NAMES = {v: k for k, v in MODES.items()}
# PX4 (flavor "px4"): custom_mode = main << 16 | sub << 24; OFFBOARD instead of GUIDED.
PX4_MODES = {"STABILIZE": 1 << 16, "LOITER": (4 << 16) | (3 << 24), "OFFBOARD": 6 << 16,
             "LAND": (4 << 16) | (6 << 24), "RTL": (4 << 16) | (5 << 24)}
PX4_MODE_NAMES = {v: k for k, v in PX4_MODES.items()}
ARMABLE_MODES = ("STABILIZE", "GUIDED", "LOITER", "OFFBOARD")
OFFBOARD_TIMEOUT_S = 0.5  # PX4 leaves OFFBOARD when setpoints stop this long (COM_OF_LOSS_T)
FOLLOWS_SETPOINTS = ("GUIDED", "OFFBOARD")

# The parameters a ground station can list and set (ArduPilot names and units).
DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0,
    "WPNAV_SPEED": 200.0,  # cm/s, horizontal
    "WPNAV_SPEED_UP": 100.0,  # cm/s
    "WPNAV_SPEED_DN": 70.0,  # cm/s
    "WPNAV_ACCEL": 250.0,  # cm/s/s
    "LAND_SPEED": 50.0,  # cm/s, final descent
    "RTL_ALT": 1000.0,  # cm above home
    "DISARM_DELAY": 5.0,  # s armed on the ground without a takeoff
    "ARMING_CHECK": 1.0,  # 0 skips the pre-arm checks
    "ATC_SLEW_YAW": 6000.0,  # centi-degrees/s
    "SIM_BATT_LOW": 0.0,  # 1: the battery reads below minimum, so pre-arm refuses (a SITL fault to inject)
    "SIM_GPS1_ENABLE": 1.0,  # 0: no GPS fix ever, so the EKF never has a position (ArduPilot 4.6+ SITL's name)
    "SIM_GPS_DISABLE": 0.0,  # 1: the same, by the name older ArduPilot SITLs use
    "PILOT_SPEED_UP": 250.0,  # cm/s, LOITER's climb rate at full stick
    "PILOT_SPEED_DN": 0.0,  # cm/s, LOITER's descent at zero stick (0: PILOT_SPEED_UP, as Copter does)
    "FS_GCS_ENABLE": 0.0,  # the GCS failsafe: 0 off (Copter's default), 1 RTL, 5 LAND, 7 BRAKE (others: LAND)
    "FS_GCS_TIMEOUT": 5.0,  # s without the ground station's HEARTBEAT before it acts
    "SYSID_MYGCS": 255.0,  # the ground station whose HEARTBEAT counts
}
# PX4 (flavor "px4") names its data-link-loss failsafe differently: NAV_DLL_ACT 0 off (its default),
# 1 hold, 2 return, 3 land; COM_DL_LOSS_T its timeout [s]. Any ground station's HEARTBEAT counts.
PX4_PARAMS: dict[str, float] = {"NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 10.0}
ARDUPILOT_ONLY = ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS")
GCS_FAILSAFE_MODE = {"ardupilot": {1: "RTL", 5: "LAND", 7: "BRAKE"}, "px4": {1: "LOITER", 2: "RTL", 3: "LAND"}}
THROTTLE_MIN_PWM, THROTTLE_MID_PWM, THROTTLE_DEADZONE_PWM = 1000, 1500, 100  # RC channel 3 (THR_DZ)
EKF_NO_GPS_FLAGS = 0xA7  # attitude, velocities, vertical position, constant-position mode: no horizontal fix


class Result:
    """MAV_RESULT values the autopilot answers commands with."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass
class QuadAutopilot:
    startup_s: float = 3.0  # until the EKF and GPS report ready
    flavor: str = "ardupilot"  # or "px4": OFFBOARD, kept only while setpoints stream
    attitude_tau_s: float = 0.15
    pos_gain: float = 1.0  # 1/s
    vel_gain: float = 2.5  # 1/s
    params: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    t_s: float = 0.0
    pos: FloatArray = field(default_factory=lambda: np.zeros(3))
    vel: FloatArray = field(default_factory=lambda: np.zeros(3))
    acc: FloatArray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    mode: str = "STABILIZE"
    armed: bool = False
    landed: bool = True
    target: FloatArray | None = None
    target_yaw: float | None = None
    armed_at_s: float = 0.0
    took_off: bool = False
    rtl_phase: str = ""
    revert_at_s: float | None = None
    revert_to: str = "STABILIZE"
    texts: deque[tuple[int, str]] = field(default_factory=deque)  # (MAV_SEVERITY, text) to send
    last_setpoint_s: float = -math.inf
    armed_time_s: float = 0.0  # drains the simulated battery
    endurance_s: float = 1200.0  # a full battery's armed time
    throttle_pwm: int = THROTTLE_MIN_PWM  # RC channel 3; no RC input reads as the minimum
    last_gcs_s: float = -math.inf  # the latest ground-station HEARTBEAT (never: the failsafe cannot trigger)
    gcs_failsafe: bool = False  # triggered, until a ground station is heard again

    def __post_init__(self) -> None:
        if self.flavor == "px4":
            for name in ARDUPILOT_ONLY:
                self.params.pop(name, None)
            self.params.update({k: v for k, v in PX4_PARAMS.items() if k not in self.params})

    # --- what a ground station reads --------------------------------------

    def ready(self) -> bool:
        return self.t_s >= self.startup_s and not self.no_gps()

    def no_gps(self) -> bool:
        return bool(self.params["SIM_GPS_DISABLE"]) or not self.params["SIM_GPS1_ENABLE"]

    def gps_fix_type(self) -> int:
        """GPS_RAW_INT.fix_type: 1 (no fix) during start-up, then 3 (3-D)."""
        return 3 if self.ready() else 1

    def ekf_flags(self) -> int:
        """EKF_STATUS_REPORT.flags: attitude at once; velocity and absolute
        position once the start-up is over (without GPS, never: 0xa7)."""
        attitude = 1
        if self.no_gps() and self.t_s >= self.startup_s:
            return EKF_NO_GPS_FLAGS
        if not self.ready():
            return attitude
        # ATTITUDE | VELOCITY_HORIZ | VELOCITY_VERT | POS_HORIZ_REL | POS_HORIZ_ABS | POS_VERT_ABS | PRED_POS_HORIZ_*
        return 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512

    def system_status(self) -> int:
        """MAV_STATE: CALIBRATING (2) in start-up, STANDBY (3), ACTIVE (4) armed."""
        if not self.ready():
            return 2
        return 4 if self.armed else 3

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad] from the achieved acceleration: the tilt
        that produces it."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd = c * self.acc[0] + s * self.acc[1]
        right = -s * self.acc[0] + c * self.acc[1]
        return math.atan2(right, GRAVITY), -math.atan2(fwd, GRAVITY), self.yaw

    def battery_pct(self) -> float:
        """SYS_STATUS battery_remaining: drains with armed time (SIM_BATT_LOW: 5 %)."""
        if self.params["SIM_BATT_LOW"]:
            return 5.0
        return max(0.0, 100.0 * (1.0 - self.armed_time_s / self.endurance_s))

    def say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text[:50]))

    # --- what a ground station asks ---------------------------------------

    def prearm_failure(self) -> str | None:
        if self.params["ARMING_CHECK"] == 0:
            return None
        if not self.ready():
            return "PreArm: EKF3 still initialising" if self.t_s < self.startup_s / 2 else "PreArm: GPS: no 3D fix"
        if self.params["SIM_BATT_LOW"]:
            return "PreArm: Battery 1 below minimum arming voltage"
        return None

    def arm(self, *, force: bool = False) -> int:
        if self.armed:
            return Result.ACCEPTED
        if self.mode not in ARMABLE_MODES:
            self.say(3, f"Arm: Mode not armable ({self.mode})")
            return Result.FAILED
        why = None if force else self.prearm_failure()
        if why is not None:
            self.say(3, why)
            return Result.FAILED
        self.armed, self.armed_at_s, self.took_off = True, self.t_s, False
        self.say(6, "Arming motors")
        return Result.ACCEPTED

    def disarm(self, *, force: bool = False) -> int:
        if not self.armed:
            return Result.ACCEPTED
        if not self.landed and not force:
            self.say(3, "Disarm: vehicle is flying")
            return Result.FAILED
        self._disarm("Disarming motors")
        return Result.ACCEPTED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.say(6, text)

    def set_mode(self, name: str) -> int:
        table = PX4_MODES if self.flavor == "px4" else MODES
        if name not in table:
            return Result.UNSUPPORTED
        if name == "OFFBOARD" and self.t_s - self.last_setpoint_s > OFFBOARD_TIMEOUT_S:
            self.say(4, "Switching to Offboard rejected: no setpoints")
            return Result.TEMPORARILY_REJECTED
        if name == "GUIDED" and not self.ready():
            # Accepted, but the position estimate is not good enough: the
            # autopilot falls back a moment later (a client must check).
            self.revert_to, self.revert_at_s = self.mode, self.t_s + 1.5
        self._enter(name)
        return Result.ACCEPTED

    def _enter(self, name: str) -> None:
        if name == self.mode:
            return
        self.mode = name
        self.say(6, f"Mode {name}")
        if name in ("LOITER", "STABILIZE", "GUIDED", "OFFBOARD", "BRAKE"):
            self.target = None if self.landed else self.pos.copy()
            self.target_yaw = None
        if name == "RTL":
            self.rtl_phase = "climb"
        if name == "LAND":
            self.target = None if self.landed else self.pos.copy()  # straight down from here

    def takeoff(self, altitude_m: float) -> int:
        if self.mode != "GUIDED" or not self.armed:
            self.say(3, "Takeoff: not armed in GUIDED")
            return Result.FAILED
        if not self.landed or not 0.0 < altitude_m < 1000.0:
            return Result.DENIED
        self.landed, self.took_off = False, True
        self.target = np.array([self.pos[0], self.pos[1], -altitude_m])
        return Result.ACCEPTED

    def land(self) -> int:
        return self.set_mode("LAND")

    def rtl(self) -> int:
        return self.set_mode("RTL")

    def set_target(self, pos_ned: FloatArray, yaw_ned: float | None = None) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED: taken in GUIDED while armed in the
        air; PX4 counts every setpoint as its offboard signal and, armed in
        OFFBOARD on the ground, takes off toward one above it."""
        p = np.asarray(pos_ned, float)
        if not np.all(np.isfinite(p)):
            return False
        if self.flavor == "px4":
            self.last_setpoint_s = self.t_s
            if self.mode == "OFFBOARD" and self.armed and self.landed and p[2] < self.pos[2] - 0.1:
                self.landed, self.took_off = False, True
        if self.mode not in FOLLOWS_SETPOINTS or not self.armed or self.landed:
            return False
        self.target = p.copy()
        if yaw_ned is not None and math.isfinite(yaw_ned):
            self.target_yaw = yaw_ned
        return True

    def gcs_heartbeat(self) -> None:
        """A HEARTBEAT from the ground station (SYSID_MYGCS; PX4: any)."""
        self.last_gcs_s = self.t_s
        if self.gcs_failsafe:
            self.gcs_failsafe = False
            self.say(6, "GCS Failsafe Cleared")

    def set_param(self, name: str, value: float) -> bool:
        if name not in self.params or not math.isfinite(value):
            return False
        self.params[name] = float(value)
        return True

    # --- time ---------------------------------------------------------------

    def step(self, dt_s: float) -> None:
        self.t_s += dt_s
        if self.armed:
            self.armed_time_s += dt_s
        if self.revert_at_s is not None and self.t_s >= self.revert_at_s:
            self.revert_at_s = None
            if not self.ready() and self.mode == "GUIDED":
                self.say(4, "Mode change to GUIDED failed: requires position")
                self._enter(self.revert_to)
        if self.mode == "OFFBOARD" and self.t_s - self.last_setpoint_s > OFFBOARD_TIMEOUT_S:
            self.say(4, "Failsafe: offboard signal lost, holding")
            self._enter("LOITER")
        if self.armed and self.landed and not self.took_off and \
                self.t_s - self.armed_at_s > self.params["DISARM_DELAY"]:
            self._disarm("Disarming: no takeoff")
        self._check_gcs_failsafe()
        target, climb_limit = self._target()
        self._fly(dt_s, target, climb_limit)

    def _check_gcs_failsafe(self) -> None:
        """Armed, the ground station heard once and then silent for the
        timeout: disarm on the ground, else the failsafe's mode (once, until
        the ground station is heard again)."""
        px4 = self.flavor == "px4"
        action = int(self.params["NAV_DLL_ACT" if px4 else "FS_GCS_ENABLE"])
        timeout = self.params["COM_DL_LOSS_T" if px4 else "FS_GCS_TIMEOUT"]
        heard = math.isfinite(self.last_gcs_s)
        if not action or not heard or not self.armed or self.gcs_failsafe or self.t_s - self.last_gcs_s <= timeout:
            return
        self.gcs_failsafe = True
        if self.landed:
            self._disarm("GCS Failsafe: disarming")
            return
        mode = GCS_FAILSAFE_MODE[self.flavor].get(action, "LAND")
        self.say(2, f"GCS Failsafe: {mode}")
        self._enter(mode)

    def _target(self) -> tuple[FloatArray | None, float | None]:
        """Where the position controller steers, and a fixed descent rate
        (LAND) if there is one."""
        if not self.armed or self.landed:
            return None, None
        land_speed = self.params["LAND_SPEED"] / 100.0
        if self.mode == "LAND":
            return np.array([self.pos[0], self.pos[1], 0.0]) if self.target is None else \
                np.array([self.target[0], self.target[1], 0.0]), land_speed
        if self.mode == "RTL":
            alt = max(-self.pos[2], self.params["RTL_ALT"] / 100.0)
            if self.rtl_phase == "climb":
                if -self.pos[2] >= alt - 0.1:
                    self.rtl_phase = "return"
                return np.array([self.pos[0], self.pos[1], -alt]), None
            if self.rtl_phase == "return":
                if math.hypot(self.pos[0], self.pos[1]) < 0.3:
                    self.rtl_phase = "land"
                return np.array([0.0, 0.0, -alt]), None
            return np.array([0.0, 0.0, 0.0]), land_speed
        if self.target is None:
            self.target = self.pos.copy()
        if self.mode == "LOITER" and self.flavor == "ardupilot":  # the pilot's stick sets the climb rate
            climb = self.pilot_climb_mps()
            if climb < 0.0:
                return np.array([self.target[0], self.target[1], 0.0]), -climb
            if climb > 0.0:
                self.target[2] = self.pos[2] - climb  # a step ahead of the copter, held where the stick centres
        return self.target, None

    def pilot_climb_mps(self) -> float:
        """LOITER's climb rate from RC channel 3 (up positive) [m/s]: zero
        within the dead zone about mid-stick, full rate at either end."""
        dz, mid = THROTTLE_DEADZONE_PWM, THROTTLE_MID_PWM
        off = self.throttle_pwm - mid
        if abs(off) <= dz:
            return 0.0
        up = self.params["PILOT_SPEED_UP"] / 100.0
        down = self.params["PILOT_SPEED_DN"] / 100.0 or up
        frac = min((abs(off) - dz) / (mid - THROTTLE_MIN_PWM - dz), 1.0)
        return frac * (up if off > 0 else -down)

    def _fly(self, dt: float, target: FloatArray | None, descent_mps: float | None) -> None:
        p = self.params
        if target is None:
            a_cmd = np.array([0.0, 0.0, GRAVITY])  # motors off in the air: it falls
            if self.landed:
                self.vel[:] = 0.0
                self.acc[:] = 0.0
                return
        else:
            v_cmd = self.pos_gain * (target - self.pos)
            v_xy, v_max = float(np.linalg.norm(v_cmd[:2])), p["WPNAV_SPEED"] / 100.0
            if v_xy > v_max:
                v_cmd[:2] *= v_max / v_xy
            v_cmd[2] = min(max(v_cmd[2], -p["WPNAV_SPEED_UP"] / 100.0), p["WPNAV_SPEED_DN"] / 100.0)
            if descent_mps is not None:
                v_cmd[2] = descent_mps
            a_cmd = self.vel_gain * (v_cmd - self.vel)
            a_norm, a_max = float(np.linalg.norm(a_cmd)), p["WPNAV_ACCEL"] / 100.0
            if a_norm > a_max:
                a_cmd *= a_max / a_norm
        self.acc += (a_cmd - self.acc) * (1.0 - math.exp(-dt / self.attitude_tau_s))
        self.vel += self.acc * dt
        self.pos += self.vel * dt
        if self.target_yaw is not None:
            reach = p["ATC_SLEW_YAW"] / 100.0 * math.pi / 180.0 * dt
            self.yaw = wrap_pi(self.yaw + min(max(wrap_pi(self.target_yaw - self.yaw), -reach), reach))
        if self.pos[2] >= 0.0 and self.vel[2] >= 0.0:  # touched the ground
            self.pos[2] = 0.0
            self.vel[:] = 0.0
            self.acc[:] = 0.0
            if not self.landed and (self.mode in ("LAND", "RTL") or not self.armed):
                self.landed = True
                self.say(6, "Land complete")
                if self.armed:
                    self._disarm("Disarming motors")
            elif not self.landed and self.took_off and self.t_s - self.armed_at_s > 1.0:
                self.landed = True  # flown into the ground: stays armed, as Copter does
