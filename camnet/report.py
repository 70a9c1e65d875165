"""The end-of-run report, the same for `camnet up` and `camnet sim`: stage
summary, plot, and where the recording and run folder are."""

from __future__ import annotations

from pathlib import Path

from camnet.config import Config
from camnet.runfolder import format_summary, stage_summary
from camnet.stereo_config import StereoConfig
from camnet.tracking_config import TrackingConfig


def summary_of(cfg: TrackingConfig | StereoConfig, run_dir: Path) -> dict:  # type: ignore[type-arg]
    """A stepped scenario's summary (also written to summary.json)."""
    if isinstance(cfg, TrackingConfig):
        from camnet.tracking_report import tracking_summary

        return tracking_summary(run_dir, cfg)
    from camnet.stereo_report import stereo_summary

    return stereo_summary(run_dir, cfg)


def report(cfg: Config | TrackingConfig | StereoConfig, run_dir: Path) -> dict:  # type: ignore[type-arg]
    """The end-of-run summary, plot and pointers, for either run mode."""
    if isinstance(cfg, TrackingConfig):
        from camnet.tracking_report import format_tracking_summary, plot_tracking

        summary = summary_of(cfg, run_dir)
        print(format_tracking_summary(summary))
        draw = plot_tracking
    elif isinstance(cfg, StereoConfig):
        from camnet.stereo_report import format_stereo_summary, plot_stereo

        summary = summary_of(cfg, run_dir)
        print(format_stereo_summary(summary))
        draw = plot_stereo  # type: ignore[assignment]
    else:
        from camnet.plots import plot_coverage

        summary = stage_summary(run_dir)
        print(format_summary(summary))
        draw = plot_coverage  # type: ignore[assignment]
    try:
        plot = draw(run_dir, cfg, summary)  # type: ignore[arg-type]
        print(f"plot:      {plot}")
    except (OSError, ValueError) as err:
        print(f"plot:      not drawn ({err})")
    rrd = run_dir / "recording.rrd"
    print(f"recording: {rrd}")
    print(f"  open it with:  .venv/bin/camnet view {run_dir.name}"
          + (f" --runs-dir {run_dir.parent}" if run_dir.parent != Path("runs") else "")
          + "   (native viewer with a display, else the web viewer on 127.0.0.1)")
    print(f"run folder: {run_dir}/  (config.toml, events.jsonl, metrics.csv, summary.json, logs/)")
    return summary
