"""The default Rerun layout sent with every camnet recording.

Left: the world in 3-D (ENU, metres, z up): Q's outline on the ground, each
camera with its field-of-view footprint and cone, the links that delivered in
each robot's last frame. Right, top to bottom: the team's coverage cost H,
per-robot metrics and, for MAVLink vehicles, link health, setpoint error
and mode / armed state (tabs), how old each robot's copy of each other
robot's state is, and the event log. Each robot keeps one colour in every view.
"""

from __future__ import annotations

import rerun.blueprint as rrb

# Entity roots: names carry units and frames.
WORLD = "world"  # ENU [m], z up from the ground plane that holds Q
TEAM_COST = "metrics/team/H"  # coverage cost (6) at the true states
ROBOT_METRICS = "metrics/robots"  # metrics/robots/<name>/<id>
MESH_AGE = "mesh/age_s"  # mesh/age_s/<observer>/<about> [s; world clock]
EVENTS = "events"
VEHICLE_METRICS = "metrics/vehicles"  # metrics/vehicles/<name>/<id>: MAVLink link health, setpoint error
VEHICLES = "vehicles"  # vehicles/<id>: a MAVLink vehicle's mode, armed state, phase (text)


def series(name: str, origin: str) -> rrb.TimeSeriesView:
    """A time series showing the whole run, not a window around the cursor."""
    whole = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    return rrb.TimeSeriesView(name=name, origin=origin, axis_x=rrb.TimeAxis(view_range=whole))


def layout(world: rrb.Spatial3DView, panels: list[rrb.View | rrb.Container], shares: list[int]) -> rrb.Blueprint:
    """Every run's layout: the world in 3-D on the left; on the right the
    scenario's `panels`, then the mesh ages and the event log (`shares`: the
    rows' heights, panels first), the side panels collapsed."""
    return rrb.Blueprint(
        rrb.Horizontal(
            world,
            rrb.Vertical(*panels, series("Mesh entry age [s]", MESH_AGE), rrb.TextLogView(name="Events", origin=EVENTS),
                         row_shares=shares),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
    )


def default_blueprint(bounds_m: tuple[float, float, float, float]) -> rrb.Blueprint:
    """`bounds_m` = (xmin, ymin, xmax, ymax) of Q: the 3-D view starts looking
    at Q from the south-west and above, all of it in view."""
    xmin, ymin, xmax, ymax = bounds_m
    cx, cy, size = (xmin + xmax) / 2, (ymin + ymax) / 2, max(xmax - xmin, ymax - ymin)
    eye = rrb.EyeControls3D(
        kind=rrb.Eye3DKind.Orbital,
        position=[cx - 0.35 * size, cy - 1.1 * size, 1.0 * size],
        look_target=[cx, cy, 0.3],
        eye_up=[0.0, 0.0, 1.0],
    )
    return layout(
        rrb.Spatial3DView(name="World (ENU, m)", origin=WORLD, eye_controls=eye),
        [series("Coverage cost H (6)", TEAM_COST),
         rrb.Tabs(
             series("Local cost over own FoV", f"{ROBOT_METRICS}/local_cost"),
             series("|dH/dp| per robot", f"{ROBOT_METRICS}/grad_norm"),
             series("Vehicle: setpoint - position [m]", f"{VEHICLE_METRICS}/setpoint_error_m"),
             series("Vehicle: heartbeat age [s]", f"{VEHICLE_METRICS}/heartbeat_age_s"),
             rrb.TextLogView(name="Vehicles: mode, armed, phase", origin=VEHICLES),
         )],
        [2, 2, 2, 2],
    )
