"""The Rerun layout every camnet recording carries, and its entity roots.

Left: the world in 3-D; right, top to bottom: the scenario's panels, how
old each robot's copy of each other robot's state is, and the event log.
Each robot keeps one colour in every view. A scenario's recorder fills the
world view and its panels (`layout`).
"""

from __future__ import annotations

import rerun.blueprint as rrb

# Entity roots: names carry units and frames.
WORLD = "world"  # ENU [m] (or the scenario's unit), z up from the ground plane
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
