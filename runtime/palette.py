"""Colours and metric names shared by the recording (Rerun) and the plots
(matplotlib), kept apart so that a report does not import rerun."""

from __future__ import annotations

PALETTE = [
    (230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
    (70, 240, 240), (240, 50, 230), (210, 245, 60), (250, 190, 212), (0, 128, 128),
]
STATE_METRICS = ("x_m", "y_m", "z_m", "yaw_rad", "pan_rad", "tilt_rad")  # metrics.csv names per component
TARGET_RGB = (20, 20, 20)  # a target's truth
LANDMARK_RGB = (150, 150, 150)  # landmarks, workspace walls, paths


def robot_color(roster: list[str], robot: str) -> tuple[int, int, int]:
    """A robot's colour in every view: its roster index in the palette."""
    idx = roster.index(robot) if robot in roster else len(roster)
    return PALETTE[idx % len(PALETTE)]
