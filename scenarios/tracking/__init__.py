"""The tracking scenario (Wei et al., optimized visibility): unicycle
robots with a sector field of view track a moving target among known
landmarks, each with a joint EKF of itself and the target, steering to
maximize the probability of detecting it at the next step (Alg. 1), the
trackers sharing their estimates over the mesh (camnet's extension).
Stepped mode: each step the world moves everything by the controls the
robots sent, then sends each its readings; a robot answers with its next
control.

Its parts, each in this package:
  config.py       `TrackingConfig`: [tracking] (§V's parameters), [[robots]] with a start pose and a method
  world.py        `Referee`, its world side: truth, sensing and scores
  robot.py        `TrackerAgent`, a robot's side: the EKF, the controller and a mesh node
  messages.py     the `track_sense` (readings) and `drive` (control, estimate) message kinds
  recorder.py     the target, the trackers' sectors and 2-sigma estimates, beta, errors, P_d in Rerun
  report.py       beta, first loss and RMSE per tracker (summary.json), tracking.png
  experiments.py  §V's sweeps (visibility-*) and visibility-team
  readings.py     visibility-readings: §V's claims under each reading of what the paper leaves unprinted
  single.py       one tracker in process, without mesh or messages, for the sweeps
The paper's mathematics it runs: agents/tracking/ (models, EKF, P_d and its
gradient, Alg. 1, the potential baseline, fusion) and world_sim/tracking.py
(the truth and sensing of §II and §V).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from camnet.runtime.scenario import Experiment, Scenario


class Tracking(Scenario):
    name = "tracking"
    mode = "stepped"
    SENSE = "track_sense"
    REPLY = "drive"

    def config_model(self) -> Any:
        from camnet.scenarios.tracking.config import TrackingConfig

        return TrackingConfig

    def codec(self) -> Any:
        from camnet.scenarios.tracking.messages import CODEC

        return CODEC

    def world(self, cfg: Any, *, vehicle_urls: Mapping[str, str] | None = None, live: bool = False) -> Any:
        from camnet.scenarios.tracking.world import Referee

        return Referee(cfg)

    def robot(self, cfg: Any, robot_id: str, *, controls: str = "", joined: int = 0) -> Any:
        from camnet.scenarios.tracking.robot import TrackerAgent

        return TrackerAgent.create(robot_id, cfg)

    def recorder(self, cfg: Any, run_dir: Path, rec: Any) -> Any:
        from camnet.scenarios.tracking.recorder import TrackingRecorder

        return TrackingRecorder(cfg, run_dir, rec)

    def summarize(self, cfg: Any, run_dir: Path) -> dict[str, Any]:
        from camnet.scenarios.tracking.report import tracking_summary

        return tracking_summary(run_dir, cfg)

    def format_summary(self, summary: dict[str, Any]) -> str:
        from camnet.scenarios.tracking.report import format_tracking_summary

        return format_tracking_summary(summary)

    def plot(self, run_dir: Path, cfg: Any, summary: dict[str, Any]) -> Path:
        from camnet.scenarios.tracking.report import plot_tracking

        return plot_tracking(run_dir, cfg, summary)

    def headline(self, summary: Mapping[str, Any]) -> str:
        beta = summary.get("team_beta_pct")
        return "" if beta is None else f"team beta {beta:.1f} %, {summary.get('late_controls', 0)} late controls"

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float]:
        """The team's beta (the share of steps some tracker measured the target) and the late controls."""
        if summary.get("team_beta_pct") is None:
            return {}
        return {"team_beta_pct": float(summary["team_beta_pct"]),
                "late_controls": float(summary.get("late_controls", 0))}

    def progress(self, metrics: Mapping[str, Any]) -> str:
        beta, n = metrics.get("team_beta_pct"), metrics.get("n_robots")
        return f"trackers {n:.0f}   team beta = {beta:.1f} %" if isinstance(beta, float) and isinstance(n, float) \
            else ""

    def experiments(self) -> dict[str, Experiment]:
        from camnet.scenarios.tracking import readings
        from camnet.scenarios.tracking.experiments import EXPERIMENTS

        return {**EXPERIMENTS, readings.NAME: readings.EXPERIMENT}


SCENARIO = Tracking()
