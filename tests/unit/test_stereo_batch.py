"""The batched stereo runs (`agents.stereo.batch`, `single.run_nbv_batch`,
what `camnet experiment nbv-*` runs in sim mode) against the reference, one
camera at a time (`agent.StereoAgent`, `flow.realize`, `nbv.nbv_step`,
`single.run_nbv`): the same poses, estimates and scores to round-off, in each
of §V's set-ups (3-D static, 2-D on the ground, the rings under the
constant-acceleration model) and on the flow's edge cases (a step halved at
the FoV's edge, no step possible, rotations too small for Rodrigues'
formula, a camera that sees nothing)."""

from __future__ import annotations

import numpy as np
import pytest

from camnet.agents.stereo import batch, flow, nbv
from camnet.agents.stereo.agent import METHODS, StereoParams, look_at
from camnet.scenarios.stereo.experiments import SETUPS, baseline_schedule, make_world
from camnet.scenarios.stereo.single import run_nbv, run_nbv_batch
from camnet.world_sim.stereo import StereoWorld

RIG = StereoParams().rig()


@pytest.mark.parametrize("setup_name,seeds", [("nbv-static", [0, 1]), ("nbv-static-2d", [2]), ("nbv-mobile", [3])])
def test_batched_runs_are_the_reference_runs(setup_name, seeds):
    """The four methods (the baselines on the NBV runs' schedule) for each
    seed, batched and one by one over 20 images: poses to 1e-10 b, errors
    and traces to 1e-8 relative, the same targets in view at every image."""
    setup = SETUPS[setup_name]
    p = StereoParams(model="accel" if setup.kind == "rings" else "static", start=setup.quick_start,
                     on_ground=setup.on_ground)
    images = 20
    ref = {}
    for s in seeds:
        for m in ("supremum", "centroid"):
            ref[m, s] = run_nbv(p, m, make_world(setup, p, s), images)
        for m in ("straight", "circle"):
            ref[m, s] = run_nbv(p, m, make_world(setup, p, s), images,
                                travel_schedule=baseline_schedule(ref["supremum", s], ref["centroid", s]))
    keys = [(m, s) for s in seeds for m in METHODS]
    schedules = [baseline_schedule(ref["supremum", s], ref["centroid", s]) if m in ("straight", "circle") else None
                 for m, s in keys]
    out = dict(zip(keys, run_nbv_batch(p, [m for m, _ in keys], [make_world(setup, p, s) for _, s in keys], images,
                                       schedules)))
    for k, a in ref.items():
        b = out[k]
        assert b.seen == a.seen and b.all_in_view == a.all_in_view, k
        assert np.abs(np.array(b.poses) - np.array(a.poses)).max() < 1e-10, k
        np.testing.assert_allclose(b.error, a.error, rtol=1e-8, err_msg=str(k))
        np.testing.assert_allclose(b.trace, a.trace, rtol=1e-8, err_msg=str(k))
        np.testing.assert_allclose(b.nees, a.nees, rtol=1e-7, err_msg=str(k))
        np.testing.assert_allclose(b.final_nees, a.final_nees, rtol=1e-7, err_msg=str(k))


def test_batched_flow_is_the_reference_flow_at_the_edges():
    """flow.realize one at a time against batch.realize for all at once, on
    poses drawn so that targets sit at the FoV's edge (steps halved, some
    flows with no feasible step at all), rotations that fall below
    Rodrigues' small-angle threshold as the flow settles, the ground rig,
    and flows that guard only some targets."""
    rng = np.random.default_rng(7)
    M, T = 24, 5
    r = np.column_stack([rng.uniform(-6, -2, M), rng.uniform(-0.5, 0.5, M), rng.uniform(-0.3, 0.3, M)])
    xs = rng.uniform(-0.6, 0.6, (M, T, 3))
    look = xs.mean(axis=1) + rng.normal(0, 0.35, (M, 3))  # looking off-centre: some targets near the edge
    R = np.array([look_at(a, c) for a, c in zip(r, look)])
    r_star = r + rng.normal(0, 0.05, (M, 3))
    z_hat = xs.mean(axis=1) - r_star
    z_hat /= np.linalg.norm(z_hat, axis=1, keepdims=True)
    inside = batch.in_view(RIG, batch.relative(R, r, xs))
    guarded = inside & (rng.uniform(size=(M, T)) < 0.85)
    xs[0, 0] = r[0] - 2.0 * R[0][:, 2]  # behind camera 0, and guarded: no step of its flow is feasible
    guarded[0, 0] = True
    halted = 0
    for on_ground, units, rho in ((False, "b2", 1.0), (True, "b2", 1.0), (False, "px2", 100.0),
                                  (False, "range", 0.01)):
        br, bR = batch.realize(RIG, rho, r, R, r_star, z_hat, xs, guarded, 0.1, dt=0.1, max_steps=150,
                               on_ground=on_ground, phi_units=units)
        for i in range(M):
            ar, aR = flow.realize(r[i], R[i], r_star[i], z_hat[i], flow.Barriers(RIG, rho, units),
                                  xs[i][guarded[i]], 0.1, dt=0.1, max_steps=150, on_ground=on_ground)
            assert np.abs(br[i] - ar).max() < 1e-10 and np.abs(bR[i] - aR).max() < 1e-10, (i, on_ground, units)
            halted += int(np.array_equal(ar, r[i]) and np.array_equal(aR, R[i]))
    assert halted == 4  # camera 0's flow in each case, and no other


def test_rodrigues_batched_matches_the_reference_at_every_scale():
    for scale in (0.0, 1e-14, 1e-9, 1e-3, 0.5, 3.0):
        w = np.random.default_rng(3).normal(size=(6, 3)) * scale
        for i, a in enumerate(batch.expm_skew(w)):
            np.testing.assert_allclose(a, flow.expm_so3(flow.skew(w[i])), atol=1e-15, rtol=1e-13)
            np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-14)


def test_batched_nbv_step_matches_the_reference():
    """(15) by 50 substeps of (16)-(19): batched in the camera frame against
    `nbv.NbvPotential` in the world frame."""
    rng = np.random.default_rng(5)
    M = 12
    p0 = np.column_stack([rng.uniform(-1, 1, M), rng.uniform(-1, 1, M), rng.uniform(2, 40, M)])
    R = np.array([look_at(rng.normal(size=3) * 5, np.zeros(3)) for _ in range(M)])
    A = rng.normal(size=(M, 3, 3))
    prior = A @ A.transpose(0, 2, 1) * rng.uniform(1e-4, 1.0, (M, 1, 1)) + 1e-6 * np.eye(3)
    Q, K = np.eye(3), np.array([1.0, 1.0, 7.0])
    out = batch.nbv_step(RIG, R, Q, prior, p0, K, 0.1)
    for i in range(M):
        ref = nbv.nbv_step(nbv.NbvPotential(RIG, R[i], Q, prior[i]), p0[i], np.diag(K), 0.1)
        np.testing.assert_allclose(out[i], ref, atol=1e-12, rtol=1e-12)


def test_a_camera_that_sees_nothing_stays_and_is_scored_nan():
    """Targets wide of the FoV on either side (none in S): no filter, no
    move, NaN scores, as `run_nbv` has it, while the batch's other camera
    goes on."""
    p = StereoParams(start=(-10.0, 0.0, 0.0))

    def worlds():
        return [StereoWorld(RIG, np.array([[0.0, 30.0, 0.0], [0.0, -30.0, 0.0]]), seed=0),
                StereoWorld(RIG, np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.1]]), seed=0)]

    out = run_nbv_batch(p, ["supremum", "supremum"], worlds(), 5)
    ref = [run_nbv(p, "supremum", w, 5) for w in worlds()]
    assert np.isnan(out[0].error).all() and np.isnan(ref[0].error).all() and out[0].seen == [0] * 5
    assert all(np.array_equal(q, out[0].poses[0]) for q in out[0].poses) and out[0].final_nees == []
    np.testing.assert_allclose(out[1].error, ref[1].error, rtol=1e-8)
    with pytest.raises(ValueError, match="unknown method"):
        batch.Cameras.create(p, ["grid-square"], np.zeros((1, 3)), 2)


def test_batched_sensing_applies_the_worlds_calibration_error():
    """A world with a calibration error (world_sim.stereo.Distortion, as
    nbv-noise-model's): the batch's own sensing against `StereoWorld.sense`
    through `run_nbv`, image for image."""
    from camnet.world_sim.stereo import Distortion

    p = StereoParams(start=(-10.0, 0.0, 0.0))
    d = Distortion(dy_right=1.5, f_right_scale=1.003, y_per_disparity=0.02)

    def world(seed):
        return StereoWorld.static_cube(RIG, 5, seed, dt=p.dt, distortion=d)

    methods = ["supremum", "straight"]
    out = run_nbv_batch(p, methods, [world(4), world(4)], 15)
    for m, b in zip(methods, out):
        a = run_nbv(p, m, world(4), 15)
        assert b.seen == a.seen
        np.testing.assert_allclose(b.error, a.error, rtol=1e-8, err_msg=m)
        assert np.abs(np.array(b.poses) - np.array(a.poses)).max() < 1e-10, m
