"""Issue 21, deliverable 3: the config loader driven with generated values,
finite or not, tiny or huge, for the keys that size what a run allocates
and how often its processes wake: each is either refused with a
ConfigError that names the key, or the run completes (a short camnet sim
of it, which must end with H samples in its summary)."""

from __future__ import annotations

import math
from datetime import timedelta

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from camnet.registry import load_config
from camnet.runtime.config import ConfigError
from camnet.sim import run_sim

CONFIG = "configs/indoor_coverage.toml"
KEYS = ["run.time_scale", "run.duration_s", "world.pose_rate_hz", "world.metrics_rate_hz", "controller.rate_hz",
        "mesh.entry_airtime_s", "mesh.staleness_s", "mesh.link.latency_s", "mesh.link.jitter_s", "mesh.link.loss",
        "controller.grid_m", "controller.boundary_spacing_m", "world.metrics_grid_m", "world.dt_s",
        "controller.z_max_m", "controller.max_step_m", "zenoh.lease_ms"]
START = "robots"  # a start position, generated too

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e-12, 1e-6, 1e-3, 0.05, 1.0, 1e3, 1e9, 1e300]),
    st.integers(min_value=-10, max_value=10**12),
)


# a generated config the loader takes must also run: a second of world time within 60 s (a 1e-6 s tick, which
# the loader took, made it a 12-day sim)
@settings(max_examples=40, deadline=timedelta(seconds=60), suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from([*KEYS, START]), value=numbers, z=numbers)
def test_a_generated_value_is_refused_by_name_or_the_run_completes(tmp_path, key, value, z):
    overrides = {"events": []}
    if key == START:
        overrides["robots"] = [{"id": "r1", "start": [0.6, 0.4, z]}, {"id": "r2", "start": [value, 0.3, 0.5]}]
    else:
        overrides[key] = value
    try:
        cfg = load_config(CONFIG, overrides)
    except ConfigError as err:
        named = "robots" if key == START else key
        assert CONFIG in str(err) and (named in str(err) or "(top level)" in str(err)), str(err)
        return
    for v in ([z, value] if key == START else [value]):
        assert math.isfinite(v), f"{key} = {v} accepted"
    short = load_config(CONFIG, {**overrides, "run.duration_s": min(cfg.run.duration_s, 1.0)})
    summary = run_sim(short, runs_root=tmp_path, quiet=True)
    assert summary["stages"] and all(math.isfinite(s["H_end"]) for s in summary["stages"]), summary


@pytest.mark.parametrize("spacing", [0.0011, 0.0025])
def test_the_finest_grid_the_loader_takes_still_runs(tmp_path, spacing):
    """At the limit (4e6 points on Q's box) the world's H grid is allocated and used."""
    try:
        cfg = load_config(CONFIG, {"events": [], "world.metrics_grid_m": spacing, "run.duration_s": 0.5})
    except ConfigError as err:
        assert "world.metrics_grid_m" in str(err)
        return
    assert run_sim(cfg, runs_root=tmp_path, quiet=True)["stages"]
