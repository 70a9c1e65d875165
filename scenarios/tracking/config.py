"""The tracking scenario (Wei et al.): `scenario = "tracking"` in a config
file selects this model instead of the coverage `Config`.

[tracking] holds the paper's parameters under the names of
`agents.tracking.params.TrackingParams` (its field list is the schema, so the
two cannot drift apart); [[robots]] are unicycle trackers with a start pose
(x, y, theta) and optionally their own method. The run's length sets the
number of steps: duration_s / dt.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Literal

from pydantic import Field, create_model, model_validator

from camnet.agents.tracking.params import TrackingParams
from camnet.runtime.config import ROBOT_ID, EventCfg, MeshCfg, RunCfg, SecurityCfg, SteppedTeam, Strict, ZenohCfg

NOT_CONFIGURED = ("robot_start", "steps")  # per robot in [[robots]]; from run.duration_s


def _params_fields() -> dict[str, Any]:
    hints = typing.get_type_hints(TrackingParams)
    return {f.name: (hints[f.name], f.default) for f in dataclasses.fields(TrackingParams)
            if f.name not in NOT_CONFIGURED}


PARAMS_FIELDS = _params_fields()  # name -> (type, default) of each configured TrackingParams field
_ParamsCfg = create_model("_ParamsCfg", __base__=Strict, **PARAMS_FIELDS)  # type: ignore[call-overload]


class TrackingCfg(_ParamsCfg):  # type: ignore[misc, valid-type]
    """§V of Wei et al. (see TrackingParams for each field), plus the team's
    method, objective and the target's start."""

    method: Literal["visibility", "potential"] = "visibility"
    objective: Literal["team", "own"] = Field(
        "team", description="team: Alg. 1 on the team's P_d (the union of the FoVs); own: each robot's own")
    target_start: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    lockstep: bool = Field(False, description="camnet up: the world waits for every robot's control before each "
                           "step (deterministic, as camnet sim) instead of holding a late one")

    @model_validator(mode="after")
    def _ranges(self) -> TrackingCfg:
        for name in PARAMS_FIELDS:
            value = getattr(self, name)
            values = value if isinstance(value, tuple) else (value,)
            if any(isinstance(v, float) and (not math.isfinite(v) or v <= 0) for v in values):
                raise ValueError(f"tracking.{name} must be finite and > 0, got {value!r}")
        if not self.alpha < 2 * math.pi:
            raise ValueError("tracking.alpha must be below 2 pi")
        if self.triangle and not self.alpha < math.pi:
            raise ValueError("tracking.triangle needs alpha below pi (the triangle ABC turns over past it)")
        if not all(math.isfinite(v) for v in self.target_start) or any(
                abs(v) >= self.half_width for v in self.target_start[:2]):
            raise ValueError("tracking.target_start must be finite and inside W = [-half_width, half_width]^2")
        return self

    def params(self, steps: int, robot_start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> TrackingParams:
        values = {name: getattr(self, name) for name in PARAMS_FIELDS}
        return TrackingParams(**values, steps=steps, robot_start=robot_start)


class TrackerCfg(Strict):
    id: str = Field(pattern=ROBOT_ID)
    start: tuple[float, float, float] = Field(description="[x, y, theta] [m, m, rad]")
    method: Literal["visibility", "potential"] | None = Field(None, description="default: tracking.method")


class TrackingConfig(SteppedTeam, Strict):
    scenario: Literal["tracking"]
    run: RunCfg = RunCfg()
    tracking: TrackingCfg = TrackingCfg()
    mesh: MeshCfg = MeshCfg()
    zenoh: ZenohCfg = ZenohCfg()
    security: SecurityCfg = SecurityCfg()
    robots: list[TrackerCfg] = Field(min_length=1)
    events: list[EventCfg] = []

    @model_validator(mode="after")
    def _check(self) -> TrackingConfig:
        self.check_team("step")
        for r in self.robots:
            if not all(math.isfinite(v) for v in r.start) or max(abs(r.start[0]), abs(r.start[1])) >= \
                    self.tracking.half_width:
                raise ValueError(f"robot {r.id}: start must be finite and inside W")
        return self

    def params(self, robot_id: str | None = None) -> TrackingParams:
        start = self.robot(robot_id).start if robot_id else self.robots[0].start
        return self.tracking.params(self.steps, tuple(float(v) for v in start))  # type: ignore[arg-type]
