"""The stereo scenario (Freundlich et al.): `scenario = "stereo"` in a config
file selects this model.

[stereo] holds the paper's parameters under the names of
`agents.stereo.agent.StereoParams` (its field list is the schema, so the two
cannot drift apart; lengths in baselines b, or in metres with `baseline` in
metres), plus the method, the targets and the team objective; [[robots]] are
stereo cameras with a start position and the point they first look at. The
run's length sets the number of images: duration_s / dt, plus the first.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, create_model, model_validator

from camnet.agents.stereo.agent import GRIDS, METHODS, StereoParams, look_at
from camnet.agents.stereo.flow import PHI_UNITS
from camnet.agents.stereo.team import MAX_SHARED_TARGETS
from camnet.runtime.config import ROBOT_ID, EventCfg, MeshCfg, RunCfg, SecurityCfg, SteppedTeam, Strict, ZenohCfg

NOT_CONFIGURED = ("start",)  # per camera in [[robots]]
Method = Literal["supremum", "centroid", "straight", "circle", "grid-square", "grid-triangle"]
assert set(typing.get_args(Method)) == {*METHODS, *GRIDS}


def _params_fields() -> dict[str, Any]:
    hints = typing.get_type_hints(StereoParams)
    special = {"model": Literal["static", "accel"], "phi_units": Literal[PHI_UNITS]}
    return {f.name: (special.get(f.name, hints[f.name]), f.default)
            for f in dataclasses.fields(StereoParams) if f.name not in NOT_CONFIGURED}


PARAMS_FIELDS = _params_fields()  # name -> (type, default) of each configured StereoParams field
_ParamsCfg = create_model("_ParamsCfg", __base__=Strict, **PARAMS_FIELDS)  # type: ignore[call-overload]


class StereoCfg(_ParamsCfg):  # type: ignore[misc, valid-type]
    """§V of Freundlich et al. (see StereoParams for each field), plus the
    method, the team objective and the targets (`world_sim.stereo`)."""

    method: Method = "supremum"
    objective: Literal["team", "own"] = Field(
        "team", description="team: Algorithm 1 on the team's estimates (the cameras' fused by covariance "
                            "intersection); own: each camera on its own filters")
    targets: Literal["static", "square", "rings", "accel"] = Field(
        "static", description="static: uniform in a cube of cube_side at the origin; square: in the square on "
                              "the ground (z = 0); rings: the Olympic rings of §V-D; accel: from the cube, at "
                              "random constant acceleration (world_sim.stereo.make_world)")
    n_targets: int = Field(5, ge=1, le=MAX_SHARED_TARGETS, description="static and accel targets (rings: 5)")
    positions: list[tuple[float, float, float]] = Field(
        [], max_length=MAX_SHARED_TARGETS, description="static targets at these positions (instead of targets "
                                                       "and n_targets)")
    cube_side: float = Field(1.0, gt=0)
    ring_radius: float = Field(1.0, gt=0)
    ring_period: float = Field(40.0, gt=0)
    accel_sigma: float = Field(0.05, gt=0)
    distortion: tuple[float, float, float] = Field(
        (0.0, 1.0, 0.0), description="the world's calibration error (world_sim.stereo.Distortion): dy_right [px], "
                                     "f_right_scale, y_per_disparity")
    correction: list[tuple[float, float, float]] = Field(
        [], description="§VI-A's learned correction: beta of (36), 6 rows of 3; the cameras correct their raw "
                        "pixels with it, and stereo.Q is then the learned Q")
    lockstep: bool = Field(False, description="camnet up: the world waits for every camera's pose before each "
                           "image (deterministic, as camnet sim) instead of holding a late one")

    @model_validator(mode="after")
    def _ranges(self) -> StereoCfg:
        for name in PARAMS_FIELDS:
            value = getattr(self, name)
            values = value if isinstance(value, tuple) else (value,)
            if any(isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isfinite(v)
                   for v in values):
                raise ValueError(f"stereo.{name} must be finite, got {value!r}")
        for name in ("width_px", "baseline", "travel", "dt", "rho", "flow_dt", "sigma_v", "sigma_a", "grid_edge"):
            if not getattr(self, name) > 0:
                raise ValueError(f"stereo.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.fov_deg < 180:
            raise ValueError(f"stereo.fov_deg must be in (0, 180), got {self.fov_deg}")
        if self.flow_steps < 1 or min(self.K) <= 0:
            raise ValueError("stereo.flow_steps must be >= 1 and stereo.K positive")
        if len(self.Q) != 9:
            raise ValueError(f"stereo.Q must be 9 numbers (a 3 x 3 pixel covariance, row-major), got {len(self.Q)}")
        q = np.array(self.Q, float).reshape(3, 3)
        if not (np.allclose(q, q.T) and np.linalg.eigvalsh(q).min() > 0):
            raise ValueError("stereo.Q must be a symmetric positive definite pixel covariance")
        if self.correction and len(self.correction) != 6:
            raise ValueError(f"stereo.correction is beta of (36): 6 rows of 3, got {len(self.correction)} rows")
        if not all(math.isfinite(v) for row in self.correction for v in row) or not all(
                math.isfinite(v) for v in self.distortion) or self.distortion[1] <= 0:
            raise ValueError("stereo.correction and stereo.distortion must be finite, distortion's scale > 0")
        if self.positions and self.targets != "static":
            raise ValueError("stereo.positions places static targets: leave stereo.targets at 'static'")
        if not all(math.isfinite(v) for x in self.positions for v in x):
            raise ValueError("stereo.positions must be finite")
        if self.targets in ("rings", "accel") and self.model != "accel":
            raise ValueError(f"stereo.targets = {self.targets!r} moves the targets: stereo.model must be 'accel' "
                             f"(the constant-acceleration filter (5b))")
        return self

    @property
    def count(self) -> int:
        """How many targets the world has."""
        return len(self.positions) or (5 if self.targets == "rings" else self.n_targets)

    def params(self, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> StereoParams:
        values = {name: getattr(self, name) for name in PARAMS_FIELDS}
        return StereoParams(**values, start=start)


class CameraCfg(Strict):
    id: str = Field(pattern=ROBOT_ID)
    start: tuple[float, float, float] = Field(description="[x, y, z] of the rig's centre [b or m]")
    look: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="the point the camera first looks at")
    method: Method | None = Field(None, description="default: stereo.method")
    travel_schedule: list[float] = Field(
        [], description="straight and circle: the length of each move (§V-C has the baselines travel what the "
                        "NBV runs did); beyond its end, stereo.travel")


class StereoConfig(SteppedTeam, Strict):
    scenario: Literal["stereo"]
    run: RunCfg = RunCfg()
    stereo: StereoCfg = StereoCfg()
    mesh: MeshCfg = MeshCfg()
    zenoh: ZenohCfg = ZenohCfg()
    security: SecurityCfg = SecurityCfg()
    robots: list[CameraCfg] = Field(min_length=1)
    events: list[EventCfg] = []

    @model_validator(mode="after")
    def _check(self) -> StereoConfig:
        self.check_team("image interval")
        for r in self.robots:
            if not all(math.isfinite(v) for v in (*r.start, *r.look)):
                raise ValueError(f"robot {r.id}: start and look must be finite")
            if any(not (math.isfinite(v) and v >= 0) for v in r.travel_schedule):
                raise ValueError(f"robot {r.id}: travel_schedule must be finite and >= 0")
            if math.dist(r.start, r.look) < 1e-6:
                raise ValueError(f"robot {r.id}: look must differ from start (it sets the viewing direction)")
        return self

    def params(self, robot_id: str | None = None) -> StereoParams:
        start = self.robot(robot_id).start if robot_id else self.robots[0].start
        return self.stereo.params(tuple(float(v) for v in start))  # type: ignore[arg-type]

    def start_pose(self, robot_id: str) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Where a camera takes its first image: its start, looking at its `look` point."""
        r = np.array(self.robot(robot_id).start, float)
        return r, look_at(r, np.array(self.robot(robot_id).look, float))
