"""The scenario registry: `scenario = "..."` in a config file -> the
scenario package that implements it (`camnet.runtime.scenario.Scenario`).

This is the one place that names the scenarios. A new scenario is a new
package under scenarios/ and one line here.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from camnet.runtime.config import ConfigError, Team, parse, read_toml
from camnet.runtime.scenario import Experiment, Scenario

SCENARIOS = {
    "coverage": "camnet.scenarios.coverage",
    "tracking": "camnet.scenarios.tracking",
    "stereo": "camnet.scenarios.stereo",
}
DEFAULT = "coverage"  # a config file that names no scenario


def get(name: str) -> Scenario:
    """The scenario called `name`; ValueError names the known ones."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: one of {', '.join(map(repr, SCENARIOS))}")
    scenario: Scenario = importlib.import_module(SCENARIOS[name]).SCENARIO
    return scenario


def of(cfg: Team) -> Scenario:
    """The scenario a loaded config belongs to."""
    return get(cfg.scenario)


def parse_config(data: dict[str, Any], source: str = "<config>") -> Any:
    """Raw config data as its scenario's model; ConfigError names file and key."""
    name = data.get("scenario", DEFAULT)
    if name not in SCENARIOS:
        known = ", ".join(map(repr, SCENARIOS))
        raise ConfigError(f"{source}: invalid config\n  scenario: expected one of {known}, got {name!r}")
    return parse(get(name).config_model(), data, source)


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> Any:
    """Read a TOML scenario file, apply dotted-key overrides, validate."""
    return parse_config(read_toml(path, overrides), str(path))


def experiments() -> dict[str, tuple[Scenario, Experiment]]:
    """Every scenario's experiments by name, with the scenario each belongs to."""
    out: dict[str, tuple[Scenario, Experiment]] = {}
    for name in SCENARIOS:
        scenario = get(name)
        out.update({e.name: (scenario, e) for e in scenario.experiments().values()})
    return out
