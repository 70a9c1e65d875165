"""camnet's coverage cost H (6), midpoint quadrature over the sampled Q,
against the exact areas of tests/exact_coverage.py (shapely booleans of the
field-of-view discs): the value itself, not only its changes (issue 20,
finding 2: H returned as the mean of h instead of its integral, 5.3x off,
passed every circular-camera unit test)."""

from __future__ import annotations

import numpy as np
import pytest
from exact_coverage import exact_H
from helpers import QUADRATURE_TOL

from camnet.agents.coverage.circular import coverage_cost
from camnet.agents.coverage.environment import sample_grid
from camnet.registry import load_config

CFG = load_config("configs/indoor_coverage.toml")


@pytest.mark.parametrize("seed", range(12))
def test_H_is_the_exact_integral_of_h_over_Q(seed):
    rng = np.random.default_rng(seed)
    env, cam = CFG.environment(), CFG.camera.optics()
    (poly,) = CFG.world.environment.polygons
    n = 1 + seed % 4
    states = np.column_stack([rng.uniform(0.0, 3.7, n), rng.uniform(0.0, 2.2, n), rng.uniform(0.4, 2.5, n)])
    exact = exact_H(states, poly.vertices, poly.phi, a=cam.a, b=cam.b_m, half_angle_rad=cam.half_angle_rad,
                    w=cam.w_m2)
    assert coverage_cost(states, sample_grid(env, CFG.world.metrics_grid_m), cam) == pytest.approx(
        exact, rel=QUADRATURE_TOL)
    # a finer grid comes closer: the error is the quadrature's, shrinking with the spacing
    fine = coverage_cost(states, sample_grid(env, 0.005), cam)
    assert fine == pytest.approx(exact, rel=QUADRATURE_TOL / 4)  # 5 mm: at most 0.011 % over 200 teams


def test_no_camera_leaves_the_prior_over_all_of_Q():
    """h = w everywhere (5): H = w phi |Q|, |Q| = 3 x 2.2 m^2 for the indoor parallelogram."""
    cam = CFG.camera.optics()
    H = coverage_cost(np.zeros((0, 3)), sample_grid(CFG.environment(), 0.02), cam)
    assert H == pytest.approx(cam.w_m2 * 1.0 * 3.0 * 2.2, rel=QUADRATURE_TOL)
