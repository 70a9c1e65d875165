"""`camnet campaign CONFIG --faults N --seed S`: a seeded fault campaign
against a secured `camnet up` run of CONFIG.

One fault every `--spacing` seconds of wall time (or later, after a long one), drawn with the seed from: an
agent killed (SIGKILL), stopped for less than the lease and the world's
grace or for longer (SIGSTOP, then SIGCONT), the world, the router or the
monitor stalled, the monitor killed, a partition healed after a few
seconds, a burst of loss on one link (all its frames lost for a few
seconds: cut, then restored), a robot removed or added (`camnet inject`),
and a spoof from a client without credentials. After each fault the
campaign checks that it had its effect and no other: exactly the robots it
should take out left the world; no process died that the fault did not aim
at; the robots it did not aim at kept their TDMA slot rate and their control
rate once it was over (from their telemetry); the run folder still reads.
An add brings back a robot a fault took out, or one of two spare robots.
At the end: the run completed, its recording verifies, and the team that
is left settled where a fault-free `camnet sim` of the same team settles
(H within 5 %). The campaign's folder, runs/<id>-campaign/, holds
the run's folder and report.json / report.md, a line per fault.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from camnet.launcher import MONITOR_RESTART_WINDOW_S, MONITOR_RESTARTS
from camnet.registry import load_config
from camnet.runtime.bus import LOSS_GRACE_S
from camnet.runtime.runfolder import new_run_id, read_events, read_metrics

SPACING_S = 7.0  # [s wall] between faults: a loss is noticed within lease + grace, and the team moves on
SETTLE_S = 25.0  # [s wall] after the last fault, for the team that is left to settle
FIRST_S = 4.0  # [s wall] from the run's start to the first fault
CHECK_MARGIN_S = 1.0  # [s wall] a check waits this beyond the lease and the grace: the world's own delay in
# noticing (a removal it makes later than that still shows: the next check, and the end, count every "left")
KINDS = ("kill", "stop_short", "stop_long", "stall_world", "stall_router", "stall_monitor", "kill_monitor",
         "partition", "burst", "remove", "add", "spoof")
BURST_S = 2.0  # [s wall] a loss burst: every frame on one link lost this long
RATE_WINDOW_S = 4.0  # [s of world time] the survivors' rates are judged over the last of this before a check
# (2 s of wall at the indoor time scale: a short dip of a loaded machine is not a lost rate)
RATE_SHARE = 0.75  # a survivor that sent fewer of its frames (or computed fewer controls) lost its rate


@dataclass
class Fault:
    t_wall_s: float
    kind: str
    target: str
    effect: str = ""
    problems: list[str] = field(default_factory=list)
    t_world_s: float | None = None  # the run's world time as the fault began (its last recorded metric)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its launcher) is gone
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


class Campaign:
    def __init__(self, config: Path, n_faults: int, seed: int, runs_root: Path, *, spacing_s: float = SPACING_S,
                 settle_s: float = SETTLE_S) -> None:
        self.rng = random.Random(seed)
        self.spacing_s, self.settle_s = spacing_s, settle_s
        base = load_config(config)
        if not hasattr(base, "q_bounds"):
            raise ValueError(f"{config}: camnet campaign needs a scenario whose robots join and leave over a Q "
                             "(it compares the team's H at the end with a fault-free run's)")
        self.team = list(base.roster)
        # an add brings back a robot a fault took out (its credentials and rules exist) or, while the
        # team is whole, one of two spare ids made in advance for the secured run's access rules: the
        # team never outgrows its slots, whose number sets the TDMA frame's length
        self.spares = ["x1", "x2"]
        # faults longer than the spacing (a stop past the lease, a partition) push the rest later: they
        # come out of the settling time, which the report states as it was
        wall_s = FIRST_S + n_faults * spacing_s + settle_s
        self.wall_s = wall_s
        self.overrides = {"run.duration_s": round(wall_s * base.run.time_scale), "events": [],
                          "security.mode": "on", "security.spare_ids": self.spares,
                          "mesh.slots": len(self.team) + len(self.spares),
                          # a robot a fault takes out stays out until an add fault brings it back, as each
                          # fault's check expects (readmission is the multi-host test's: tests/integration)
                          "run.readmit_lost": False}
        self.config, self.n_faults, self.seed = config, n_faults, seed
        self.folder = runs_root / new_run_id(f"{config.stem}-campaign")
        self.folder.mkdir(parents=True)
        self.faults: list[Fault] = []
        self.gone: set[str] = set()  # robots a fault took out and not brought back, as the campaign expects
        self.left: Counter[str] = Counter()  # the world's "left" events each robot should have, so far
        self.cfg = base

    # --- the run ------------------------------------------------------------------

    def start(self) -> None:
        sets = [a for k, v in self.overrides.items() for a in ("--set", f"{k}={json.dumps(v)}")]
        cmd = [sys.executable, "-m", "camnet", "-q", "up", str(self.config), "--runs-dir", str(self.folder), *sets]
        self.log = (self.folder / "up.log").open("w")
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            dirs = [p for p in self.folder.iterdir() if (p / "run.json").exists()]
            if dirs and any(e["action"] == "start" for e in read_events(dirs[0])):
                self.run_dir = dirs[0]
                self.run_cfg = load_config(self.run_dir / "config.toml")
                self.t0 = time.monotonic()
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.2)
        raise RuntimeError(f"the run did not start: see {self.folder / 'up.log'}")

    def info(self) -> dict[str, Any]:
        return dict(json.loads((self.run_dir / "run.json").read_text()))

    def world_t(self) -> float | None:
        """The world time of the run's last recorded metric (the tail of metrics.csv)."""
        try:
            with (self.run_dir / "metrics.csv").open("rb") as fh:
                fh.seek(max(0, fh.seek(0, os.SEEK_END) - 4096))
                lines = fh.read().decode(errors="replace").splitlines()[1:-1]  # whole lines only
        except OSError:
            return None
        for line in reversed(lines):
            try:
                return float(line.split(",", 1)[0])
            except ValueError:
                continue
        return None

    def present(self) -> list[str]:
        return [r for r in self.team if r not in self.gone]

    def inject(self, *args: str) -> tuple[int, str]:
        done = subprocess.run([sys.executable, "-m", "camnet", "inject", self.run_dir.name, *args, "--runs-dir",
                               str(self.folder)], capture_output=True, text=True, timeout=30)
        return done.returncode, (done.stdout + done.stderr).strip()

    # --- faults -------------------------------------------------------------------

    def choose(self) -> tuple[str, str]:
        present = self.present()
        # the launcher stops a run whose monitor crash-loops (MONITOR_RESTARTS deaths within its window):
        # a campaign kills it less often than that, as a fault and not as that policy's test
        now = time.monotonic() - self.t0
        monitor_kills = sum(f.kind == "kill_monitor" and now - f.t_wall_s < MONITOR_RESTART_WINDOW_S + self.spacing_s
                            for f in self.faults)
        kinds = [k for k in KINDS if not (k in ("kill", "stop_long", "remove", "partition") and len(present) < 3)
                 and not (k == "add" and not (self.gone or self.spares)) and not (k == "burst" and len(present) < 2)
                 and not (k == "kill_monitor" and monitor_kills >= MONITOR_RESTARTS - 1)]
        kind = self.rng.choice(kinds)
        target = self.rng.choice(present) if kind in ("kill", "stop_short", "stop_long", "remove") else ""
        if kind == "add":
            target = sorted(self.gone)[0] if self.gone else self.spares.pop(0)
        if kind == "burst":
            target = ",".join(self.rng.sample(present, 2))
        return kind, target

    def apply(self, kind: str, target: str) -> tuple[str, set[str]]:
        """Do the fault; what was done, and the robots it should take out."""
        pids, lease_s = self.info()["pids"], self.cfg.zenoh.lease_ms / 1000
        if kind in ("kill", "stop_short", "stop_long"):
            pid = pids[f"agent-{target}"]
            if kind == "kill":
                os.kill(pid, signal.SIGKILL)
                return f"SIGKILL agent-{target} (pid {pid})", {target}
            held = 0.5 * LOSS_GRACE_S if kind == "stop_short" else lease_s + LOSS_GRACE_S + 1.5
            os.kill(pid, signal.SIGSTOP)
            time.sleep(held)
            os.kill(pid, signal.SIGCONT)
            return f"SIGSTOP agent-{target} for {held:.1f} s", {target} if kind == "stop_long" else set()
        if kind.startswith("stall_"):
            who = kind.removeprefix("stall_")
            held = {"world": 1.2 * lease_s, "router": 3.0, "monitor": 2.0}[who]
            os.kill(pids[who], signal.SIGSTOP)
            time.sleep(held)
            os.kill(pids[who], signal.SIGCONT)
            return f"SIGSTOP {who} for {held:.1f} s", set()
        if kind == "kill_monitor":
            os.kill(pids["monitor"], signal.SIGKILL)
            return f"SIGKILL monitor (pid {pids['monitor']})", set()
        if kind == "partition":
            present = self.present()
            k = max(1, len(present) // 2)
            _, said = self.inject("partition", ",".join(present[:k]), ",".join(present[k:]))
            time.sleep(3.0)
            _, said2 = self.inject("heal")
            return f"partition {present[:k]} | {present[k:]} for 3 s ({said}; {said2})", set()
        if kind == "burst":
            a, b = target.split(",")
            _, said = self.inject("cut", a, b)
            time.sleep(BURST_S)
            _, said2 = self.inject("restore", a, b)
            return f"every frame between {a} and {b} lost for {BURST_S:.0f} s ({said}; {said2})", set()
        if kind == "remove":
            _, said = self.inject("remove", target)
            return f"inject remove {target}: {said}", {target}
        if kind == "add":
            x0, y0, x1, y1 = self.cfg.q_bounds
            at = f"{self.rng.uniform(x0, x1):.2f},{self.rng.uniform(y0, y1):.2f},1.0"
            rc, said = self.inject("add", target, "--at", at)
            if rc == 0 and target in self.gone:
                self.gone.discard(target)
            elif rc == 0:
                self.team.append(target)
            return f"inject add {target} at {at}: {said}", set()
        return self.spoof(), set()

    def spoof(self) -> str:
        import zenoh

        from camnet.mesh import wire
        from camnet.runtime.bus import Keys, session_config

        info = self.info()
        try:
            with zenoh.open(session_config(mode="client", endpoint=info["endpoint"], connect_timeout_ms=1000)) as s:
                s.put(Keys(info["run_id"]).ctl, wire.encode("ctl", "mallory", 0.0, action="remove",
                                                            robot=self.present()[0], args=[], request="x"))
            return "SPOOF CONNECTED: a client without credentials joined the router"
        except zenoh.ZError:
            return "a client without credentials was refused by the router"

    # --- checks -------------------------------------------------------------------

    def check(self, fault: Fault, expect_gone: set[str]) -> None:
        """After a fault, as long as a loss takes to be noticed: who left, who died, whether the folder reads."""
        time.sleep(self.cfg.zenoh.lease_ms / 1000 + LOSS_GRACE_S + CHECK_MARGIN_S)
        self.gone |= expect_gone
        self.left.update(expect_gone)
        fault.problems += self.who_left()
        info = self.info()
        for name, pid in info["pids"].items():
            robot = name.removeprefix("agent-")
            if name.startswith("agent-") and robot in self.gone or name.startswith("vehicle-"):
                continue
            if name in ("web_viewer",):
                continue
            if not _pid_alive(pid):
                fault.problems.append(f"{name} (pid {pid}) died")
        if "SPOOF CONNECTED" in fault.effect:
            fault.problems.append("a spoof reached the run")
        try:  # the events read above
            rows = read_metrics(self.run_dir)
        except (OSError, ValueError) as err:
            fault.problems.append(f"the run folder does not read: {err}")
        else:
            fault.problems += self.rates(fault, rows)

    def who_left(self) -> list[str]:
        left = Counter(e["robot"] for e in read_events(self.run_dir)
                       if e["source"] == "world" and e["action"] == "left")
        return [] if left == self.left else [f"left the world: {dict(left)} times, expected {dict(self.left)}"]

    def rates(self, fault: Fault, rows: list[tuple[float, str, str, float]]) -> list[str]:
        """The robots the fault did not aim at, over the last RATE_WINDOW_S of
        world time before the check (the fault is over by then): each sent a
        frame in most of its TDMA frames and computed most of its controls."""
        aimed = set(fault.target.split(",")) if fault.kind in ("kill", "stop_short", "stop_long", "remove", "add") \
            else set()
        frame_s, control_s = self.run_cfg.mesh.frame_s(self.run_cfg.n_slots), 1.0 / self.cfg.controller.rate_hz
        series: dict[tuple[str, str], list[tuple[float, float]]] = {}
        for t, src, metric, value in rows:
            if metric in ("frames_sent", "controls"):
                series.setdefault((src, metric), []).append((t, value))
        end = max((t for t, *_ in rows), default=0.0)
        out = []
        for robot in self.present():
            if robot in aimed:
                continue
            for metric, period in (("frames_sent", frame_s), ("controls", control_s)):
                window = [(t, v) for t, v in series.get((robot, metric), []) if t >= end - RATE_WINDOW_S]
                if len(window) < 2:
                    out.append(f"{robot}: no {metric} reported in the last {RATE_WINDOW_S:.0f} s")
                    continue
                (t0, v0), (t1, v1) = window[0], window[-1]
                due = (t1 - t0) / period
                if v1 - v0 < RATE_SHARE * due - 1:  # counts are whole: one frame or control of slack
                    out.append(f"{robot}: {v1 - v0:.0f} {metric} in {t1 - t0:.1f} s, {due:.0f} due")
        return out

    def finish(self) -> list[str]:
        problems = []
        rc = self.proc.wait(timeout=self.overrides["run.duration_s"] / self.cfg.run.time_scale + 120)
        self.log.close()
        summary = json.loads((self.run_dir / "summary.json").read_text())
        if rc != 0 or summary.get("ended", {}).get("status") != "completed":
            problems.append(f"the run ended {summary.get('ended')} (exit code {rc})")
        from camnet.view import rerun_binary

        verify = subprocess.run([rerun_binary(), "rrd", "verify", str(self.run_dir / "recording.rrd")],
                                capture_output=True, text=True, timeout=120)
        if verify.returncode != 0:
            problems.append(f"the recording does not verify: {verify.stderr.strip()[-200:]}")
        self.summary = summary
        return problems

    def fault_free_H(self) -> float:
        """H at the end of a fault-free `camnet sim` of the team that is left (started from where each
        robot of it was added last, a robot brought back from its new start)."""
        from camnet.sim import run_sim

        survivors = self.present()
        robots = {r.id: r.model_dump() for r in self.cfg.robots if r.id in survivors}
        for e in read_events(self.run_dir):
            if e["action"] == "added" and e["robot"] in survivors:
                x, y, z = (float(v) for v in e["detail"].split("(")[1].split(")")[0].split(","))
                robots[e["robot"]] = {"id": e["robot"], "start": [x, y, z]}
        cfg = load_config(self.config, {"events": [], "robots": list(robots.values()), "run.duration_s": 60.0})
        clean = run_sim(cfg, runs_root=self.folder / "fault-free", quiet=True)
        return float(clean["stages"][-1]["H_end"])

    def run(self) -> int:
        print(f"campaign: {self.n_faults} faults, seed {self.seed}, on {self.config} (secured), into {self.folder}/",
              file=sys.stderr, flush=True)
        self.start()
        H_run = H_clean = float("nan")
        self.settled_s = float("nan")
        end_problems: list[str] = ["the campaign stopped before its end"]
        try:
            for k in range(self.n_faults):
                time.sleep(max(0.0, self.t0 + FIRST_S + k * self.spacing_s - time.monotonic()))
                if self.proc.poll() is not None:
                    end_problems = [f"the run ended (exit code {self.proc.returncode}) before fault {k + 1}: "
                                    f"see {self.folder / 'up.log'}"]
                    break
                kind, target = self.choose()
                fault = Fault(round(time.monotonic() - self.t0, 1), kind, target, t_world_s=self.world_t())
                try:
                    fault.effect, expect = self.apply(kind, target)
                except (OSError, KeyError, subprocess.SubprocessError) as err:  # its target gone with the run
                    fault.effect, expect = f"could not be done: {err!r}", set()
                    fault.problems.append(f"the fault's target was already gone ({err!r})")
                self.check(fault, expect)
                self.faults.append(fault)
                print(f"  {k + 1}/{self.n_faults}  t = {fault.t_wall_s:5.1f} s  {kind:<13} {fault.effect}"
                      + (f"  PROBLEMS: {fault.problems}" if fault.problems else "  ok"), file=sys.stderr, flush=True)
            else:
                self.settled_s = self.wall_s - (time.monotonic() - self.t0)  # from the last check to the end
                # the fault-free run of the team that is left, in virtual time while the real one settles
                with ThreadPoolExecutor(1) as pool:
                    clean = pool.submit(self.fault_free_H)
                    end_problems = self.finish() + self.who_left()
                    H_clean = clean.result()
                H_run = float(self.summary["stages"][-1]["H_end"])
                if abs(H_run / H_clean - 1) > 0.05:
                    end_problems.append(f"the team left settled at H {H_run:.4e}, a fault-free run of it at "
                                        f"{H_clean:.4e} ({H_run / H_clean - 1:+.1%})")
        finally:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
                self.proc.wait(timeout=30)
        report = {"config": str(self.config), "seed": self.seed, "run_id": self.run_dir.name,
                  "faults": [asdict(f) for f in self.faults], "end_problems": end_problems,
                  "H_end": H_run, "H_fault_free": H_clean, "survivors": self.present(),
                  "spacing_s": self.spacing_s, "settled_s": round(self.settled_s, 1),
                  "collateral": sum(any("died" in p for p in f.problems) for f in self.faults),
                  "spoofs_taking_effect": sum("spoof reached" in " ".join(f.problems) for f in self.faults)}
        (self.folder / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        lines = [f"# Fault campaign, seed {self.seed}: {len(self.faults)} faults on {self.config}", "",
                 "| t [s wall] | t [s world] | fault | target | effect | problems |", "|---|---|---|---|---|---|"]
        lines += [f"| {f.t_wall_s} | {'' if f.t_world_s is None else f'{f.t_world_s:.1f}'} | {f.kind} | {f.target} | "
                  f"{f.effect} | {'; '.join(f.problems) or 'none'} |" for f in self.faults]
        lines += ["", f"At the end: H {H_run:.4e}, a fault-free run of the same team {H_clean:.4e} "
                      f"({H_run / H_clean - 1:+.2%}), after {self.settled_s:.0f} s of wall time without a fault; "
                      f"survivors {', '.join(self.present())}; "
                      + ("; ".join(end_problems) if end_problems else "no problems")]
        (self.folder / "report.md").write_text("\n".join(lines) + "\n")
        try:
            self.plot(H_clean)
        except (OSError, ValueError) as err:
            print(f"campaign: campaign.png not drawn ({err})", file=sys.stderr)
        bad = sum(bool(f.problems) for f in self.faults) + len(end_problems)
        print(f"campaign: {len(self.faults)} faults, {bad} with problems; H {H_run / H_clean - 1:+.2%} against a "
              f"fault-free run; report {self.folder / 'report.md'}")
        return 1 if bad else 0


    def plot(self, H_clean: float) -> Path:
        """campaign.png: the run's H and team size over world time, a line at each fault."""
        from camnet.runtime.plots import plt, save

        rows = read_metrics(self.run_dir)
        H = [(t, v) for t, src, m, v in rows if src == "world" and m == "H"]
        n = [(t, v) for t, src, m, v in rows if src == "world" and m == "n_robots"]
        fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, height_ratios=(3, 1))
        if H:
            top.plot(*zip(*H), color="k", lw=1.0, label="H (6), the run")
        if H_clean == H_clean:  # not NaN
            top.axhline(H_clean, color="0.5", ls="--", lw=1.0, label="fault-free run of the team left, at its end")
        if n:
            bottom.step(*zip(*n), where="post", color="k", lw=1.0, label="robots in the world")
        colours = dict(zip(KINDS, plt.get_cmap("tab20").colors, strict=False))
        for f in self.faults:
            t_world = f.t_world_s if f.t_world_s is not None else f.t_wall_s * self.cfg.run.time_scale
            for ax in (top, bottom):
                ax.axvline(t_world, color=colours[f.kind], lw=1.2, alpha=0.8,
                           label=f.kind if ax is top else None)
        handles, labels = top.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        top.legend(unique.values(), unique.keys(), fontsize=7, ncol=4, loc="upper right")
        bottom.legend(fontsize=7, loc="lower left")
        top.set_ylabel("H [m^2]")
        bottom.set_ylabel("robots [count]")
        bottom.set_xlabel("world time [s]")
        top.set_title(f"Fault campaign, seed {self.seed}: {len(self.faults)} faults on {self.config.name} "
                      "(lines: the faults)")
        return save(fig, self.folder / "campaign.png")


def run_campaign(config: Path, faults: int, seed: int, runs_root: Path, *, spacing_s: float = SPACING_S,
                 settle_s: float = SETTLE_S) -> int:
    return Campaign(config, faults, seed, runs_root, spacing_s=spacing_s, settle_s=settle_s).run()
