"""The stereo scenario (Freundlich et al., next-best-view under pixel
quantization noise): stereo cameras localize targets with one Kalman filter
each and choose the pose of their next image by Algorithm 1 (the supremum
or centroid objective, an SE(3) flow with barriers that keep every target
in view), sharing their estimates over the mesh (camnet's extension).
Stepped mode: each image the world moves every camera toward the pose it
asked for, then sends it the quantized pixels of the targets in view; a
camera answers with the pose of its next image.

Its parts, each in this package:
  config.py       `StereoConfig`: [stereo] (§V's parameters, the method, the targets), [[robots]]
  world.py        `StereoReferee`, its world side: targets, images, scores
  robot.py        `StereoCamera`, a robot's side: the filters, Algorithm 1 and a mesh node
  messages.py     the `stereo_sense` (pose, pixels) and `stereo_drive` (next pose, estimates) kinds
  recorder.py     targets, the cameras' views and 2-sigma ellipsoids, errors, traces, NEES in Rerun
  report.py       error, trace and NEES per camera (summary.json), stereo.png
  experiments.py  §V's and §VI's experiments (nbv-*) and nbv-team
  readings.py     nbv-readings: §V-C's claims under each reading of what the paper leaves unprinted
  single.py       one camera in process, without mesh or messages, for the experiments
The paper's mathematics it runs: agents/stereo/ (the rig, the KF, the NBV
potential and its gradient, the SE(3) flow, the learned noise model, team
fusion) and world_sim/stereo.py (targets and quantized sensing).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from camnet.runtime.scenario import Experiment, Scenario


class Stereo(Scenario):
    name = "stereo"
    mode = "stepped"
    SENSE = "stereo_sense"
    REPLY = "stereo_drive"

    def config_model(self) -> Any:
        from camnet.scenarios.stereo.config import StereoConfig

        return StereoConfig

    def codec(self) -> Any:
        from camnet.scenarios.stereo.messages import CODEC

        return CODEC

    def world(self, cfg: Any, *, vehicle_urls: Mapping[str, str] | None = None, live: bool = False) -> Any:
        from camnet.scenarios.stereo.world import StereoReferee

        return StereoReferee(cfg)

    def robot(self, cfg: Any, robot_id: str, *, controls: str = "", joined: int = 0) -> Any:
        from camnet.scenarios.stereo.robot import StereoCamera

        return StereoCamera.create(robot_id, cfg)

    def recorder(self, cfg: Any, run_dir: Path, rec: Any) -> Any:
        from camnet.scenarios.stereo.recorder import StereoRecorder

        return StereoRecorder(cfg, run_dir, rec)

    def summarize(self, cfg: Any, run_dir: Path) -> dict[str, Any]:
        from camnet.scenarios.stereo.report import stereo_summary

        return stereo_summary(run_dir, cfg)

    def format_summary(self, summary: dict[str, Any]) -> str:
        from camnet.scenarios.stereo.report import format_stereo_summary

        return format_stereo_summary(summary)

    def plot(self, run_dir: Path, cfg: Any, summary: dict[str, Any]) -> Path:
        from camnet.scenarios.stereo.report import plot_stereo

        return plot_stereo(run_dir, cfg, summary)

    def headline(self, summary: Mapping[str, Any]) -> str:
        errors = [r["final_team_error"] for r in (summary.get("robots") or {}).values() if "final_team_error" in r]
        return "" if not errors else f"team error {min(errors):.4f}-{max(errors):.4f} b over {len(errors)} cameras"

    def figures(self, summary: Mapping[str, Any]) -> dict[str, float]:
        """The cameras' final team localisation error, the worst and the mean (in the run's length unit, the
        baseline b unless the config sets another baseline: summary["length_unit"])."""
        errors = [float(r["final_team_error"]) for r in (summary.get("robots") or {}).values()
                  if "final_team_error" in r]
        return {"team_error_max": max(errors), "team_error_mean": sum(errors) / len(errors)} if errors else {}

    def progress(self, metrics: Mapping[str, Any]) -> str:
        n = metrics.get("n_robots")
        return f"cameras {n:.0f}" if isinstance(n, float) else ""

    def experiments(self) -> dict[str, Experiment]:
        from camnet.scenarios.stereo import readings
        from camnet.scenarios.stereo.experiments import EXPERIMENTS

        return {**EXPERIMENTS, readings.NAME: readings.EXPERIMENT}


SCENARIO = Stereo()
