"""The coverage scenario (Schwager et al., *Eyes in the sky*): hovering or
fixed cameras spread out to cover an environment Q, each moving down the
gradient of the coverage cost H (Algorithm 1) from its own pose and the
states its mesh table holds (Algorithm 2). Clock mode: the world ticks, each
robot sends a waypoint at its controller's rate.

Its parts, each in this package:
  config.py       `CoverageConfig`: [world] Q and phi, [camera], [controller], [vehicle], [[robots]]
  world.py        `World`, the truth (integrator or MAVLink vehicles), and `CoverageWorld`, its world side
  robot.py        `CoverageAgent`, a robot's side: its mesh node and Algorithm 1
  messages.py     the `sense` (own pose) and `cmd` (waypoint) message kinds
  recorder.py     Q, the cameras' footprints and cones, H, local costs and gradients in Rerun
  report.py       H by stage (summary.json), coverage.png
  experiments.py  §V's and §VII's experiments (coverage-*)
The paper's mathematics it runs: agents/coverage/ (H and its gradients,
Theorems 1, 3 and 4, the control step, Q and phi).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from camnet.runtime.scenario import Endpoint, Experiment, Scenario


class Coverage(Scenario):
    name = "coverage"
    mode = "clock"
    SENSE = "sense"
    REPLY = "cmd"

    def config_model(self) -> Any:
        from camnet.scenarios.coverage.config import CoverageConfig

        return CoverageConfig

    def codec(self) -> Any:
        from camnet.scenarios.coverage.messages import CODEC

        return CODEC

    def world(self, cfg: Any, *, vehicle_urls: Mapping[str, str] | None = None, live: bool = False) -> Any:
        from camnet.scenarios.coverage.world import CoverageWorld, linked_vehicle_factory

        return CoverageWorld(cfg, vehicle_factory=linked_vehicle_factory(cfg, vehicle_urls or {}) if live else None,
                             metrics_thread=live)

    def robot(self, cfg: Any, robot_id: str, *, controls: str = "", joined: int = 0) -> Any:
        from camnet.scenarios.coverage.robot import CoverageAgent

        return CoverageAgent.create(cfg.joined_robot(robot_id, controls, joined), cfg, cfg.environment())

    def recorder(self, cfg: Any, run_dir: Path, rec: Any) -> Any:
        from camnet.scenarios.coverage.recorder import CoverageRecorder

        return CoverageRecorder(cfg, run_dir, rec)

    def summarize(self, cfg: Any, run_dir: Path) -> dict[str, Any]:
        from camnet.scenarios.coverage.report import stage_summary

        return stage_summary(run_dir)

    def format_summary(self, summary: dict[str, Any]) -> str:
        from camnet.scenarios.coverage.report import format_summary

        return format_summary(summary)

    def plot(self, run_dir: Path, cfg: Any, summary: dict[str, Any]) -> Path:
        from camnet.scenarios.coverage.report import plot_coverage

        return plot_coverage(run_dir, cfg, summary)

    def headline(self, summary: Mapping[str, Any]) -> str:
        stages = summary.get("stages") or []
        if not stages:
            return ""
        last, n = stages[-1], len(stages)
        return f"H_end {last['H_end']:.4e}, {last['n_robots']} robots in the last of {n} stage" + ("s" if n > 1 else "")

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float]:
        """H at the end of the run, and each stage's H end/start (below 1: it converged in that stage)."""
        stages = summary.get("stages") or []
        out = {f"stage{s['stage']}_end/start": float(s["H_end_over_start"]) for s in stages}
        return {"H_end": float(stages[-1]["H_end"]), **out} if stages else {}

    def progress(self, metrics: Mapping[str, Any]) -> str:
        H, n = metrics.get("H"), metrics.get("n_robots")
        return f"robots {n:.0f}   H = {H:.4e}" if isinstance(H, float) and isinstance(n, float) else ""

    def endpoints(self, cfg: Any) -> list[Endpoint]:
        """A SITL endpoint per robot whose vehicle is `sitl`: system id = its
        slot + 1, its speed limits those of [vehicle] (WPNAV_SPEED, _UP, _DN)."""
        speed = 100.0 * cfg.vehicle.max_speed_mps  # [cm/s]
        params = {"WPNAV_SPEED": speed, "WPNAV_SPEED_UP": speed, "WPNAV_SPEED_DN": speed}
        return [Endpoint(r.id, k + 1, params) for k, r in enumerate(cfg.robots) if r.vehicle.kind == "sitl"]

    def experiments(self) -> dict[str, Experiment]:
        from camnet.scenarios.coverage.experiments import EXPERIMENTS

        return EXPERIMENTS


SCENARIO = Coverage()
