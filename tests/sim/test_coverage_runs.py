"""Coverage runs in `camnet sim` (virtual time, one process): stages,
removals and joins, the mesh's policies and partitions, the rectangular and
heterogeneous teams, ties, the quad dynamics against the integrator, and
the run folder; deterministic for a seed."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import SHORT_EVENTS, check_stages, check_tables_drop, recorded_entities

from camnet.registry import load_config
from camnet.sim import run_sim

ENTITIES = {"/world/environment", "/world/robots/r1", "/world/robots/r1/fov", "/world/robots/r1/cone",
            "/world/links/r1", "/metrics/team/H", "/metrics/robots/grad_norm/r1", "/mesh/age_s/r1/r2", "/events"}


def short_config(**extra):
    return load_config("configs/indoor_coverage.toml",
                       {"run.duration_s": 60.0, "events": SHORT_EVENTS, **extra})


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    summary = run_sim(short_config(), runs_root=root, quiet=True)
    return Path(summary["run_dir"])


# the tests on one shared run go to one xdist worker, so the run is made once
SHARED_RUN = pytest.mark.xdist_group("indoor_sim_run")


@SHARED_RUN
def test_stages_lower_cost_and_removals_raise_it(sim_run):
    check_stages(sim_run, 3)


@SHARED_RUN
def test_tables_drop_removed_robots_within_staleness(sim_run):
    cfg = short_config()
    check_tables_drop(sim_run, cfg.mesh.staleness_s, cfg.mesh.frame_s(len(cfg.roster)))


@SHARED_RUN
def test_recording_reads_back_with_rerun(sim_run):
    assert ENTITIES <= recorded_entities(sim_run / "recording.rrd")


def test_same_seed_same_run(tmp_path):
    cfg = short_config(**{"run.duration_s": 15.0, "mesh.link.model": "gilbert_elliott"})
    a = Path(run_sim(cfg, runs_root=tmp_path / "a", quiet=True)["run_dir"])
    b = Path(run_sim(cfg, runs_root=tmp_path / "b", quiet=True)["run_dir"])
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()
    other = short_config(**{"run.duration_s": 15.0, "mesh.link.model": "gilbert_elliott", "run.seed": 2})
    c = Path(run_sim(other, runs_root=tmp_path / "c", quiet=True)["run_dir"])
    assert (a / "metrics.csv").read_text() != (c / "metrics.csv").read_text()


def test_partition_isolates_groups(tmp_path):
    """A partition at run time: robots on the other side age out of the table."""
    events = [{"t_s": 5.0, "action": "partition", "args": ["r1", "r2,r3"]}]
    cfg = short_config(**{"run.duration_s": 12.0, "events": events, "mesh.link.model": "perfect"})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    from camnet.runtime.runfolder import read_metrics

    rows = read_metrics(run_dir)
    late = 5.0 + cfg.mesh.staleness_s + 2 * cfg.mesh.frame_s(len(cfg.roster))
    assert any(src == "r1" and name == "age/r2" and t < 5.0 for t, src, name, _ in rows)
    assert not any(src == "r1" and name.startswith("age/") and t > late for t, src, name, _ in rows)
    assert any(src == "r2" and name == "age/r3" and t > late for t, src, name, _ in rows)


@pytest.mark.parametrize("selection", ["deterministic", "probabilistic", "flooding"])
def test_every_selection_policy_spreads_states_and_converges(tmp_path, selection):
    cfg = short_config(**{"run.duration_s": 15.0, "events": [], "mesh.selection": selection})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    from camnet.runtime.runfolder import read_metrics

    rows = read_metrics(run_dir)
    H = [v for _, src, name, v in rows if src == "world" and name == "H"]
    assert H[-1] < 0.8 * H[0]
    final_neighbours = {src: v for _, src, name, v in rows if name == "neighbours"}
    assert final_neighbours == {"r1": 2.0, "r2": 2.0, "r3": 2.0}


def test_heterogeneous_team_moves_only_what_it_controls(tmp_path):
    """§IV-C: a translate-only flyer keeps its yaw, a fixed-altitude one its
    z, a yaw-only mount its position; the team still lowers H (the masked
    controller is the gradient of H_het, (31))."""
    robots = [
        {"id": "r1", "start": [5.0, 5.0, 8.0, 0.4], "controls": ["x", "y", "z"]},
        {"id": "r2", "start": [12.0, 4.0, 20.0, 0.3], "controls": ["x", "y", "yaw"]},
        {"id": "r3", "start": [30.0, 20.0, 30.0, -0.3], "controls": ["yaw"]},
        {"id": "r4", "start": [8.0, 11.0, 8.0, 1.2]},
    ]
    cfg = load_config("configs/outdoor_coverage.toml", {"run.duration_s": 40.0, "events": [], "robots": robots,
                                                         "mesh.entry_airtime_s": 0.25 / 12})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    from camnet.runtime.runfolder import read_metrics

    rows = read_metrics(run_dir)

    def series(name):
        return [v for _, src, n, v in rows if src == "world" and n == name]

    np.testing.assert_allclose(series("yaw_rad/r1"), 0.4, atol=1e-12)
    np.testing.assert_allclose(series("z_m/r2"), 20.0, atol=1e-12)
    np.testing.assert_allclose(series("x_m/r3"), 30.0, atol=1e-12)
    np.testing.assert_allclose(series("z_m/r3"), 30.0, atol=1e-12)
    assert abs(series("yaw_rad/r3")[-1] + 0.3) > 0.05, "the yaw-only mount turns"
    assert abs(series("z_m/r1")[-1] - 8.0) > 1.0 and abs(series("x_m/r4")[-1] - 8.0) > 1.0
    H = series("H")
    assert H[-1] < 0.6 * H[0]


def test_tied_component_stays_on_its_curve(tmp_path):
    """(32): a camera on a sloped cable, z = 0.4 + 0.3 x, moves in x (and y)
    by the chained gradient; its true state never leaves the curve and the
    team still lowers H."""
    robots = [
        {"id": "r1", "start": [0.6, 0.4, 0.5]},
        {"id": "r2", "start": [1.2, 0.3, 0.5]},
        {"id": "r3", "start": [1.8, 0.5, 0.0], "controls": ["x", "y"],
         "ties": [{"component": "z", "follows": "x", "poly": [0.4, 0.3]}]},
    ]
    cfg = load_config("configs/indoor_coverage.toml", {"run.duration_s": 30.0, "events": [], "robots": robots})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    from camnet.runtime.runfolder import read_metrics

    rows = read_metrics(run_dir)

    def series(name):
        return np.array([v for _, src, n, v in rows if src == "world" and n == name])

    x, z = series("x_m/r3"), series("z_m/r3")
    np.testing.assert_allclose(z, 0.4 + 0.3 * x, atol=1e-9)  # the start is put on the curve too
    assert abs(x[-1] - x[0]) > 0.1, "the tied camera moves along its cable"
    H = series("H")
    assert H[-1] < 0.8 * H[0]


ADD_REMOVE = [
    {"t_s": 10.0, "action": "remove", "robot": "r3"},
    {"t_s": 15.0, "action": "add", "robot": "r4", "at": [3.0, 1.8, 0.6]},
    {"t_s": 25.0, "action": "remove", "robot": "r4"},
    {"t_s": 25.5, "action": "add", "robot": "r5", "at": [2.0, 1.0, 0.6]},  # its slot is still held back
    {"t_s": 35.0, "action": "remove", "robot": "r1"},
    {"t_s": 40.0, "action": "add", "robot": "r3", "at": [0.8, 1.8, 0.6]},  # an id that left comes back
    {"t_s": 50.0, "action": "add", "robot": "r6", "at": [1.0, 1.0, 0.6]},  # no slot left: refused
    {"t_s": 55.0, "action": "remove", "robot": "r2"},
    {"t_s": 60.0, "action": "add", "robot": "r2", "at": [1.5, 1.0, 0.8]},
]


def test_repeated_add_and_remove_never_stalls_the_mesh(tmp_path):
    """Item 5: robots leave and join (three slots for six ids); each newcomer
    takes a free slot and transmits once every frame from then on, every
    other robot comes to hold its state, nobody misses a slot, and the team
    re-covers: H falls in every stage, drops when a camera joins and rises
    when one leaves."""
    from camnet.runtime.runfolder import read_events, read_metrics

    cfg = load_config("configs/indoor_coverage.toml",
                      {"run.duration_s": 75.0, "events": ADD_REMOVE, "mesh.slots": 3})
    run_dir = Path(run_sim(cfg, runs_root=tmp_path, quiet=True)["run_dir"])
    world = {(e["action"], e["robot"]): e for e in read_events(run_dir) if e["source"] == "world"}
    assert world[("added", "r4")]["detail"].startswith("slot 2")
    assert ("waiting", "r5") in world
    assert world[("added", "r5")]["t_s"] == pytest.approx(25.0 + cfg.mesh.staleness_s, abs=cfg.world.dt_s)
    assert "no free TDMA slot" in world[("refused", "r6")]["detail"]

    rows = read_metrics(run_dir)
    frame_s = cfg.mesh.frame_s(cfg.n_slots)
    assert all(v == 0.0 for _, _, name, v in rows if name == "missed_slots")
    joins = [(e["robot"], e["t_s"]) for e in read_events(run_dir) if e["source"] == "world" and e["action"] == "added"]
    leaves = {e["robot"]: e["t_s"] for e in read_events(run_dir) if e["source"] == "world" and e["action"] == "left"}
    for rid, t_join in joins:
        t_leave = min([t for r, t in leaves.items() if r == rid and t > t_join] + [cfg.run.duration_s])
        sent = sorted(t for t, src, name, _ in rows if src == rid and name == "frames_sent" and t_join <= t < t_leave)
        assert sent[0] - t_join <= 2 * frame_s, f"{rid} took {sent[0] - t_join:.2f} s to transmit"
        assert max(np.diff(sent)) <= frame_s + 1e-6, f"{rid} went quiet for a frame or more"
        present = {r for r, t in joins if t <= t_join} | set(cfg.roster)
        present -= {r for r, t in leaves.items() if t <= t_join}
        for obs in present - {rid}:
            held = [t for t, src, name, _ in rows if src == obs and name == f"age/{rid}" and t_join <= t < t_leave]
            assert held and held[0] - t_join <= cfg.mesh.staleness_s, f"{obs} never held {rid}"

    stages = json.loads((run_dir / "summary.json").read_text())["stages"]
    assert [s["n_robots"] for s in stages] == [3, 2, 3, 3, 2, 3, 2, 3]
    for s in stages:
        assert s["H_end"] < s["H_start"], s
    for prev, nxt in zip(stages, stages[1:]):
        if nxt["n_robots"] > prev["n_robots"]:
            assert nxt["H_start"] < prev["H_end"], "a camera that joins lowers H"
        elif nxt["n_robots"] < prev["n_robots"]:
            assert nxt["H_start"] > prev["H_end"], "a camera that leaves raises H"
