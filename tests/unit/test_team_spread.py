"""A large team's once-a-second work spread over the second (issue 16): with 50 robots, 4 Hz frames and
1 Hz waypoints, each robot's control step falls in the middle of its own TDMA slot in frame (slot mod 4)
of the second, and its report (a team of more than PAIR_MAPS_MAX_ROBOTS reports once a second) goes with
its frame in that same frame, so each frame of the second carries a quarter of the team's steps and
reports instead of the first carrying them all. A small team keeps the timing the papers' runs were
checked with (every step in the second's first frame)."""

import math

import numpy as np
import pytest

from camnet.mesh.node import PAIR_MAPS_MAX_ROBOTS
from camnet.registry import load_config
from camnet.scenarios.coverage.robot import CoverageAgent


def _team(n):
    robots = [{"id": f"r{k + 1}", "start": [0.5 + 0.1 * (k % 10), 0.3 + 0.1 * (k // 10), 0.5]} for k in range(n)]
    # n slots of gamma = 2 estimates a 0.25 s frame, as bench_scale's team at 4 Hz
    return load_config("configs/indoor_coverage.toml", {"robots": robots, "events": [],
                                                       "mesh.entry_airtime_s": 0.25 / (2 * n)})


def _times(cfg, robot, t_end_s):
    """When a robot's agent, ticked at each of its wakes as its process ticks it, steps and reports."""
    agent = CoverageAgent.create(next(r for r in cfg.robots if r.id == robot), cfg, cfg.environment())
    agent.on_pose(0.0, np.array(next(r for r in cfg.robots if r.id == robot).start, float))
    steps, reports, t = [], [], 0.0
    while t < t_end_s:
        out = agent.tick(t)
        if out.cmd is not None:
            steps.append(t)
        if out.telemetry is not None:
            reports.append(t)
        t = max(agent.next_wake_s(t), t + 1e-6)
    return agent.node, steps, reports


@pytest.mark.parametrize("slot", [0, 1, 2, 3, 6, 37, 49])
def test_a_large_teams_steps_and_reports_are_spread_over_the_second(slot):
    n = 50
    assert n > PAIR_MAPS_MAX_ROBOTS
    cfg = _team(n)
    node, steps, reports = _times(cfg, f"r{slot + 1}", 3.0)
    frame_s, slot_s = 0.25, 0.25 / n
    assert node.schedule.frame_s == pytest.approx(frame_s) and node.slot == slot
    own_frame = slot % 4
    assert steps[0] == 0.0  # the first step at once, with the first pose
    later = steps[1:]
    assert len(later) == 3 and np.diff(later) == pytest.approx([1.0, 1.0])  # then 1 Hz
    for t in later:
        assert math.floor((t % 1.0) / frame_s + 1e-9) == own_frame  # its own frame of the second
        assert (t % frame_s) == pytest.approx((slot + 0.5) * slot_s)  # the middle of its own slot
    assert len(reports) == 3  # once a world second, each in its own frame
    for t in reports:
        assert math.floor((t % 1.0) / frame_s + 1e-9) == own_frame
        assert (t % frame_s) == pytest.approx(slot * slot_s, abs=1e-6)  # with its frame, at its slot's start


def test_a_small_team_steps_in_the_seconds_first_frame():
    cfg = _team(3)
    node, steps, _ = _times(cfg, "r3", 2.5)
    slot_s = node.schedule.slot_s
    assert len(steps[1:]) == 3 and all((t % 1.0) == pytest.approx((2 + 0.5) * slot_s) for t in steps[1:])
