"""`camnet runs`: the recent runs under a runs folder, newest first: id,
scenario, mode, status and the result in a few words.

Status: how a `camnet up` ended, as its launcher wrote it (`completed`,
`interrupted`, `crashed`, `failed`), `done` (a `camnet sim` with its
summary), `running` (a `camnet up` whose launcher is alive), `stopped` (a
`camnet up` that ended without a summary: its launcher killed, or its
machine lost), `incomplete` (a `camnet sim` without one).
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

from camnet import registry
from camnet.runtime.runfolder import run_dirs


def _alive(pid: Any) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def describe(run_dir: Path) -> dict[str, str]:
    """One run's row; a file that cannot be read leaves its cell as `?`."""
    row = {"id": run_dir.name, "scenario": "?", "mode": "?", "status": "?", "result": ""}
    try:
        info = json.loads((run_dir / "run.json").read_text())
        row["mode"] = str(info.get("mode", "?"))
    except (OSError, ValueError):
        info = {}
    try:
        row["scenario"] = str(tomllib.loads((run_dir / "config.toml").read_text()).get("scenario", "?"))
    except (OSError, ValueError):  # unreadable, not UTF-8, not TOML
        pass
    summary_path = run_dir / "summary.json"
    if summary_path.exists():
        row["status"] = "done"
        try:
            summary = json.loads(summary_path.read_text())
            ended = summary.get("ended") or {}
            row["status"] = str(ended.get("status", "done"))
            row["result"] = registry.get(row["scenario"]).headline(summary)
        except (OSError, ValueError, KeyError, TypeError):
            row["result"] = "(summary unreadable)"
    elif row["mode"] == "up":
        row["status"] = "running" if _alive(info.get("launcher_pid")) else "stopped"
    elif row["mode"] == "sim":
        row["status"] = "incomplete"
    return row


def listing(root: Path, limit: int = 10) -> str:
    dirs = run_dirs(root)
    if not dirs:
        return f"no runs under {root}/ yet (camnet up CONFIG or camnet sim CONFIG makes one)"
    rows = [describe(d) for d in dirs[:limit]]
    widths = {k: max(len(k), *(len(r[k]) for r in rows)) for k in ("id", "scenario", "mode", "status")}
    lines = ["  ".join(k.ljust(widths[k]) for k in widths) + "  result"]
    lines += ["  ".join(r[k].ljust(widths[k]) for k in widths) + "  " + r["result"] for r in rows]
    more = len(dirs) - limit
    if more > 0:
        lines.append(f"... and {more} older (--limit N)")
    return "\n".join(lines)
