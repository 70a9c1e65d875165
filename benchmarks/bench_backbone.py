"""Backbone benchmarks: numbers for the README, not tests.

    python benchmarks/bench_backbone.py [controller|latency|agent|capacity|stereo|all]

controller  Algorithm 1 step time per robot against sample points m and robots n
latency     one-way loopback latency of a mesh frame through the Zenoh router
agent       CPU and resident memory of agent, world and monitor processes in an
            indoor `camnet up` run at time scale 1
capacity    how many agent processes this machine holds at the indoor rates
            (4 Hz TDMA frames, 1 Hz waypoints, real time) before slots are missed
stereo      a stereo camera's work per image (filters, team fusion, Algorithm 1
            or a baseline) against targets and teammates, in camnet sim
meshmodel   mesh-propagation's in-process model at 1000 robots, 100 frames of
            Algorithm 2 (random graph): each method static with 10 % loss, and
            Algorithm 2 moving with Gilbert-Elliott bursts; one link decision
            and one Algorithm 2 selection at n = 1000

Results go to benchmarks/results/backbone.json and are printed as markdown.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from camnet.agents.coverage.circular import CircularCamera  # noqa: E402
from camnet.agents.coverage.environment import Environment, sample_grid  # noqa: E402
from camnet.agents.coverage.models import CoverageModel  # noqa: E402
from camnet.agents.coverage.rectangular import RectCamera  # noqa: E402
from camnet.agents.coverage.sixdof import PanTiltCamera  # noqa: E402
from camnet.runtime.bus import free_loopback_endpoint  # noqa: E402
from camnet.runtime.runfolder import read_metrics  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_scale import write_config  # noqa: E402  (the scale benchmark's team, at 4 Hz frames)

RESULTS = ROOT / "benchmarks" / "results" / "backbone.json"
CAM = CircularCamera(a=1e-5, b_m=0.1, half_angle_rad=math.radians(35), w_m2=1e-5)
RECT = RectCamera(a=1e-5, b_m=0.1, half_angles_rad=(math.radians(35), math.radians(20)), w_m2=1e-5)
PANTILT = PanTiltCamera(a=1e-5, b_m=0.1, half_angles_rad=(math.radians(35), math.radians(20)), w_m2=1e-5)


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def bench_controller() -> list[dict]:
    """Robot i at the centre of a square Q just holding its FoV; the grid
    spacing gives about m points in Q ∩ B_i and m on its boundary; n - 1
    others overlap it. Circular FoV (Theorem 1) and rectangular with yaw
    (Theorem 3)."""
    rows = []
    rng = np.random.default_rng(0)
    for fov, model in (("circular", CoverageModel(CAM)), ("rectangular", CoverageModel(RECT)),
                       ("pantilt", CoverageModel(PANTILT))):
        if fov == "circular":
            z = 1.0 / CAM.tan_theta  # FoV radius 1 m
            half = np.array([1.0, 1.0])
            area, perimeter = math.pi, 2 * math.pi
        else:  # rectangular, and pan/tilt at pan = tilt = 0 (the same footprint)
            z = 1.0 / RECT.tan_theta[0]  # half-widths 1 m and tan(20)/tan(35) m
            half = z * RECT.tan_theta
            area, perimeter = 4 * half[0] * half[1], 4 * (half[0] + half[1])
        square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half
        env = Environment(polygons=(square,), phi=(1.0,))
        for m in (1_000, 3_000, 10_000, 30_000, 100_000):
            grid = sample_grid(env, math.sqrt(area / m))
            for n in (3, 10, 25, 50):
                others = np.column_stack([rng.uniform(-1, 1, (n - 1, 2)) * half, rng.uniform(0.8, 1.6, n - 1) * z])
                own = np.array([0.0, 0.0, z])
                if fov != "circular":
                    others = np.column_stack([others, rng.uniform(-math.pi, math.pi, n - 1)])
                    own = np.append(own, 0.0)
                if fov == "pantilt":
                    others = np.column_stack([others, rng.uniform(-0.3, 0.3, (n - 1, 2))])
                    own = np.append(own, [0.0, 0.0])
                reps = max(15, int(2e5 / (m * n)))  # the median of a few is the machine's noise
                times = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    g = model.gradient(own, others, env=env, grid=grid, spacing_m=perimeter / m)
                    times.append(time.perf_counter() - t0)
                rows.append({"fov": fov, "m": m, "n": n, "m_interior": g.n_interior, "m_boundary": g.n_boundary,
                             "median_ms": 1e3 * statistics.median(times)})
                say(f"controller {fov} m={m:>6} n={n:>2}: {rows[-1]['median_ms']:.2f} ms")
    return rows


SUBSCRIBER = r"""
import sys, time, zenoh
from camnet.runtime.bus import session_config
from camnet.mesh import wire
endpoint, n = sys.argv[1], int(sys.argv[2])
drops = wire.DropCounter()
lat = []
with zenoh.open(session_config(mode="client", endpoint=endpoint)) as s:
    sub = s.declare_subscriber("camnet/bench/air/*")
    print("ready", flush=True)
    deadline = time.monotonic() + 60
    while len(lat) < n and time.monotonic() < deadline:
        sample = sub.try_recv()
        if sample is None:
            time.sleep(0.0002)
            continue
        msg = wire.decode(sample.payload.to_bytes(), drops, expect="air")
        if msg is not None:
            lat.append(time.monotonic() - msg.t_s)
print(" ".join(f"{x:.7f}" for x in lat), flush=True)
"""


def bench_latency(n_frames: int = 2000, rate_hz: float = 200.0) -> dict:
    """A publisher and a subscriber process, both clients of one router. The
    frame's time field carries CLOCK_MONOTONIC at send (shared by processes);
    the subscriber decodes and validates it, as an agent does."""
    import zenoh

    from camnet.mesh import wire
    from camnet.runtime.bus import session_config

    endpoint = free_loopback_endpoint()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    router = subprocess.Popen([sys.executable, "-m", "camnet.router", "--endpoint", endpoint], env=env,
                              stderr=subprocess.DEVNULL)
    sub = None
    try:
        time.sleep(1.0)
        sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, endpoint, str(n_frames)], env=env,
                               stdout=subprocess.PIPE, text=True)
        assert sub.stdout is not None
        assert sub.stdout.readline().strip() == "ready"
        entries = [[f"r{k}", 1.0, [0.1 * k, 0.2, 1.5]] for k in range(3)]
        with zenoh.open(session_config(mode="client", endpoint=endpoint)) as s:
            pub = s.declare_publisher("camnet/bench/air/r1")
            time.sleep(0.5)
            for k in range(n_frames):
                pub.put(wire.encode("air", "r1", time.monotonic(), frame=k, entries=entries))
                time.sleep(1.0 / rate_hz)
            out, _ = sub.communicate(timeout=30)
    finally:
        if sub and sub.poll() is None:
            sub.kill()
        router.send_signal(signal.SIGTERM)
        router.wait(timeout=5)
    lat_ms = np.array([float(x) for x in out.split()]) * 1e3
    result = {"frames": n_frames, "received": len(lat_ms), "rate_hz": rate_hz,
              "median_ms": float(np.median(lat_ms)), "p99_ms": float(np.percentile(lat_ms, 99)),
              "max_ms": float(lat_ms.max())}
    say(f"latency: {result}")
    return result


def run_up(n: int, duration_s: float, sample: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / f"n{n}.toml"
        write_config(cfg, n, duration_s=duration_s, frame_hz=4.0, queue_ahead_s=0.0)  # r1 removed at half time
        runs = Path(tmp) / "runs"
        t0 = time.monotonic()
        launcher = subprocess.Popen([sys.executable, "-m", "camnet", "up", str(cfg), "--runs-dir", str(runs)],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        usage: dict[str, list[tuple[float, float]]] = {}
        procs: dict[str, psutil.Process] = {}
        while launcher.poll() is None:
            time.sleep(1.0)
            if not sample:
                continue
            run_json = next(runs.glob("*/run.json"), None) if runs.exists() else None
            if run_json and not procs:
                try:
                    procs = {k: psutil.Process(v) for k, v in json.loads(run_json.read_text())["pids"].items()}
                    for p in procs.values():
                        p.cpu_percent()
                except (json.JSONDecodeError, psutil.NoSuchProcess, KeyError):
                    procs = {}
                continue
            for name, p in procs.items():
                try:
                    usage.setdefault(name, []).append((p.cpu_percent(), p.memory_info().rss / 2**20))
                except psutil.NoSuchProcess:
                    pass
        out = launcher.stdout.read() if launcher.stdout else ""
        wall = time.monotonic() - t0
        run_json = next(runs.glob("*/run.json"), None) if runs.exists() else None
        if run_json is None:
            raise RuntimeError(f"camnet up with {n} robots did not start:\n{out[-2000:]}")
        run_dir = run_json.parent
        rows = read_metrics(run_dir)
        last: dict[tuple[str, str], float] = {}
        for _t, src, name, v in rows:
            last[(src, name)] = v
        agents = [f"r{k + 1}" for k in range(n)]
        sent = sum(last.get((a, "frames_sent"), 0.0) for a in agents)
        missed = sum(last.get((a, "missed_slots"), 0.0) for a in agents)
        overruns = last.get(("world", "overruns"), float("nan"))
        from camnet.runtime.runfolder import read_events

        ends = [e for e in read_events(run_dir) if e["source"] == "world" and e["action"] == "end"]
        clock_wall_s = float(ends[0]["detail"].split(" s wall")[0]) if ends else float("nan")
        result = {"n": n, "wall_s": wall, "frames_sent": sent, "missed_slots": missed,
                  "missed_pct": 100.0 * missed / max(1.0, sent + missed), "world_overruns": overruns,
                  "world_speed": duration_s / clock_wall_s,
                  "rc": launcher.returncode}
        if sample:
            def stats(names: list[str]) -> dict:
                samples = [s for nm in names for s in usage.get(nm, [])[2:]]  # skip start-up
                if not samples:
                    return {}
                cpu = [c for c, _ in samples]
                return {"cpu_pct_mean": statistics.mean(cpu), "rss_mib_max": max(r for _, r in samples)}
            result["agent"] = stats([f"agent-{a}" for a in agents])
            result["world"] = stats(["world"])
            result["monitor"] = stats(["monitor"])
            result["router"] = stats(["router"])
        if launcher.returncode != 0:
            result["output_tail"] = out.splitlines()[-10:]
        say(f"up n={n}: {result}")
        return result


def bench_agent() -> dict:
    return run_up(3, 40.0, sample=True)


def bench_capacity(ns: tuple[int, ...] = (3, 6, 12, 18, 24, 32, 40)) -> list[dict]:
    return [run_up(n, 20.0, sample=True) for n in ns]


def bench_stereo(images: int = 40) -> list[dict]:
    """StereoCamera.on_sense per image in camnet sim of configs/stereo_team.toml
    (static targets 15 b away), for 1 to 8 targets, one camera or three (the
    team objective: fusion of two teammates' estimates each image), the
    supremum method and the straight baseline. The first 5 images (filters
    starting) are left out."""
    from camnet import registry
    from camnet.registry import load_config
    from camnet.sim import SimRun

    rows = []
    base = load_config(ROOT / "configs" / "stereo_team.toml")
    for method in ("supremum", "straight"):
        for cameras in (1, 3):
            for n in (1, 3, 5, 8):
                robots = [r.model_dump() for r in base.robots[:cameras]]
                cfg = load_config(ROOT / "configs" / "stereo_team.toml", {
                    "stereo.n_targets": n, "stereo.method": method, "run.duration_s": images * base.dt,
                    "robots": robots, "mesh.link.loss": 0.0})
                sim = SimRun(cfg, registry.of(cfg))
                times: list[float] = []
                agent = sim.robots["c1"]
                answer = agent.on_sense

                def timed(t_s, body, answer=answer, times=times):
                    t0 = time.perf_counter()
                    out = answer(t_s, body)
                    times.append(time.perf_counter() - t0)
                    return out

                agent.on_sense = timed  # type: ignore[method-assign]
                sim.start()
                for _ in range(cfg.steps):
                    sim.tick()
                ms = np.array(times[5:]) * 1e3
                rows.append({"method": method, "cameras": cameras, "targets": n, "median_ms": float(np.median(ms)),
                             "p95_ms": float(np.percentile(ms, 95))})
                say(f"stereo {method}, {cameras} cameras, {n} targets: median {rows[-1]['median_ms']:.2f} ms")
    return rows


def bench_meshmodel() -> dict:
    import timeit

    from camnet.mesh.links import LinkEmulator, LinkParams
    from camnet.mesh.selection import select_deterministic, select_deterministic_fast
    from camnet.scenarios.coverage.propagation import layout, propagate
    from camnet.scenarios.coverage.propagation_experiment import ENTRY_AIRTIME_S, LINKS, MESH, RANGE_M, SLOT_LEN

    n, frames, out = 1000, 100, {"n": 1000, "frames_of_algorithm_2": 100, "runs": []}
    for method, motion, link in [("deterministic", "static", "bernoulli-0.1"), ("probabilistic", "static",
                                 "bernoulli-0.1"), ("flooding", "static", "bernoulli-0.1"),
                                 ("deterministic", "moving", "gilbert-elliott")]:
        team = layout("rgg", n, RANGE_M, 1, 3.0 if motion == "moving" else 0.0)
        duration = max(frames * MESH["deterministic"].frame_s(n), 4 * MESH[method].frame_s(n))
        t0 = time.perf_counter()
        propagate(team, method, slot_len=SLOT_LEN, entry_airtime_s=ENTRY_AIRTIME_S, link=LINKS[link],
                  duration_s=duration, seed=1, sample_s=0.75 * duration / 400, warmup_s=0.25 * duration,
                  overlap_m=35.0)
        wall = time.perf_counter() - t0
        out["runs"].append({"method": method, "motion": motion, "link": link, "wall_s": wall,
                            "frames": duration / MESH[method].frame_s(n)})
        say(f"meshmodel: {method} {motion} {link}: {wall:.1f} s")
    em = LinkEmulator(LinkParams(model="bernoulli", loss=0.3), 1)
    out["decide_us"] = 1e6 * min(timeit.repeat(lambda: em.decide("r1", "r2", 5, 1.0), number=2000, repeat=5)) / 2000
    g = np.random.default_rng(0).exponential(1.0, n)
    g[3] = 1e6
    held, c = np.ones(n, bool), np.ones(n)
    for name, fn in (("select_reference_us", select_deterministic), ("select_fast_us", select_deterministic_fast)):
        out[name] = 1e6 * min(timeit.repeat(lambda fn=fn: fn(g, held, c, own=3, slot_len=3), number=500,
                                            repeat=5)) / 500
    return out


def markdown(results: dict) -> str:
    out = []
    if "controller" in results:
        for fov in ("circular", "rectangular", "pantilt"):
            rows = [r for r in results["controller"] if r.get("fov", "circular") == fov]
            if not rows:
                continue
            ns = sorted({r["n"] for r in rows})
            theorem = {"circular": "Theorem 1", "rectangular": "Theorem 3, with yaw",
                       "pantilt": "Theorem 4, 6-DOF"}[fov]
            out.append(f"\nController step, {fov} FoV ({theorem}; one robot), median ms:\n")
            out.append("| m (points in FoV and on its boundary) | " + " | ".join(f"n = {n}" for n in ns) + " |")
            out.append("|---|" + "---|" * len(ns))
            for m in sorted({r["m"] for r in rows}):
                cells = [next(r for r in rows if r["m"] == m and r["n"] == n)["median_ms"] for n in ns]
                out.append(f"| {m:,} | " + " | ".join(f"{c:.2f}" for c in cells) + " |")
    if "latency" in results:
        lat = results["latency"]
        out.append(f"\nMesh frame one-way loopback latency through the router ({lat['received']}/{lat['frames']} "
                   f"frames at {lat['rate_hz']:.0f} Hz, decode included): median {lat['median_ms']:.2f} ms, "
                   f"p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms")
    if "agent" in results:
        a = results["agent"]
        out.append("\nProcesses of the indoor run (3 robots, time scale 1):\n")
        out.append("| process | CPU % (mean) | RSS MiB (max) |\n|---|---|---|")
        for role in ("agent", "world", "monitor", "router"):
            if a.get(role):
                out.append(f"| {role} | {a[role]['cpu_pct_mean']:.1f} | {a[role]['rss_mib_max']:.0f} |")
    if "capacity" in results:
        out.append("\nCapacity at the indoor rates (4 Hz frames, 1 Hz waypoints, real time, 20 s):\n")
        out.append("| robots | missed TDMA slots | world s per wall s | world ticks late | agent CPU % | "
                   "agent RSS MiB | world CPU % |")
        out.append("|---|---|---|---|---|---|---|")
        for r in results["capacity"]:
            ag, wo = r.get("agent", {}), r.get("world", {})
            out.append(f"| {r['n']} | {r['missed_pct']:.1f} % ({r['missed_slots']:.0f}/"
                       f"{r['frames_sent'] + r['missed_slots']:.0f}) | {r.get('world_speed', float('nan')):.2f} | "
                       f"{r['world_overruns']:.0f} | {ag.get('cpu_pct_mean', float('nan')):.1f} | "
                       f"{ag.get('rss_mib_max', float('nan')):.0f} | {wo.get('cpu_pct_mean', float('nan')):.0f} |")
    if "meshmodel" in results:
        mm = results["meshmodel"]
        out.append(f"\nmesh-propagation's model, {mm['n']} robots on the random graph, "
                   f"{mm['frames_of_algorithm_2']} frames of Algorithm 2 (flooding: its own 4):\n")
        out.append("| method | motion | link | wall [s] |\n|---|---|---|---|")
        for r in mm["runs"]:
            out.append(f"| {r['method']} | {r['motion']} | {r['link']} | {r['wall_s']:.1f} |")
        out.append(f"\nOne link decision {mm['decide_us']:.1f} us; one Algorithm 2 selection at n = 1000, gamma = 3: "
                   f"{mm['select_fast_us']:.0f} us (the reference as printed: {mm['select_reference_us']:.0f} us)")
    if "stereo" in results:
        out.append("\nStereo camera, work per image (`StereoCamera.on_sense`: filters, team fusion, the method), "
                   "median / p95 ms:\n")
        ns = sorted({r["targets"] for r in results["stereo"]})
        out.append("| method | cameras | " + " | ".join(f"{n} targets" for n in ns) + " |")
        out.append("|---|---|" + "---|" * len(ns))
        for method in ("supremum", "straight"):
            for cams in (1, 3):
                cells = [next(r for r in results["stereo"] if r["method"] == method and r["cameras"] == cams
                              and r["targets"] == n) for n in ns]
                out.append(f"| {method} | {cams} | " + " | ".join(f"{c['median_ms']:.1f} / {c['p95_ms']:.1f}"
                                                               for c in cells) + " |")
    return "\n".join(out)


def main() -> int:
    which = sys.argv[1] if len(sys.argv) > 1 else "all"
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "date": time.strftime("%Y-%m-%d")}
    jobs = {"controller": bench_controller, "latency": bench_latency, "agent": bench_agent,
            "capacity": bench_capacity, "stereo": bench_stereo, "meshmodel": bench_meshmodel}
    for name, job in jobs.items():
        if which in (name, "all"):
            results[name] = job()
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
