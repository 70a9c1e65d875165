"""Tracking teams in `camnet sim`: one tracker on the mesh runs exactly as
the pure loop, a far tracker follows the target through its teammates'
estimates, and the run folder."""


from __future__ import annotations

import json
import math
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from helpers import load_as, sim_folder, simulate
from recorded_checks import sector_margins, world_steps

from camnet.runtime.runfolder import read_metrics
from camnet.scenarios.tracking.config import TrackingConfig

TEAM = "configs/tracking_team.toml"


team_cfg = partial(load_as, TEAM, TrackingConfig)  # team_cfg(**overrides) -> TrackingConfig


@pytest.fixture(scope="module")
def team_run(tmp_path_factory) -> tuple[TrackingConfig, Path]:
    """camnet sim of the team config for 25 steps: its config and run folder."""
    cfg = team_cfg(**{"run.duration_s": 5.0})
    return cfg, sim_folder(cfg, tmp_path_factory.mktemp("tracking_team"))


# the tests on the one team run share a worker, so the run is made once: one xdist group under --dist
# loadgroup; make test's worksteal hands out neighbouring tests together (a steal could still split them)
TEAM_RUN = pytest.mark.xdist_group("tracking_team_run")


@pytest.mark.long  # 18 s of one core: make test-long (make test's five minutes)
def test_a_tracker_far_from_the_target_follows_it_through_the_mesh():
    """r3 starts 45 m from the target and does not see it in the run; with
    the mesh its estimate follows the teammates' (it adopts theirs), without
    the mesh (every frame lost) its estimate stays at the prior while the
    target moves."""
    robots = [{"id": "r1", "start": [-1.5, 0.0, 0.0]}, {"id": "r2", "start": [0.0, -1.5, 1.5708]},
              {"id": "r3", "start": [-45.0, 0.0, 0.0]}]
    errs = {}
    for loss in (0.0, 1.0):
        cfg = team_cfg(**{"run.duration_s": 16.0, "robots": robots, "mesh.link.loss": loss,
                          "tracking.objective": "own"})
        sim = simulate(cfg)
        sim.start()
        e = []
        for _ in range(cfg.steps):
            sim.tick()
            est = sim.robots["r3"].estimate()
            e.append(np.hypot(est[0] - sim.world.world.target[0], est[1] - sim.world.world.target[1]))
        errs[loss] = (e, sim.robots["r3"].adopted, sim.robots["r3"].node.stats.frames_heard)
    shared, alone = errs[0.0], errs[1.0]
    assert shared[2] > 0 and alone[2] == 0 and shared[1] > 0 and alone[1] == 0
    assert np.mean(shared[0][-20:]) < 1.0 and np.mean(alone[0][-20:]) > 2.0


@TEAM_RUN
def test_team_run_writes_its_folder(team_run):
    """The run folder of camnet sim on the team config; the team's
    detections recomputed from the per-robot rows (any robot measured the
    target) agree with the world's."""
    _, run_dir = team_run
    on_disk = json.loads((run_dir / "summary.json").read_text())
    assert on_disk["steps"] == 25 and set(on_disk["robots"]) == {"r1", "r2", "r3"}
    assert on_disk["late_controls"] == 0
    rows = read_metrics(run_dir)
    by_step: dict[float, bool] = {}
    for t, src, name, v in rows:
        if src == "world" and name.startswith("detected/"):
            by_step[t] = by_step.get(t, False) or v > 0.5
    assert len(by_step) == 25
    assert on_disk["team_beta_pct"] == pytest.approx(100.0 * sum(by_step.values()) / 25)
    from helpers import recorded_entities

    entities = recorded_entities(run_dir / "recording.rrd")
    assert {"/world/targets/t1", "/world/robots/r1/fov", "/world/estimates/r2/t1", "/metrics/tracking/beta_pct/r3",
            "/mesh/age_s/r1/r2"} <= entities


@TEAM_RUN
def test_recorded_detections_beta_and_errors_match_a_recount_from_the_recorded_truth(team_run):
    """The team run's headline figures recounted from its recorded truth,
    step by step: each robot's detection by a sector test of our own on its
    recorded pose and the recorded target (range <= gamma, at most alpha/2
    off the heading), hence its beta (100 n / k) and the team's (any robot);
    and each robot's error from its recorded estimate (that of step k - 1,
    which came with its control for step k) and the target's truth at
    k - 1 (at 0 the configured start). The recorded values are the full
    float64 (repr): detections and betas, an integer count over k, must be
    equal; an error to the rounding of one hypot (1e-12). P_d is not
    checked here: the recorded p_detect is at the robot's own pose estimate
    and the team's predicted target Gaussian, neither of which is recorded
    (tests/unit/test_tracking.py checks P_d (24) against Monte Carlo)."""
    cfg, run_dir = team_run
    p, ids = cfg.tracking, [r.id for r in cfg.robots]
    steps = world_steps(read_metrics(run_dir), p.dt)
    assert list(steps) == list(range(1, cfg.steps + 1))
    truth = {0: tuple(p.target_start[:2])}
    seen, team_seen, nearest_edge = dict.fromkeys(ids, 0), 0, math.inf
    for k, row in steps.items():
        truth[k] = (row["target_x_m/t1"], row["target_y_m/t1"])
        detected = {}
        for rid in ids:
            pose = (row[f"x_m/{rid}"], row[f"y_m/{rid}"], row[f"yaw_rad/{rid}"])
            margins = sector_margins(pose, truth[k], alpha_rad=p.alpha, gamma_m=p.gamma)
            nearest_edge = min(nearest_edge, *map(abs, margins))
            detected[rid] = min(margins) >= 0.0 and math.dist(pose[:2], truth[k]) > 0.0
            seen[rid] += detected[rid]
            assert row[f"detected/{rid}"] == float(detected[rid]), f"step {k}, {rid}: detected"
            assert row[f"beta_pct/{rid}"] == 100.0 * seen[rid] / k, f"step {k}, {rid}: beta_pct"
            error_m = math.dist((row[f"estimate_x_m/{rid}"], row[f"estimate_y_m/{rid}"]), truth[k - 1])
            assert row[f"error_m/{rid}"] == pytest.approx(error_m, rel=1e-12, abs=1e-15), f"step {k}, {rid}: error"
        team_seen += any(detected.values())
        assert row["team_beta_pct"] == 100.0 * team_seen / k, f"step {k}: team_beta_pct"
    assert nearest_edge > 1e-9  # no detection decided by rounding
    assert 0 < min(seen.values()) < cfg.steps  # the recount has misses to find
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["team_beta_pct"] == pytest.approx(100.0 * team_seen / cfg.steps, rel=1e-12)
    for rid in ids:
        assert summary["robots"][rid]["beta_pct"] == pytest.approx(100.0 * seen[rid] / cfg.steps, rel=1e-12)


@TEAM_RUN
def test_recorded_p_detect_matches_a_monte_carlo_of_its_recorded_gaussian(team_run):
    """P_d (24) on the run's recorded telemetry: each tracker reports the
    p_detect its controller worked with and the pose and predicted target
    Gaussian it is of; a Monte Carlo of that Gaussian inside the sector
    (our own test: range <= gamma, at most alpha/2 off the heading; the
    triangle ABC where the config asks for it) must agree within four of
    its standard errors, sqrt(p (1 - p) / N), plus 1e-3 for the quadrature."""
    cfg, run_dir = team_run
    t = cfg.tracking
    rows: dict[tuple[float, str], dict[str, float]] = {}
    for t_s, src, name, value in read_metrics(run_dir):
        if name == "p_detect" or name.startswith("p_detect_of/"):
            rows.setdefault((t_s, src), {})[name.removeprefix("p_detect_of/")] = value
    samples = [r for r in rows.values() if {"p_detect", "x", "mx", "syy"} <= set(r)]
    assert len(samples) >= 30, len(samples)
    rng = np.random.default_rng(5)
    n = 20_000
    checked = 0
    for r in samples[:: max(1, len(samples) // 30)]:
        Sigma = np.array([[r["sxx"], r["sxy"]], [r["sxy"], r["syy"]]])
        d = rng.multivariate_normal([r["mx"], r["my"]], Sigma, n) - [r["x"], r["y"]]
        hx, hy = math.cos(r["theta"]), math.sin(r["theta"])
        along = hx * d[:, 0] + hy * d[:, 1]
        off = np.arctan2(np.abs(hx * d[:, 1] - hy * d[:, 0]), along)  # the angle off the heading, unwrapped
        if t.triangle:  # ABC: within alpha/2 of the heading and short of BC, gamma cos(alpha/2) ahead
            inside = (off <= t.alpha / 2) & (along <= t.gamma * math.cos(t.alpha / 2))
        else:
            inside = (off <= t.alpha / 2) & (np.hypot(d[:, 0], d[:, 1]) <= t.gamma)
        p_mc = inside.mean()
        tol = 4 * math.sqrt(max(p_mc * (1 - p_mc), 1 / n) / n) + 1e-3
        assert abs(r["p_detect"] - p_mc) <= tol, (r, p_mc, tol)
        checked += 1
    assert checked >= 25


@pytest.mark.long  # 7-13 s of one core: make test-long (make test's five minutes)
def test_one_tracker_on_the_mesh_runs_exactly_as_the_pure_loop():
    """camnet sim of a one-tracker scenario (Referee, TrackerAgent with its
    mesh node, messages) against `run_tracking` (world and agent called
    directly): the same seed gives the same target path, estimates and
    detections, step for step."""
    from camnet.agents.tracking.params import TrackingParams
    from camnet.scenarios.tracking.experiments import single_config
    from camnet.scenarios.tracking.single import run_tracking

    p = TrackingParams(steps=120, target_sigma=0.3)
    for method in ("visibility", "potential"):
        pure = run_tracking(p, method, seed=4)
        sim = simulate(single_config(p, method, 4, "x"))
        sim.start()
        for k in range(p.steps):
            sim.tick()
            assert np.allclose(sim.world.world.target, pure.target[k], atol=1e-12)
            assert np.allclose(sim.robots["r1"].core.ekf.q, pure.estimate[k], atol=1e-9)
        assert sim.world.detections["r1"] == sum(pure.detected)
