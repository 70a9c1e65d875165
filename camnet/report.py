"""The end-of-run report, the same for `camnet up` and `camnet sim`: the
scenario's summary and plot, and where the recording and run folder are."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from camnet import registry
from camnet.runtime.config import Team


def report(cfg: Team, run_dir: Path) -> dict[str, Any]:
    """The end-of-run summary (printed, and written to summary.json), the
    plot and pointers, for either run mode."""
    scenario = registry.of(cfg)
    summary = scenario.summarize(cfg, run_dir)
    print(scenario.format_summary(summary))
    try:
        print(f"plot:      {scenario.plot(run_dir, cfg, summary)}")
    except (OSError, ValueError) as err:
        print(f"plot:      not drawn ({err})")
    rrd = run_dir / "recording.rrd"
    print(f"recording: {rrd}")
    print(f"  open it with:  .venv/bin/camnet view {run_dir.name}"
          + (f" --runs-dir {run_dir.parent}" if run_dir.parent != Path("runs") else "")
          + "   (native viewer with a display, else the web viewer on 127.0.0.1)")
    print(f"run folder: {run_dir}/  (config.toml, events.jsonl, metrics.csv, summary.json, logs/)")
    return summary
