"""The floor under the scale benchmark (issue 16): what n robot processes
on this machine cost and miss when they do nothing but what every TDMA
robot must, with none of camnet's work.

    python benchmarks/bench_floor.py [--ns 10,25,50,100] [--rates 4,1] [--seconds 8]
                                     [--modes sleep,idle,send,zenoh,decode] [--runtimes default,agents]
                                     [--out benchmarks/results]

Each of n processes (forked from one that has imported zenoh and msgpack,
as camnet's fork server forks agents) owns slot k of n in a frame of
1 / rate seconds, all timed from one epoch on this host's clock, and in
each frame it sleeps until its slot starts and wakes. Past that, by mode:

sleep   nothing: only the wake-ups (the host's scheduling floor)
idle    a Zenoh client session open (below), nothing sent or heard
send    the session, and at its slot one frame put on its air key, nothing heard
zenoh   a Zenoh client session to one router (a router-mode session in a
        process of its own, loopback, no scouting: camnet's settings); at
        its slot it puts one frame (370 bytes of msgpack) on its air key, and takes every
        frame heard since from a ring channel subscribed to all air keys,
        counting them (no decode; its own frame comes back too, as an agent's does)
decode  as zenoh, and each frame heard is decoded (msgpack) and its sender
        and frame number checked, the least a receiver does with a frame

Each mode with a session runs under Zenoh's default runtime threads and
under camnet's agents' (`runtime.bus.AGENT_RUNTIME`: one thread), the
router under its default always.

A slot is missed when its process wakes after the slot has ended (as
camnet's agents count it). "Frames heard" is against n x n x frames, every
frame to every process, its own included; a robot does not take in what
comes after its last slot (about n (n - 1) / 2 frames a run), and the rest
of a shortfall is frames the router dropped for a client too slow to take
them (Zenoh's congestion control, drop mode for data). CPU is each process's own (every thread) from
/proc, over the run, with the router's apart. Results go to
<out>/floor.json with the machine and the commit, and a markdown table.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import queue
import subprocess
import sys
import time
from importlib.metadata import version
from pathlib import Path

import msgpack
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from camnet.runtime.bus import AGENT_RUNTIME, free_loopback_endpoint, session_config  # noqa: E402

RUNTIME_ENV = "FLOOR_ZENOH_RUNTIME"  # set: the robots' ZENOH_RUNTIME
RUNTIMES = {"default": None, "agents": AGENT_RUNTIME}
START_AFTER_S = 3.0  # [s] from the fork to the first frame: every session connected
ROUTER = r"""
import sys, time, zenoh
sys.path.insert(0, sys.argv[2])
from camnet.runtime.bus import session_config
with zenoh.open(session_config(mode="router", endpoint=sys.argv[1])):
    while True:
        time.sleep(1.0)
"""


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def robot(k: int, n: int, frame_s: float, epoch: float, frames: int, mode: str, endpoint: str,
          out: mp.Queue) -> None:
    """Slot k of n: sleep to the slot, send, take in what was heard; report (sent, missed, heard, bad)."""
    slot_s = frame_s / n
    sent = missed = heard = bad = 0
    session = pub = sub = None
    if mode != "sleep":
        if RUNTIME_ENV in os.environ:  # the robots' Zenoh runtime threads (ZENOH_RUNTIME), not the router's
            os.environ["ZENOH_RUNTIME"] = os.environ[RUNTIME_ENV]
        session = zenoh.open(session_config(mode="client", endpoint=endpoint))
    if mode in ("send", "zenoh", "decode"):
        pub = session.declare_publisher(f"floor/air/{k}")
    if mode in ("zenoh", "decode"):
        sub = session.declare_subscriber("floor/air/*", zenoh.handlers.RingChannel(48 * n))
    for f in range(frames):
        start = epoch + f * frame_s + k * slot_s
        delay = start - time.time()
        if delay > 0:
            time.sleep(delay)
        if time.time() > start + slot_s:
            missed += 1
            continue
        if pub is None:
            sent += 1
            continue
        pub.put(msgpack.packb({"src": k, "frame": f, "entries": [[j, 1.0, 2.0, 3.0, 0.5] for j in range(8)],
                               "pad": bytes(40)}))
        sent += 1
        while sub is not None and (sample := sub.try_recv()) is not None:
            heard += 1
            if mode == "decode":
                try:
                    msg = msgpack.unpackb(sample.payload.to_bytes())
                    src = int(str(sample.key_expr).rsplit("/", 1)[-1])
                    bad += msg["src"] != src or not 0 <= msg["frame"] <= f + 1
                except (ValueError, KeyError, msgpack.ExtraData):
                    bad += 1
    out.put((sent, missed, heard, bad))
    if session is not None:
        session.close()


def run_one(n: int, rate_hz: float, seconds: float, mode: str, runtime: str = "default") -> dict:
    frame_s = 1.0 / rate_hz
    if RUNTIMES[runtime] is None:
        os.environ.pop(RUNTIME_ENV, None)
    else:
        os.environ[RUNTIME_ENV] = RUNTIMES[runtime]
    frames = max(1, int(seconds * rate_hz))
    endpoint = free_loopback_endpoint()
    router = None
    if mode != "sleep":
        router = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint, str(ROOT)])
        time.sleep(1.0)
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    epoch = time.time() + START_AFTER_S + 0.02 * n
    procs = [ctx.Process(target=robot, args=(k, n, frame_s, epoch, frames, mode, endpoint, out)) for k in range(n)]
    for p in procs:
        p.start()
    time.sleep(max(0.0, epoch - time.time()))
    cpu0 = {p.pid: cpu_s(p.pid) for p in procs}
    router0 = cpu_s(router.pid) if router else 0.0
    t0 = time.monotonic()
    reports = []
    deadline = time.monotonic() + frames * frame_s + 30.0
    while len(reports) < n and time.monotonic() < deadline:
        try:
            reports.append(out.get(timeout=1.0))
        except queue.Empty:
            if not any(p.is_alive() for p in procs):
                break
    if len(reports) < n:
        say(f"floor: n={n} {rate_hz:g} Hz {mode}: {n - len(reports)} processes did not report (see above)")
    wall = time.monotonic() - t0
    cpu1 = {}
    for p in procs:
        try:
            cpu1[p.pid] = cpu_s(p.pid)
        except OSError:
            cpu1[p.pid] = cpu0[p.pid]  # gone already: its last figures were read at its report
    router_cpu = (cpu_s(router.pid) - router0) if router else 0.0
    for p in procs:
        p.join(timeout=10)
        if p.is_alive():
            p.kill()
    if router:
        router.terminate()
        router.wait(timeout=10)
    sent = sum(r[0] for r in reports)
    missed = sum(r[1] for r in reports)
    row = {"n": n, "rate_hz": rate_hz, "mode": mode, "runtime": runtime, "slot_ms": 1e3 * frame_s / n, "frames": frames,
           "sent": sent, "missed": missed, "missed_pct": 100.0 * missed / max(1, sent + missed),
           "heard": sum(r[2] for r in reports), "bad": sum(r[3] for r in reports),
           "heard_expected": n * n * frames if mode in ("zenoh", "decode") else 0,
           "robots_cores": sum(cpu1[p.pid] - cpu0[p.pid] for p in procs) / wall,
           "router_cores": router_cpu / wall, "wall_s": wall}
    say(f"floor: n={n} {rate_hz:g} Hz {mode} ({runtime} runtime): missed {row['missed_pct']:.2f} % "
        f"({missed}/{sent + missed}), "
        f"robots {row['robots_cores']:.2f} cores, router {row['router_cores']:.2f}, heard {row['heard']}")
    return row


def markdown(rows: list[dict]) -> str:
    out = ["| robots | frames | slot | mode | robots' Zenoh threads | missed slots | robots' CPU | router CPU | "
           "frames heard (of n x n) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        heard = f"{r['heard']:,} of {r['heard_expected']:,}" if r["heard_expected"] else "-"
        threads = "-" if r["mode"] == "sleep" else {"default": "Zenoh's", "agents": "one"}[r.get("runtime", "default")]
        out.append(f"| {r['n']} | {r['rate_hz']:g} Hz | {r['slot_ms']:.1f} ms | {r['mode']} | {threads} | "
                   f"{r['missed_pct']:.2f} % "
                   f"| {r['robots_cores']:.2f} cores | {r['router_cores']:.2f} cores | {heard} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--ns", default="10,25,50,100")
    p.add_argument("--rates", default="4,1")
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--modes", default="sleep,idle,send,zenoh,decode")
    p.add_argument("--runtimes", default="default,agents", help="the robots' Zenoh runtime: default, agents")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    a = p.parse_args(argv)
    rows = [run_one(n, float(hz), a.seconds, mode, runtime) for hz in a.rates.split(",")
            for mode in a.modes.split(",") for runtime in a.runtimes.split(",")
            if mode != "sleep" or runtime == a.runtimes.split(",")[0] for n in (int(x) for x in a.ns.split(","))]
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    machine = {"cpus": os.cpu_count(), "python": sys.version.split()[0], "zenoh": version("eclipse-zenoh"),
               "commit": commit, "date": time.strftime("%Y-%m-%d %H:%M")}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "floor.json").write_text(json.dumps({"machine": machine, "runs": rows}, indent=2) + "\n")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
