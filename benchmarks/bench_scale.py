"""How many robot processes this machine holds in real time (issue 16).

    python benchmarks/bench_scale.py [--ns 10,25,50,100] [--rates 4,1] [--queue-ahead 0,0.2]
                                     [--seconds 20] [--out benchmarks/results]

For each team size n, TDMA frame rate and mesh.queue_ahead_s, one `camnet up`
of the indoor coverage scenario generated for n robots (a room scaled to hold
them, time scale 1, 1 Hz waypoints, slot length gamma = 2, the air time per
estimate chosen for the frame rate: at 4 Hz and n = 100 a slot is 2.5 ms),
with robot r1 removed at half time, so the run has two stages whose H must
both fall. Measured while the clock runs (its first 3 s left out): the TDMA
slots missed (an agent that woke after its slot ended), the world's clock
against the wall and its ticks late, the age of a frame when its receiver
takes it in (p50 and p99 over every agent), the CPU of each role, the
proportional set size (PSS: shared pages divided among the processes that
share them) of every process of the run summed, the router's CPU, and the
start-up (from `camnet up` to the world's clock running). A run whose agents
cannot start is reported as such, not left out.

Results go to <out>/scale.json (with the machine and the commit) and a plot,
<out>/scale.png (missed slots and memory against n); the table is printed as
markdown for the README.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from camnet.runtime.runfolder import read_events, read_metrics  # noqa: E402

STEADY_AFTER_S = 3.0  # [s wall] after the clock starts, before the CPU is measured


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def write_config(path: Path, n: int, *, duration_s: float, frame_hz: float, queue_ahead_s: float) -> None:
    """The indoor scenario with n robots on a grid over a room scaled to hold
    them, time scale 1, frames at `frame_hz` (n slots of gamma = 2 estimates),
    r1 removed at half time."""
    base = (ROOT / "configs" / "indoor_coverage.toml").read_text()
    head = base.split("[[robots]]")[0]
    head = head.split("[[events]]")[0]
    scale = max(1.0, math.sqrt(n / 3))
    verts = [[0.0, 0.0], [3.0 * scale, 0.0], [3.7 * scale, 2.2 * scale], [0.7 * scale, 2.2 * scale]]
    head = head.replace("vertices = [[0.0, 0.0], [3.0, 0.0], [3.7, 2.2], [0.7, 2.2]]", f"vertices = {verts}")
    head = re.sub(r"(?m)^duration_s = [0-9.]+", f"duration_s = {duration_s}", head)
    head = re.sub(r"(?m)^time_scale = [0-9.]+", "time_scale = 1.0", head)
    head = re.sub(r"(?m)^slot_len = [0-9]+", "slot_len = 2", head)
    head = re.sub(r"(?m)^entry_airtime_s = [0-9.]+", f"entry_airtime_s = {1.0 / (frame_hz * 2 * n):.6f}", head)
    head = head.replace("[mesh]\n", f"[mesh]\nqueue_ahead_s = {queue_ahead_s}\n", 1)
    cols = math.ceil(math.sqrt(n * 1.5))
    robots = []
    for k in range(n):
        x = 0.8 * scale + (k % cols) * 2.4 * scale / cols
        y = 0.3 * scale + (k // cols) * 1.6 * scale / math.ceil(n / cols)
        robots.append(f'[[robots]]\nid = "r{k + 1}"\nstart = [{x:.3f}, {y:.3f}, 0.5]\n')
    events = f'\n[[events]]\nt_s = {duration_s / 2}\naction = "remove"\nrobot = "r1"\n'
    path.write_text(head + "\n".join(robots) + events)


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pss_kib(pid: int) -> int | None:
    """The process's proportional set size (smaps_rollup), KiB."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _role(name: str) -> str:
    return "agent" if name.startswith("agent-") else name


def run_one(n: int, *, seconds: float, frame_hz: float, queue_ahead_s: float, tmp: Path) -> dict:
    cfg = tmp / f"n{n}-{frame_hz:g}hz-q{queue_ahead_s:g}.toml"
    write_config(cfg, n, duration_s=seconds, frame_hz=frame_hz, queue_ahead_s=queue_ahead_s)
    runs = tmp / "runs"
    before = set(runs.glob("*")) if runs.exists() else set()
    t0 = time.monotonic()
    launcher = subprocess.Popen([sys.executable, "-m", "camnet", "up", str(cfg), "--runs-dir", str(runs)],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(launcher.stdout or []), daemon=True)
    reader.start()
    run_dir = None
    started = None  # [s wall since camnet up] when the world's clock started
    cpu_a: dict[str, float] = {}
    cpu_b: dict[str, float] = {}
    pss: dict[str, int] = {}
    pids: dict[str, int] = {}
    t_a = t_b = 0.0
    window_s = max(1.0, seconds - STEADY_AFTER_S - 2.0)  # [s wall] the CPU is read at its two ends
    while launcher.poll() is None:
        time.sleep(0.1)
        if run_dir is None:
            new = [p for p in runs.glob("*") if p not in before] if runs.exists() else []
            run_dir = new[0] if new else None
            continue
        if started is None:
            if any(e["source"] == "world" and e["action"] == "start" for e in _events(run_dir)):
                started = time.monotonic() - t0
            continue
        now = time.monotonic() - t0
        if not cpu_a and now > started + STEADY_AFTER_S:
            pids = _pids(run_dir)
            t_a = time.monotonic()
            cpu_a = {name: c for name, pid in pids.items() if (c := _cpu_s(pid)) is not None}
            t_a = (t_a + time.monotonic()) / 2
        elif cpu_a and not pss and now > started + STEADY_AFTER_S + window_s / 2:
            pss = {name: k for name, pid in _pids(run_dir).items() if (k := _pss_kib(pid)) is not None}
        elif cpu_a and not cpu_b and now > started + STEADY_AFTER_S + window_s:
            t_b = time.monotonic()
            cpu_b = {name: c for name, pid in pids.items() if (c := _cpu_s(pid)) is not None}
            t_b = (t_b + time.monotonic()) / 2
    reader.join(timeout=5)
    out = "".join(lines)
    result: dict = {"n": n, "frame_hz": frame_hz, "queue_ahead_s": queue_ahead_s, "seconds": seconds,
                    "rc": launcher.returncode, "startup_s": started}
    if run_dir is None or started is None:
        result["error"] = "the run did not start: " + " | ".join(out.splitlines()[-5:])
        say(f"n={n} {frame_hz:g} Hz: {result['error']}")
        return result
    result.update(_figures(run_dir, n))
    # the world's pace as the launcher heard it end (the monitor's record of it can lag behind a full machine)
    end = re.search(r"world clock ended: ([0-9.]+) s wall, ([0-9]+) overruns", out)
    if end:
        result["world_speed"] = seconds / float(end[1])
        result["world_ticks_late"] = int(end[2])
    span = max(1e-9, t_b - t_a)
    cpu: dict[str, float] = {}
    for name, c in cpu_b.items():
        if name in cpu_a:
            cpu[_role(name)] = cpu.get(_role(name), 0.0) + (c - cpu_a[name]) / span
    result["cpu_cores"] = cpu
    result["cpu_cores_total"] = sum(cpu.values())
    result["agent_cpu_pct"] = 100.0 * cpu.get("agent", 0.0) / n
    result["pss_mib"] = {role: sum(v for k, v in pss.items() if _role(k) == role) / 1024
                         for role in {_role(k) for k in pss}}
    result["pss_mib_total"] = sum(pss.values()) / 1024
    result["pss_mib_per_agent"] = result["pss_mib"].get("agent", 0.0) / n
    say(f"n={n} {frame_hz:g} Hz queue {queue_ahead_s:g} s: missed {result['missed_pct']:.2f} %, world "
        f"{result['world_speed']:.3f}, PSS {result['pss_mib_total']:.0f} MiB, CPU {result['cpu_cores_total']:.2f} "
        f"cores, start-up {started:.1f} s")
    return result


def _events(run_dir: Path) -> list[dict]:
    try:
        return read_events(run_dir)
    except (OSError, ValueError):
        return []


def _pids(run_dir: Path) -> dict[str, int]:
    try:
        return {k: int(v) for k, v in json.loads((run_dir / "run.json").read_text())["pids"].items()}
    except (OSError, ValueError, KeyError):
        return {}


def _figures(run_dir: Path, n: int) -> dict:
    """Slots, frame ages, the world's pace and H by stage, from the run folder."""
    last: dict[tuple[str, str], float] = {}
    p50: list[float] = []
    p99: list[float] = []
    for _t, src, name, v in read_metrics(run_dir):
        last[(src, name)] = v
        if name == "air_age_p50_ms":
            p50.append(v)
        elif name == "air_age_p99_ms":
            p99.append(v)
    agents = [f"r{k + 1}" for k in range(n)]
    sent = sum(last.get((a, "frames_sent"), 0.0) for a in agents)
    missed = sum(last.get((a, "missed_slots"), 0.0) for a in agents)
    ends = [e for e in _events(run_dir) if e["source"] == "world" and e["action"] == "end"]
    wall = float(ends[0]["detail"].split(" s wall")[0]) if ends else float("nan")
    late = re.search(r"([0-9]+) overruns", ends[0]["detail"]) if ends else None
    summary = json.loads((run_dir / "summary.json").read_text()) if (run_dir / "summary.json").exists() else {}
    stages = [{"n_robots": s["n_robots"], "H_start": s["H_start"], "H_end": s["H_end"]}
              for s in summary.get("stages", [])]
    cfg_seconds = float(re.search(r"(?m)^duration_s = ([0-9.]+)", (run_dir / "config.toml").read_text())[1])
    return {"frames_sent": sent, "missed_slots": missed, "missed_pct": 100.0 * missed / max(1.0, sent + missed),
            "world_speed": cfg_seconds / wall if wall == wall else float("nan"),
            "world_ticks_late": int(late[1]) if late else None,
            "frame_age_p50_ms": statistics.median(p50) if p50 else None,
            "frame_age_p99_ms": max(p99) if p99 else None,
            "stages": stages, "H_falls_every_stage": bool(stages) and all(s["H_end"] < s["H_start"] for s in stages)}


def machine() -> dict:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor())
    mem = next((int(line.split()[1]) // 1024 for line in Path("/proc/meminfo").read_text().splitlines()
                if line.startswith("MemTotal")), 0)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True)
    return {"cpu": cpu, "cores": os.cpu_count(), "mem_mib": mem, "python": platform.python_version(),
            "zenoh": version("eclipse-zenoh"), "kernel": platform.release(),
            "commit": commit.stdout.strip() + ("+changes" if dirty.stdout.strip() else ""),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def markdown(rows: list[dict]) -> str:
    out = ["| robots | frames | queue ahead | missed slots | world s / wall s | ticks late | frame age p50 / p99 "
           "| CPU (agents, world, monitor, router) | PSS total (per agent) | start-up | H falls |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['n']} | {r['frame_hz']:g} Hz | {r['queue_ahead_s'] * 1e3:.0f} ms | did not start | "
                       "| | | | | | |")
            continue
        c = r["cpu_cores"]
        age = (f"{r['frame_age_p50_ms']:.0f} / {r['frame_age_p99_ms']:.0f} ms"
               if r.get("frame_age_p50_ms") is not None else "")
        out.append(
            f"| {r['n']} | {r['frame_hz']:g} Hz | {r['queue_ahead_s'] * 1e3:.0f} ms | {r['missed_pct']:.2f} % "
            f"| {r['world_speed']:.3f} | {r['world_ticks_late']} | {age} | {c.get('agent', 0):.2f}, "
            f"{c.get('world', 0):.2f}, {c.get('monitor', 0):.2f}, {c.get('router', 0):.2f} cores "
            f"| {r['pss_mib_total'] / 1024:.2f} GiB ({r['pss_mib_per_agent']:.0f} MiB) | {r['startup_s']:.1f} s "
            f"| {'yes' if r['H_falls_every_stage'] else 'no'} |")
    return "\n".join(out)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    keys = sorted({(r["frame_hz"], r["queue_ahead_s"]) for r in rows if "error" not in r}, reverse=True)
    for hz, q in keys:
        pts = sorted((r["n"], r["missed_pct"], r["pss_mib_total"] / 1024) for r in rows
                     if "error" not in r and (r["frame_hz"], r["queue_ahead_s"]) == (hz, q))
        label = f"{hz:g} Hz frames" + (f", queued {q * 1e3:.0f} ms ahead" if q else "")
        ax1.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
        ax2.plot([p[0] for p in pts], [p[2] for p in pts], "o-", label=label)
    ax1.axhline(1.0, color="grey", ls="--", lw=0.8)
    ax1.set_yscale("symlog", linthresh=0.1)
    ax1.set(xlabel="robot processes", ylabel="TDMA slots missed [%]", title="Missed slots", ylim=(0, 100))
    ax2.axhline(4.0, color="grey", ls="--", lw=0.8)
    ax2.set(xlabel="robot processes", ylabel="PSS of the whole run [GiB]", title="Memory")
    ax1.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ns", default="10,25,50,100", help="team sizes, comma-separated")
    p.add_argument("--rates", default="4,1", help="TDMA frame rates [Hz], comma-separated")
    p.add_argument("--queue-ahead", default="0,0.2", help="mesh.queue_ahead_s values [s], comma-separated")
    p.add_argument("--seconds", type=float, default=20.0, help="world time of each run [s]")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = p.parse_args(argv)
    ns = [int(x) for x in a.ns.split(",")]
    rates = [float(x) for x in a.rates.split(",")]
    queues = [float(x) for x in a.queue_ahead.split(",")]
    a.out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for hz in rates:
            for q in queues:
                for n in ns:
                    say(f"scale: n={n}, {hz:g} Hz frames, queue ahead {q:g} s ({a.seconds:g} s of world time) ...")
                    rows.append(run_one(n, seconds=a.seconds, frame_hz=hz, queue_ahead_s=q, tmp=Path(tmp)))
    results = {"machine": machine(), "runs": rows}
    (a.out / "scale.json").write_text(json.dumps(results, indent=2) + "\n")
    plot(rows, a.out / "scale.png")
    print(markdown(rows))
    say(f"results: {a.out / 'scale.json'}, plot: {a.out / 'scale.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
