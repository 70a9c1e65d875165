"""The end-of-run report, the same for `camnet up` and `camnet sim`: the
scenario's summary and plot, and where the recording and run folder are."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from camnet import registry
from camnet.runtime.config import Team
from camnet.runtime.runfolder import write_summary


def report(cfg: Team, run_dir: Path, ended: dict[str, Any] | None = None) -> dict[str, Any]:
    """The end-of-run summary (printed, and written to summary.json with how
    the run `ended`, where the launcher says), the plot and pointers, for
    either run mode; only what was written is pointed at."""
    scenario = registry.of(cfg)
    summary = scenario.summarize(cfg, run_dir)
    if ended:
        summary["ended"] = ended
        write_summary(run_dir, summary)
    print(scenario.format_summary(summary))
    if ended and ended.get("status") != "completed":
        print(f"ended:     {ended['status']} at t = {float(ended.get('t_s', 0.0)):.1f} of {cfg.run.duration_s:.0f} s "
              f"({ended['detail']}): the figures above cover only that part of the run")
    try:
        print(f"plot:      {scenario.plot(run_dir, cfg, summary)}")
    except (OSError, ValueError) as err:
        print(f"plot:      not drawn ({err})")
    rrd = run_dir / "recording.rrd"
    if rrd.exists() and rrd.stat().st_size > 0:
        print(f"recording: {rrd}")
        print(f"  open it with:  .venv/bin/camnet view {run_dir.name}"
              + (f" --runs-dir {run_dir.parent}" if run_dir.parent != Path("runs") else "")
              + "   (native viewer with a display, else the web viewer on 127.0.0.1)")
    else:
        print("recording: none (the run stopped before its monitor recorded anything)")
    print_folder(run_dir)
    return summary


def print_folder(run_dir: Path) -> None:
    """The run folder, and what is in it (only what was written)."""
    written = [n for n in ("config.toml", "events.jsonl", "metrics.csv", "summary.json", "logs/")
               if (run_dir / n).exists()]
    print(f"run folder: {run_dir}/  ({', '.join(written)})")


def part_report(run_dir: Path, run_id: str, part: str, ended: dict[str, Any]) -> dict[str, Any]:
    """The end of a host's part of a run across hosts that has no monitor
    here (`camnet up --only`): each agent's own account from the last line
    its log says it exited with, and where the run's figures are (the
    monitor's host). Written to summary.json as well."""
    agents = {}
    for log in sorted((run_dir / "logs").glob("agent-*.log")):
        lines = [line for line in log.read_text(errors="replace").splitlines() if "exiting (" in line]
        agents[log.stem.removeprefix("agent-")] = lines[-1].split("] ", 1)[-1] if lines else "no exit line in its log"
    summary = {"run_id": run_id, "part": part, "agents": agents, "ended": ended}
    write_summary(run_dir, summary)
    print(f"this host's part of run {run_id or '(none found)'}: {part}")
    for robot, line in agents.items():
        print(f"  {robot}: {line}")
    if ended.get("status") != "completed":
        print(f"ended:     {ended['status']} at t = {float(ended.get('t_s', 0.0)):.1f} s ({ended['detail']})")
    print("the run's figures, recording and metrics: in the run folder on the monitor's host")
    print_folder(run_dir)
    return summary
