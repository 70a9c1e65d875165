"""The vehicles world_sim can fly a robot with, behind one interface.

A `Vehicle` takes the robot's waypoint [m, rad; world ENU], advances with the
world tick, and reports the robot's true position (and heading) as the
vehicle has it. `QuadVehicle` is the SITL quadrotor's dynamics in process
(for `camnet sim`, deterministic and in virtual time); `LinkedVehicle` is a
MAVLink vehicle on its adapter thread (for `camnet up`: camnet's SITL
endpoint or any autopilot), which reports nothing until it is flying.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from camnet.vehicle_links.frames import LocalFrame
from camnet.vehicle_links.quad import QuadAutopilot
from camnet.vehicle_links.status import VehicleStatus

if TYPE_CHECKING:
    from camnet.vehicle_links.mavlink_link import MavlinkVehicle

FloatArray = npt.NDArray[np.float64]
QUAD_DT_S = 0.02  # the in-process quad's integration step (as the endpoint's)


class Vehicle(Protocol):
    def command(self, waypoint_enu: FloatArray, yaw_enu: float | None) -> None: ...

    def step(self, dt_s: float) -> None: ...

    def pose(self) -> tuple[FloatArray, float] | None:
        """(position [m; ENU], yaw [rad; ENU]) while it flies, else None."""
        ...

    def status(self) -> VehicleStatus | None: ...

    def land(self, *, for_loss: bool = False) -> None:
        """Bring it down; `for_loss`: its robot leaves because this vehicle is lost."""
        ...

    def landing_confirmed(self) -> bool:
        """The vehicle acknowledged a landing (or needs none)."""
        ...

    def ready_bound_s(self) -> float:
        """The longest it may take to fly at its start [s wall]; 0: at once."""
        ...

    def rejoined(self) -> bool:
        """Its robot is taken back after the vehicle was lost (phase
        `rejoining`); False when it cannot be (no longer rejoining, or landing)."""
        ...

    def close(self) -> None: ...


@dataclass
class QuadVehicle:
    """The SITL quadrotor's autopilot and dynamics stepped in process, in
    GUIDED flight from the start (no MAVLink, no start-up)."""

    frame: LocalFrame
    ap: QuadAutopilot = field(default_factory=lambda: QuadAutopilot(startup_s=0.0))
    _carry_s: float = 0.0

    @classmethod
    def hovering(cls, start_enu: FloatArray, frame: LocalFrame, *, max_speed_mps: float) -> QuadVehicle:
        v = cls(frame)
        ap = v.ap
        ap.params["WPNAV_SPEED"] = ap.params["WPNAV_SPEED_UP"] = ap.params["WPNAV_SPEED_DN"] = 100.0 * max_speed_mps
        ap.pos = frame.to_ned(start_enu)
        ap.mode, ap.armed, ap.landed, ap.took_off = "GUIDED", True, False, True
        ap.target = ap.pos.copy()
        return v

    def command(self, waypoint_enu: FloatArray, yaw_enu: float | None) -> None:
        self.ap.set_target(self.frame.to_ned(waypoint_enu), None if yaw_enu is None else LocalFrame.yaw_to_ned(yaw_enu))

    def step(self, dt_s: float) -> None:
        self._carry_s += dt_s
        while self._carry_s >= QUAD_DT_S - 1e-12:
            self.ap.step(QUAD_DT_S)
            self._carry_s -= QUAD_DT_S

    def pose(self) -> tuple[FloatArray, float] | None:
        return self.frame.to_enu(self.ap.pos), LocalFrame.yaw_to_enu(self.ap.yaw)

    def status(self) -> VehicleStatus | None:
        p, yaw = self.pose()  # type: ignore[misc]
        t = None if self.ap.target is None else self.frame.to_enu(self.ap.target)
        phase = "flying" if self.ap.armed and not self.ap.landed else "landed"
        return VehicleStatus(phase, self.ap.mode, self.ap.armed, 0.0, p, yaw, t, "", (), self.ap.battery_pct())

    def land(self, *, for_loss: bool = False) -> None:
        self.ap.land()

    def landing_confirmed(self) -> bool:
        return True

    def ready_bound_s(self) -> float:
        return 0.0  # hovering at its start from the first step

    def rejoined(self) -> bool:
        return False  # never lost: in process, nothing between the world and it

    def close(self) -> None:
        pass


@dataclass
class LinkedVehicle:
    """A MAVLink vehicle: the adapter thread does the talking."""

    link: MavlinkVehicle

    def command(self, waypoint_enu: FloatArray, yaw_enu: float | None) -> None:
        if self.link.phase == "flying":  # before that the adapter's own setpoints (takeoff, start) hold
            self.link.set_waypoint(waypoint_enu, yaw_enu)

    def step(self, dt_s: float) -> None:
        pass  # the vehicle flies itself

    def pose(self) -> tuple[FloatArray, float] | None:
        s = self.link.status()
        if s.phase != "flying" or s.position_enu is None:
            return None
        return s.position_enu, (s.yaw_enu if s.yaw_enu is not None and math.isfinite(s.yaw_enu) else 0.0)

    def status(self) -> VehicleStatus | None:
        return self.link.status()

    def land(self, *, for_loss: bool = False) -> None:
        self.link.land(for_loss=for_loss)

    def landing_confirmed(self) -> bool:
        return self.link.landing_confirmed()

    def ready_bound_s(self) -> float:
        return self.link.settings.sequence_bound_s()

    def rejoined(self) -> bool:
        return self.link.rejoined()

    def close(self) -> None:
        self.link.stop()
