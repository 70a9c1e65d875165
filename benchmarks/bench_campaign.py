"""The long fault campaign (issue 21): `camnet campaign` with 100 faults on
the indoor team, a benchmark rather than a test (about 20 minutes here).

    python benchmarks/bench_campaign.py [--faults 100] [--seed 1] [--config configs/indoor_coverage.toml]

Writes benchmarks/results/campaign.json (the campaign's report.json with the
wall time), copies its figure to docs/experiments/campaign.png and prints
the markdown summary that docs/performance.md quotes: per fault kind, how
many were drawn and how many had a problem; the collateral deaths, the
spoofs that took effect, the run's end and H against a fault-free run.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def summary(report: dict, wall_s: float) -> str:
    faults = report["faults"]
    drawn = Counter(f["kind"] for f in faults)
    bad = Counter(f["kind"] for f in faults if f["problems"])
    lines = [f"Fault campaign: {len(faults)} faults, seed {report['seed']}, on {report['config']} (secured run), "
             f"{wall_s / 60:.0f} min wall:", "",
             "| fault | drawn | with a problem |", "|---|---|---|"]
    lines += [f"| {kind} | {n} | {bad[kind]} |" for kind, n in sorted(drawn.items())]
    ratio = report["H_end"] / report["H_fault_free"] - 1
    lines += ["", f"Collateral deaths {report['collateral']}, spoofs taking effect {report['spoofs_taking_effect']}, "
                  f"end problems {len(report['end_problems'])}"
                  + (f" ({'; '.join(report['end_problems'])})" if report["end_problems"] else "")
                  + f"; H at the end {report['H_end']:.4e} against {report['H_fault_free']:.4e} for a fault-free run "
                  f"of the team left ({ratio:+.2%}); survivors {', '.join(report['survivors'])}."]
    problems = [f for f in faults if f["problems"]]
    if problems:
        lines += ["", "Faults with a problem:", ""]
        lines += [f"- t = {f['t_wall_s']} s, {f['kind']} {f['target']}: {'; '.join(f['problems'])}" for f in problems]
    return "\n".join(lines) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--faults", type=int, default=100)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--config", default="configs/indoor_coverage.toml")
    a = p.parse_args()
    runs = Path(tempfile.mkdtemp(prefix="camnet-campaign-"))
    start = time.monotonic()
    rc = subprocess.run([sys.executable, "-m", "camnet", "campaign", a.config, "--faults", str(a.faults),
                         "--seed", str(a.seed), "--runs-dir", str(runs)], cwd=ROOT).returncode
    wall_s = time.monotonic() - start
    (folder,) = runs.iterdir()
    report = json.loads((folder / "report.json").read_text())
    report["wall_s"] = round(wall_s, 1)
    out = ROOT / "benchmarks" / "results" / "campaign.json"
    out.write_text(json.dumps(report, indent=2) + "\n")
    if (folder / "campaign.png").exists():
        shutil.copy(folder / "campaign.png", ROOT / "docs" / "experiments" / "campaign.png")
    print("\n" + summary(report, wall_s))
    print(f"results: {out}; the campaign's folder: {folder}/ (exit code {rc})")
    return rc


if __name__ == "__main__":
    sys.exit(main())
