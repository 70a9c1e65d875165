"""`camnet up`: start a run's processes, supervise them, stop them all.

Order: the Zenoh router, then the monitor, one agent per robot, the
scenario's SITL vehicle endpoints and the world (each a fresh `python -m`
subprocess with its own Zenoh session; `camnet.roles`). The launcher
opens its own session once the router is up, before the other processes
start, so it hears the world's first notices. It
executes kill/freeze requests (from [[events]] or `camnet inject`), reports a
process that dies unexpectedly with its exit code and last log lines, and on
the end of the world clock, Ctrl-C or SIGTERM stops every process within 5 s.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from camnet import __version__, registry
from camnet.mesh import wire
from camnet.report import report
from camnet.runtime.bus import (
    Keys,
    endpoint_host_port,
    first_free_port,
    free_loopback_endpoint,
    free_loopback_port,
    loopback_port_free,
    session_config,
)
from camnet.runtime.config import Team
from camnet.runtime.pace import Pace
from camnet.runtime.proc import LAUNCHER_PID_ENV, NOTE, say, stop_event, subscribe_into
from camnet.runtime.runfolder import create_run_dir, new_run_id, provenance
from camnet.runtime.scenario import Scenario

STOP_GRACE_S = 1.5  # per group; three groups stay inside the 5 s bound
PROGRESS_S = 10.0  # how often the terminal hears how the run goes [s wall]


ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@dataclass
class Child:
    name: str
    role: str
    proc: subprocess.Popen[bytes]
    log_path: Path
    frozen: bool = False
    expected_exit: bool = False
    reported: bool = False

    def tail(self, n: int = 8) -> str:
        """The last lines of its log, terminal colour codes (Rerun's) taken out."""
        try:
            lines = ANSI_ESCAPE.sub("", self.log_path.read_text(errors="replace")).splitlines()[-n:]
        except OSError:
            return "(no log)"
        return "\n".join("    " + line for line in lines)


@dataclass
class Launcher:
    cfg: Team
    scenario: Scenario
    run_id: str
    run_dir: Path
    endpoint: str
    viewer: bool = False
    web_port: int | None = None
    grpc_port: int | None = None  # the live recording's port for the viewers (None: a free one)
    children: dict[str, Child] = field(default_factory=dict)
    joined: set[tuple[str, int]] = field(default_factory=set)  # (robot, roster version) spawned for
    origin: dict[str, object] = field(default_factory=dict)  # run.json's provenance, computed once

    def spawn(self, name: str, role: str, module: str, *args: str, zenoh: bool = True) -> Child:
        """`python -m module [--run-id R --endpoint E] args`, its output in logs/<name>.log."""
        log_path = self.run_dir / "logs" / f"{name.replace(' ', '_')}.log"
        fh = log_path.open("ab")  # a robot added again after it left appends to its log
        run_args = ["--run-id", self.run_id, "--endpoint", self.endpoint] if zenoh else []
        cmd = [sys.executable, "-m", module, *run_args, *args]
        env = {**os.environ, LAUNCHER_PID_ENV: str(os.getpid())}
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        fh.close()
        child = Child(name, role, proc, log_path)
        self.children[name] = child
        return child

    def viewer_ports(self) -> int:
        """The live recording's gRPC port (`--grpc-port`, else a free one),
        and the web viewer's port: `--web-port` or, where that is taken, the
        next free one, said so before any URL is printed."""
        if self.grpc_port is not None and not loopback_port_free(self.grpc_port):
            raise RuntimeError(f"--grpc-port {self.grpc_port} is taken on 127.0.0.1: give another, or leave it out "
                               "for a free one")
        grpc_port = self.grpc_port if self.grpc_port is not None else free_loopback_port()
        if self.web_port is not None:
            port = first_free_port(self.web_port)
            if port is None or port == grpc_port:
                raise RuntimeError(f"--web-port {self.web_port} and the 19 ports after it are taken on 127.0.0.1: "
                                   "give a free one with --web-port")
            if port != self.web_port:
                say(f"web port {self.web_port} is taken on 127.0.0.1: using {port}", NOTE)
                self.web_port = port
        return grpc_port

    def spawn_web_viewer(self, grpc_port: int) -> None:
        """The Rerun binary itself (not its Python wrapper, which would leave
        it behind when terminated) serving the web viewer on 127.0.0.1."""
        from camnet.view import viewer_url, web_viewer_command

        assert self.web_port is not None
        source = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        log_path = self.run_dir / "logs" / "web_viewer.log"
        with log_path.open("wb") as fh:
            proc = subprocess.Popen(web_viewer_command(source, web_port=self.web_port),
                                    stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.children["web_viewer"] = Child("web_viewer", "viewer", proc, log_path)
        say(f"web viewer: open {viewer_url(self.web_port, grpc_port)}", NOTE)
        say(f"  from another machine: ssh -N -L {self.web_port}:127.0.0.1:{self.web_port} "
            f"-L {grpc_port}:127.0.0.1:{grpc_port} THIS_HOST, then open the same URL there", NOTE)

    def spawn_native_viewer(self, grpc_port: int) -> None:
        """The desktop viewer on the live recording, where a display exists.
        It is the user's window: started in a session of its own, it stays
        open after the run so the recording can still be explored."""
        from camnet.view import has_display, native_viewer_command

        if not has_display():
            say("--viewer: no display here (DISPLAY is unset); use --web, or camnet view after the run",
                logging.WARNING)
            return
        with (self.run_dir / "logs" / "native_viewer.log").open("wb") as fh:
            proc = subprocess.Popen(native_viewer_command(f"rerun+http://127.0.0.1:{grpc_port}/proxy"),
                                    stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    start_new_session=True)
        say(f"native viewer: pid {proc.pid} (stays open after the run)")

    def start_router(self) -> None:
        """The run's router, unless one already listens on its endpoint."""
        if self.cfg.zenoh.router_endpoint and port_open(self.endpoint):
            say(f"using the router already listening on {self.endpoint}")
        else:
            self.spawn("router", "router", "camnet.router", "--lease-ms", str(self.cfg.zenoh.lease_ms))
            wait_for_port(self.endpoint, timeout_s=10.0, proc=self.children["router"].proc)

    def start(self) -> None:
        """The run's processes: monitor, viewers, agents, vehicle endpoints, world."""
        cfgp = str(self.run_dir / "config.toml")
        mon_args = ["--config", cfgp, "--run-dir", str(self.run_dir)]
        grpc_port = None
        if self.web_port is not None or self.viewer:
            grpc_port = self.viewer_ports()
            mon_args += ["--grpc-port", str(grpc_port)]
        self.spawn("monitor", "monitor", "camnet.roles", "monitor", *mon_args)
        if grpc_port is not None and self.web_port is not None:
            self.spawn_web_viewer(grpc_port)
        if grpc_port is not None and self.viewer:
            self.spawn_native_viewer(grpc_port)
        for rid in self.cfg.roster:
            self.spawn(f"agent-{rid}", "agent", "camnet.roles", "agent", "--config", cfgp, "--robot", rid)
        urls = self.spawn_vehicles()
        self.spawn("world", "world", "camnet.roles", "world", "--config", cfgp,
                   *[arg for rid, url in urls.items() for arg in ("--vehicle-url", f"{rid}={url}")])
        self.write_info()

    def spawn_vehicles(self) -> dict[str, str]:
        """The scenario's SITL quadrotor endpoints (`Scenario.endpoints`), each
        on a free loopback port (reported in a port file), its clock at the
        run's time scale; their URLs by robot."""
        pending = {}
        endpoints = self.scenario.endpoints(self.cfg)
        if endpoints:
            (self.run_dir / "vehicles").mkdir(exist_ok=True)
        for ep in endpoints:
            port_file = self.run_dir / "vehicles" / f"{ep.robot}.port"
            params = [arg for name, value in ep.params.items() for arg in ("--param", f"{name}={value:.1f}")]
            self.spawn(f"vehicle-{ep.robot}", "vehicle", "camnet.vehicle_links.sitl_quad",
                       "--listen", "tcp:127.0.0.1:0", "--port-file", str(port_file), "--sysid", str(ep.sysid),
                       "--speedup", str(self.cfg.run.time_scale), *params, zenoh=False)
            pending[ep.robot] = port_file
        urls = {}
        deadline = time.monotonic() + 15.0
        for rid, port_file in pending.items():
            child = self.children[f"vehicle-{rid}"]
            while not port_file.exists():
                if child.proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the SITL endpoint of {rid} did not start:\n{child.tail()}")
                time.sleep(0.05)
            urls[rid] = port_file.read_text().strip()
        if urls:
            say("SITL endpoints: " + ", ".join(f"{r} {u}" for r, u in urls.items()))
        return urls

    def spawn_joined(self, members: list[tuple[int, str, int, str]], publish_event) -> None:  # type: ignore[no-untyped-def]
        """An agent process for each robot the world's roster says joined
        during the run (joined > 0) that has none yet. Keyed by (robot,
        joined): a robot that was killed is not brought back, one that left
        and was added again gets a new process."""
        for _, robot, joined, controls in members:
            if joined == 0 or (robot, joined) in self.joined:
                continue
            self.joined.add((robot, joined))
            old = self.children.get(f"agent-{robot}")
            if old is not None and old.proc.poll() is None:
                # the robot's previous process, leaving or frozen: it must not act for the new one
                old.expected_exit = True
                old.proc.send_signal(signal.SIGCONT)
                old.proc.kill()
                old.proc.wait()
            self.check_children(publish_event)  # report the old process before its entry is replaced
            args = ["--config", str(self.run_dir / "config.toml"), "--robot", robot, "--joined", str(joined)]
            child = self.spawn(f"agent-{robot}", "agent", "camnet.roles", "agent", *args, *(
                ["--controls", controls] if controls else []))
            say(f"{robot} joined: agent process pid {child.proc.pid}")
            self.write_info()

    def write_info(self) -> None:
        self.origin = self.origin or provenance(self.run_dir, __version__)
        info = {
            "run_id": self.run_id,
            "mode": "up",
            "endpoint": self.endpoint,
            "launcher_pid": os.getpid(),
            "pids": {n: c.proc.pid for n, c in self.children.items()},
            **self.origin,
        }
        (self.run_dir / "run.json").write_text(json.dumps(info, indent=2) + "\n")

    def signal_robot(self, robot: str, action: str) -> tuple[bool, str]:
        """Kill or freeze a robot's agent: whether it was done, and what was done or why not."""
        child = self.children.get(f"agent-{robot}")
        if child is None or child.proc.poll() is not None:
            running = sorted(c.name.removeprefix("agent-") for c in self.children.values()
                             if c.role == "agent" and c.proc.poll() is None)
            return False, f"no running agent process for robot {robot!r} (running: {', '.join(running) or 'none'})"
        if action == "kill":
            child.expected_exit = True
            child.proc.send_signal(signal.SIGKILL)
            return True, f"killed pid {child.proc.pid}"
        if child.frozen:
            return False, f"{robot}'s agent (pid {child.proc.pid}) is frozen already"
        child.frozen = True
        child.proc.send_signal(signal.SIGSTOP)
        return True, f"froze pid {child.proc.pid} (SIGSTOP)"

    def check_children(self, publish_event) -> list[Child]:  # type: ignore[no-untyped-def]
        """Report children that exited; return those whose exit ends the run."""
        fatal = []
        for child in self.children.values():
            rc = child.proc.poll()
            if rc is None or child.reported:
                continue
            child.reported = True
            if child.expected_exit or (rc == 0 and child.role in ("agent", "world")):
                continue  # an agent removed from the world, or the world at the end of its clock
            say(f"{child.name} (pid {child.proc.pid}) exited with code {rc}; last log lines:\n{child.tail()}",
                logging.WARNING)
            publish_event("crashed", child.name, f"exit code {rc}")
            if child.role in ("router", "world", "monitor"):
                fatal.append(child)
            # a vehicle endpoint that dies only loses its robot: the world sees its heartbeat stop
        return fatal

    def stop_all(self) -> None:
        """SIGTERM in dependency order, SIGKILL what outlives the grace period."""
        for child in self.children.values():
            if child.frozen and child.proc.poll() is None:
                child.proc.send_signal(signal.SIGCONT)
        for group in (("world", "agent"), ("vehicle",), ("monitor", "viewer"), ("router",)):
            members = [c for c in self.children.values() if c.role in group and c.proc.poll() is None]
            for c in members:
                c.expected_exit = True
                c.proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_GRACE_S
            for c in members:
                try:
                    c.proc.wait(timeout=max(0.05, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    say(f"{c.name} did not stop within {STOP_GRACE_S:.1f} s: killing it", logging.WARNING)
                    c.proc.kill()
                    c.proc.wait()


def port_open(endpoint: str, timeout_s: float = 0.5) -> bool:
    host, port = endpoint_host_port(endpoint)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def wait_for_port(endpoint: str, *, timeout_s: float, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the Zenoh router exited with code {proc.returncode} before listening")
        if port_open(endpoint, timeout_s=0.2):
            return
        time.sleep(0.05)
    raise RuntimeError(f"the Zenoh router did not listen on {endpoint} within {timeout_s:.0f} s")


def up(cfg: Team, *, runs_root: Path = Path("runs"), viewer: bool = False, web_port: int | None = None,
       grpc_port: int | None = None) -> int:
    """Run the scenario distributed, in real time scaled by run.time_scale."""
    stop = stop_event()
    run_id = new_run_id(cfg.run.name)
    run_dir = create_run_dir(cfg, run_id, runs_root)
    endpoint = cfg.zenoh.router_endpoint or free_loopback_endpoint()
    launcher = Launcher(cfg, registry.of(cfg), run_id, run_dir, endpoint, viewer=viewer, web_port=web_port,
                        grpc_port=grpc_port)
    wall_s = cfg.run.duration_s / cfg.run.time_scale
    say(f"run {run_id}: {len(cfg.roster)} robots, {cfg.run.duration_s:.0f} s of world time "
        f"(about {wall_s:.0f} s wall), router {endpoint}", NOTE)
    rc = 0
    try:
        launcher.start_router()
        rc = supervise(launcher, stop)
    except RuntimeError as err:
        say(f"error: {err}", logging.ERROR)
        rc = 1
    finally:
        launcher.stop_all()
    report(cfg, run_dir)
    return rc


class Supervisor:
    """The launcher's own session once the run's processes are up: it
    carries out kill and freeze requests, starts the agents of robots that
    join, reports how the run goes and what the world does to the team, and
    ends with the world's clock (or a child that the run cannot do without)."""

    def __init__(self, launcher: Launcher, session: zenoh.Session, stop: threading.Event) -> None:
        self.launcher, self.stop = launcher, stop
        keys = Keys(launcher.run_id)
        self.inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue()
        self.drops = wire.DropCounter()
        self.now_s = 0.0  # the latest world time seen
        self.last_progress = time.monotonic()
        self.event_pub = session.declare_publisher(keys.event)
        self.subs = [subscribe_into(session, keys.ctl, self.inbox, "ctl"),
                     subscribe_into(session, keys.event, self.inbox, "event"),
                     subscribe_into(session, keys.world, self.inbox, "world"),
                     subscribe_into(session, keys.roster, self.inbox, "roster")]
        self.ended = False
        self.warmed = False
        cfg = launcher.cfg
        section = getattr(cfg, cfg.scenario, None)
        self.pace = Pace(cfg.run.time_scale, cfg.tick_s,
                         f"{cfg.scenario}.lockstep" if hasattr(section, "lockstep") else None)

    def publish_event(self, action: str, robot: str = "", detail: str = "", request: str = "") -> None:
        self.event_pub.put(wire.encode("event", "launcher", self.now_s, action=action, robot=robot, detail=detail,
                                       request=request))

    # --- messages in, one method per kind ---------------------------------------

    def on_world(self, msg: wire.Message) -> None:
        self.now_s = msg.t_s
        if not self.warmed:  # the clock runs: import the report's plotting now, not in the stop's 5 s
            self.warmed = True
            threading.Thread(target=importlib.import_module, args=("camnet.runtime.plots",), daemon=True,
                             name="warm-report").start()
        for warning in self.pace.observe(time.monotonic(), msg.t_s, msg.body["metrics"]):
            say(warning, logging.WARNING)
        if time.monotonic() - self.last_progress > PROGRESS_S:
            self.last_progress = time.monotonic()
            say(f"t = {self.now_s:6.1f} / {self.launcher.cfg.run.duration_s:.0f} s   "
                + self.launcher.scenario.progress(msg.body["metrics"]))

    def on_roster(self, msg: wire.Message) -> None:
        if msg.src == "world":
            self.launcher.spawn_joined(msg.body["members"], self.publish_event)

    def on_ctl(self, msg: wire.Message) -> None:
        action, robot = msg.body["action"], msg.body["robot"]
        if action in ("kill", "freeze"):
            done, what = self.launcher.signal_robot(robot, action)
            say(f"{action} {robot}: {what}" if done else f"{action} {robot} refused: {what}", NOTE)
            self.publish_event(action if done else "refused", robot, what, msg.body["request"])

    def on_event(self, msg: wire.Message) -> None:
        if msg.src != "world":
            return
        b = msg.body
        if b["action"] in ("left", "added", "refused", "waiting", "vehicle"):  # vehicles: each phase, mode, arming
            say(f"t = {msg.t_s:6.1f} s   {b['robot']} {b['action']} ({b['detail']})",
                logging.INFO if b["action"] == "vehicle" else NOTE)
        elif b["action"] == "end":
            say(f"world clock ended: {b['detail']}", NOTE)
            self.ended = True

    # --- the run ------------------------------------------------------------------

    def run(self) -> int:
        handlers = {"world": self.on_world, "roster": self.on_roster, "ctl": self.on_ctl, "event": self.on_event}
        launcher, rc = self.launcher, 0
        try:
            while not self.stop.is_set() and not self.ended:
                fatal = launcher.check_children(self.publish_event)
                if fatal:
                    say(f"stopping the run: {', '.join(c.name for c in fatal)} is gone", logging.ERROR)
                    rc = 1
                    break
                if launcher.children["world"].proc.poll() == 0:
                    break  # the world finished; its end event may still be in flight
                try:
                    tag, _, data = self.inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                msg = wire.decode(data, self.drops, expect=tag)
                if msg is not None:
                    handlers[tag](msg)
            if self.stop.is_set():
                say("interrupted: stopping every process", NOTE)
            verdict = self.pace.verdict()
            if verdict:
                say(verdict, logging.WARNING)
            # at the end of the clock, give agents a moment to exit on their own
            deadline = time.monotonic() + (0.0 if self.stop.is_set() else 1.0)
            while time.monotonic() < deadline and any(
                    c.proc.poll() is None for c in launcher.children.values() if c.role == "agent" and not c.frozen):
                time.sleep(0.05)
            launcher.check_children(self.publish_event)
        finally:
            for sub in self.subs:
                sub.undeclare()
        return rc


def supervise(launcher: Launcher, stop: threading.Event) -> int:
    """Start the run's processes and watch it from the launcher's own session
    until it ends; its exit code. The session subscribes before anything is
    started, so the world's first notices (a vehicle's way to its start, which
    can be over before a late subscriber connects) reach the terminal."""
    conf = session_config(mode="client", endpoint=launcher.endpoint, lease_ms=launcher.cfg.zenoh.lease_ms)
    with zenoh.open(conf) as session:
        supervisor = Supervisor(launcher, session, stop)
        launcher.start()
        say("processes: " + ", ".join(f"{n}={c.proc.pid}" for n, c in launcher.children.items()))
        return supervisor.run()
