"""Config validation: errors name the key and the file."""

import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from camnet.registry import load_config
from camnet.runtime.config import ConfigError

CONFIGS = sorted(Path("configs").glob("*.toml"))


def assert_holds_as_written(loaded, written, where: str) -> None:
    """Every key the file sets, down to the leaves, is what the loaded config
    holds under that name: tables as fields (or dict entries), arrays
    element by element (tuples and lists alike), numbers equal (an integer
    where a float goes is the same number), strings and booleans as they are."""
    if isinstance(written, dict):
        for key, value in written.items():
            held = loaded[key] if isinstance(loaded, dict) else getattr(loaded, key, KeyError)
            assert held is not KeyError, f"{where}.{key}: set in the file, not in the loaded config"
            assert_holds_as_written(held, value, f"{where}.{key}")
    elif isinstance(written, list):
        assert isinstance(loaded, (list, tuple)) and len(loaded) == len(written), \
            f"{where}: the file has {len(written)} entries, the config {loaded!r}"
        for k, (held, value) in enumerate(zip(loaded, written)):
            assert_holds_as_written(held, value, f"{where}[{k}]")
    elif isinstance(written, bool) or isinstance(written, str):
        assert type(loaded) is type(written) and loaded == written, f"{where}: file {written!r}, config {loaded!r}"
    else:
        assert isinstance(loaded, (int, float)) and not isinstance(loaded, bool) and loaded == written, \
            f"{where}: file {written!r}, config {loaded!r}"


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_load(path):
    """Each shipped config loads as its file says: the file parsed on its own
    (tomllib) and every key it sets compared with the loaded config; then
    what the processes read from it (the roster, each robot's start, Q and
    the optics, the mesh's slot table) against the file's values."""
    written = tomllib.loads(path.read_text())
    cfg = load_config(path)
    assert "team" not in written, "a [team] is spent into [[robots]] as it loads: compare its robots here"
    assert_holds_as_written(cfg, written, path.name)
    assert cfg.scenario == written.get("scenario", "coverage")
    assert cfg.roster == [r["id"] for r in written["robots"]]
    mesh = written.get("mesh", {})
    adds = sum(e["action"] == "add" for e in written.get("events", []))
    assert cfg.n_slots == mesh.get("slots", len(written["robots"]) + adds)
    if cfg.scenario == "coverage":
        for r in written["robots"]:
            assert cfg.start_state(cfg.robot(r["id"]))[:len(r["start"])] == r["start"], r["id"]
        env = cfg.environment()
        polygons = written["world"]["environment"]["polygons"]
        assert [p.tolist() for p in env.polygons] == [p["vertices"] for p in polygons]
        assert list(env.phi) == [p.get("phi", 1.0) for p in polygons]
        cam, optics = written["camera"], cfg.camera.optics()
        assert (optics.a, optics.b_m, optics.w_m2) == (cam["a"], cam["b_m"], cam["w_m2"])
        angles = [cam["half_angle_deg"]] if "half_angle_deg" in cam else cam["half_angles_deg"]
        held = [optics.half_angle_rad] if "half_angle_deg" in cam else list(optics.half_angles_rad)
        assert held == pytest.approx(np.radians(angles), rel=1e-15)
    else:
        for r in written["robots"]:
            start = cfg.params(r["id"]).robot_start if cfg.scenario == "tracking" else cfg.params(r["id"]).start
            assert list(start) == r["start"], r["id"]
        assert cfg.steps == round(written["run"]["duration_s"] / cfg.dt)


def test_misspelled_key_is_named(tmp_path):
    text = Path("configs/indoor_coverage.toml").read_text().replace("slot_len", "slot_length")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert str(bad) in str(err.value) and "mesh.slot_length: unknown key" in str(err.value)


def test_bad_values_are_named():
    with pytest.raises(ConfigError, match="mesh.link.loss"):
        load_config("configs/indoor_coverage.toml", {"mesh.link.loss": 1.5})
    with pytest.raises(ConfigError, match="unknown robot 'r9'"):
        load_config("configs/indoor_coverage.toml", {"events": [{"t_s": 1.0, "action": "remove", "robot": "r9"}]})
    with pytest.raises(ConfigError, match="no such config file"):
        load_config("configs/nope.toml")


def test_cli_names_a_bad_override(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "camnet", "sim", "configs/indoor_coverage.toml", "--set", "mesh.gama=3",
         "--runs-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert "configs/indoor_coverage.toml" in out.stderr and "mesh.gama: unknown key" in out.stderr
    assert not list(tmp_path.iterdir()), "a rejected config starts no run"


def test_add_events_ties_and_slots_are_checked():
    base = "configs/indoor_coverage.toml"
    ev = [{"t_s": 5.0, "action": "add", "robot": "r4", "at": [1.0, 1.0, 0.5]},
          {"t_s": 9.0, "action": "remove", "robot": "r4"}]
    cfg = load_config(base, {"events": ev})
    assert cfg.all_robot_ids == ["r1", "r2", "r3", "r4"] and cfg.n_slots == 4
    assert cfg.initial_slots() == ["r1", "r2", "r3", ""]
    with pytest.raises(ConfigError, match="needs at"):
        load_config(base, {"events": [{"t_s": 5.0, "action": "add", "robot": "r4"}]})
    with pytest.raises(ConfigError, match=r"start is \[x, y, z\]"):
        load_config(base, {"events": [{"t_s": 5.0, "action": "add", "robot": "r4", "at": [1.0, 1.0, 0.5, 0.1]}]})
    with pytest.raises(ConfigError, match="fewer than the 3 robots"):
        load_config(base, {"mesh.slots": 2})
    robots = [{"id": "r1", "start": [0.5, 0.5, 0.5], "ties": [{"component": "z", "follows": "x", "poly": [1.0]}]}]
    assert load_config(base, {"robots": robots, "events": []}).control_mask(
        load_config(base, {"robots": robots, "events": []}).robot("r1")) == [True, True, False]
    robots[0]["controls"] = ["x", "z"]
    with pytest.raises(ConfigError, match="needs x in controls and z not"):
        load_config(base, {"robots": robots, "events": []})
    robots[0]["controls"] = None
    robots[0]["ties"] = [{"component": "z", "follows": "z", "poly": [1.0]}]
    with pytest.raises(ConfigError, match="must follow a free component"):
        load_config(base, {"robots": robots, "events": []})


@pytest.mark.parametrize("args, message", [
    ([], "give --at x,y,z"),
    (["at=1,2"], "at: List should have at least 3 items"),
    (["at=1,x,2"], "is not a list of numbers"),
    (["at=1,2,nan"], "must be finite"),
    (["at=1,2,1", "controls=x,q"], "controls"),
    (["where=1,2,3"], "expected at=x,y,z"),
])
def test_add_requests_are_refused_with_a_reason(args, message):
    cfg = load_config("configs/indoor_coverage.toml")
    with pytest.raises(ValueError, match=message):
        cfg.added_robot("r9", args)
    assert cfg.added_robot("r9", ["at=1,2,1", "controls=x,y"]).controls == ["x", "y"]


@pytest.mark.parametrize(("action", "robot", "args", "why"), [
    ("kill", "", [], "kill needs a robot id"),
    ("remove", "", [], "remove needs a robot id"),
    ("cut", "r1", [], "cut takes the two ends of one link"),
    ("cut", "r1", ["r1"], "cut takes the two ends of one link"),
    ("restore", "r1", ["r2", "r3"], "restore takes the two ends of one link"),
    ("partition", "", ["r1"], "two or more groups"),
    ("partition", "", ["r1,r2", "r2"], "none in two"),
    ("partition", "", ["r1,", "r2"], "two or more groups"),
    ("heal", "r1", [], "heal takes no robots"),
])
def test_a_request_of_the_wrong_form_is_refused_with_its_form(action, robot, args, why):
    from camnet.runtime.config import check_request_form

    with pytest.raises(ValueError, match=why):
        check_request_form(action, robot, args)


@pytest.mark.parametrize(("action", "robot", "args"), [
    ("kill", "r1", []), ("cut", "r1", ["r2"]), ("partition", "", ["r1,r2", "r3"]), ("heal", "", []),
    ("partition", "r1", ["r2,r3"]),
])
def test_a_request_of_the_right_form_passes(action, robot, args):
    from camnet.runtime.config import check_request_form

    check_request_form(action, robot, args)


def test_the_world_refuses_a_request_naming_a_robot_it_does_not_have():
    cfg = load_config("configs/indoor_coverage.toml")
    cfg.check_request_robots("cut", "r1", ["r2"], ["r1", "r2", "r3"])
    with pytest.raises(ValueError, match=r"r9: not in the world \(robots now: r1, r2\)"):
        cfg.check_request_robots("partition", "", ["r1,r9", "r2"], ["r1", "r2"])
    with pytest.raises(ValueError, match="r3: not in the world"):
        cfg.check_request_robots("freeze", "r3", [], ["r1", "r2"])


def team_config(**team):
    from camnet.registry import parse_config

    data = tomllib.loads(Path("configs/indoor_coverage.toml").read_text())
    data.pop("events", None)
    data["team"] = team
    return data, parse_config


def test_a_generated_grid_line_and_random_team():
    """[team]: n robots in a grid (cell centres), on a line (both ends), or
    uniform in the box from a seed; ids continue after the listed robots."""
    data, parse = team_config(n=5, layout="grid", box=[0.5, 0.5, 3.5, 2.5], z=1.0)
    listed = len(data["robots"])
    cfg = parse(data)
    made = cfg.robots[listed:]
    assert [r.id for r in made] == [f"r{listed + k}" for k in range(1, 6)]
    cols, rows = 3, 2  # the most nearly square grid of at least 5 cells
    expected = [(0.5 + (k % cols + 0.5) * 3.0 / cols, 0.5 + (k // cols + 0.5) * 2.0 / rows, 1.0) for k in range(5)]
    assert np.array([r.start for r in made]) == pytest.approx(np.array(expected))
    assert cfg.n_slots >= listed + 5
    resolved = tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True))  # as the run folder has it
    again = parse(tomllib.loads(resolved))
    assert "[team]" not in resolved and [r.id for r in again.robots] == [r.id for r in cfg.robots]

    data, parse = team_config(n=4, layout="line", box=[0.5, 0.5, 3.5, 2.0], z=0.8, prefix="cam")
    data["robots"] = []
    line = parse(data).robots
    assert [r.id for r in line] == ["cam1", "cam2", "cam3", "cam4"]
    assert np.array([r.start[:2] for r in line]) == pytest.approx(np.array([[0.5, 0.5], [1.5, 1.0], [2.5, 1.5],
                                                                            [3.5, 2.0]]))

    data, parse = team_config(n=50, layout="random", box=[0.5, 0.5, 3.5, 2.5], z=1.0, seed=7)
    data["robots"] = []
    a, b = parse(data).robots, parse(dict(data)).robots
    assert [r.start for r in a] == [r.start for r in b], "the same seed, the same team"
    xy = np.array([r.start[:2] for r in a])
    assert (xy >= [0.5, 0.5]).all() and (xy <= [3.5, 2.5]).all() and xy.std(axis=0) == pytest.approx(
        [3.0 / 12 ** 0.5, 2.0 / 12 ** 0.5], rel=0.3)


def test_a_team_that_cannot_be_generated_is_refused_by_name():
    data, parse = team_config(n=3, box=[2.0, 0.5, 1.0, 2.5], z=1.0)
    with pytest.raises(ConfigError, match="team.box"):
        parse(data)
    data, parse = team_config(n=3, box=[0.5, 0.5, 3.0, 2.0], z=1.0)
    data["robots"] = data["robots"][:1] + [dict(data["robots"][1], id="r2")]  # r2 listed; generated r3.. r5
    data["robots"][1]["id"] = "r3"
    with pytest.raises(ConfigError, match="robot ids repeat"):
        parse(data)


@pytest.mark.parametrize(("key", "value", "named"), [
    ("run.time_scale", float("inf"), "run.time_scale: Input should be a finite number"),
    ("run.duration_s", float("inf"), "run.duration_s: Input should be a finite number"),
    ("run.duration_s", 1e9, "run.duration_s: Input should be less than or equal to"),
    ("mesh.link.latency_s", float("inf"), "mesh.link.latency_s: Input should be a finite number"),
    ("mesh.staleness_s", float("inf"), "mesh.staleness_s: Input should be a finite number"),
    ("mesh.entry_airtime_s", 1e-9, "mesh.entry_airtime_s: Input should be greater than or equal to 0.001"),
    ("events", [{"t_s": float("inf"), "action": "remove", "robot": "r3"}], "events.0.t_s"),
    ("robots", [{"id": "r1", "start": [float("nan"), 0.4, 0.5]}], "robots.0.start.0"),
    ("robots", [{"id": "r1", "start": [0.6, 0.4, 1e9]}], "start z = 1e+09 m is above controller.z_max_m = 3 m"),
    ("robots", [{"id": "r1", "start": [1e7, 0.4, 1.0]}], "is far outside the environment"),
    ("controller.grid_m", 1e-5, "controller.grid_m = 1e-05 m puts 8.1e+10 points"),
    ("world.metrics_grid_m", 1e-5, "world.metrics_grid_m"),
    ("controller.z_max_m", 0.35, "robot r1: start z = 0.5 m is above controller.z_max_m"),
    ("world.environment.polygons", [{"vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}],
     "world.environment: environment polygon 0 is not a valid simple polygon"),
])
def test_unbounded_and_non_finite_values_are_refused_by_name(key, value, named):
    """Issue 21, finding 3: each of these was accepted (and crashed or hung a run)."""
    with pytest.raises(ConfigError) as err:
        load_config("configs/indoor_coverage.toml", {"events": [], key: value})
    assert "configs/indoor_coverage.toml" in str(err.value) and named in str(err.value), str(err.value)


def test_an_add_far_above_the_flight_band_is_refused():
    """Issue 21, finding 3: `inject RUN add r4 --at=1,1,1e9` was accepted, and r4's agent died allocating 1.6 TiB."""
    cfg = load_config("configs/indoor_coverage.toml")
    with pytest.raises(ValueError, match="start z = 1e\\+09 m is above controller.z_max_m"):
        cfg.added_robot("r4", ["at=1,1,1e9"])
    with pytest.raises(ValueError, match="must be finite"):
        cfg.added_robot("r4", ["at=1,nan,1"])


def test_a_resolved_config_with_no_radio_range_reads_back():
    """range_m left out is no range limit; the run folder's config.toml
    (written, then read by every process) holds no inf."""
    cfg = load_config("configs/indoor_coverage.toml")
    assert cfg.mesh.link.range_m is None and cfg.mesh.link.params().range_m == float("inf")
    text = tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True))
    assert "inf" not in text and load_config("configs/indoor_coverage.toml", tomllib.loads(text)) is not None
