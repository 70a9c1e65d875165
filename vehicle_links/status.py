"""What the monitor shows of a vehicle (kept apart so that world_sim need
not import pymavlink)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class VehicleStatus:
    phase: str
    mode: str
    armed: bool
    heartbeat_age_s: float
    position_enu: FloatArray | None
    yaw_enu: float | None
    setpoint_enu: FloatArray | None
    error: str
    texts: tuple[str, ...]
    battery_pct: float = -1.0  # SYS_STATUS battery_remaining; -1 unknown
    sensors_healthy: bool = True  # SYS_STATUS: every enabled sensor reports healthy
    failed: bool = False  # a step failed for good (the vehicle may since have landed or be holding)
