"""`camnet up`: start a run's processes, supervise them, stop them all.

Order: the Zenoh router, then the monitor, one agent per robot, the
scenario's SITL vehicle endpoints and the world (each a fresh `python -m`
subprocess with its own Zenoh session; `camnet.roles`), each in a session of
its own, so a Ctrl-C at the terminal reaches the launcher alone and the
processes stop in order. The launcher opens its own session once the router
is up, before the other processes start, so it hears the world's first
notices. It executes kill/freeze requests (from [[events]] or `camnet
inject`), reports a process that dies unexpectedly with its exit code and
last log lines, starts a monitor that died again (its recording goes on in
a part of its own, merged at the end), and on the end of the world clock,
Ctrl-C or SIGTERM stops every process within 5 s. The run folder says how
the run ended (`ended` in run.json and summary.json, and an event).
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from camnet import __version__, registry
from camnet.forkserver import Forked, ForkServer
from camnet.mesh import wire
from camnet.report import part_report, report
from camnet.runtime import security
from camnet.runtime.bus import (
    Keys,
    endpoint_host_port,
    first_free_port,
    free_loopback_endpoint,
    free_loopback_port,
    loopback_port_free,
    session_config,
)
from camnet.runtime.config import ROBOT_ID, Team
from camnet.runtime.pace import Pace
from camnet.runtime.proc import (
    LAUNCHER_PID_ENV,
    NOTE,
    Inbox,
    StatusBar,
    say,
    stop_event,
    subscribe_into,
    terminal_quiet,
    watch_liveliness,
)
from camnet.runtime.runfolder import append_event, create_run_dir, new_run_id, provenance
from camnet.runtime.scenario import Scenario
from camnet.status import PLAIN_EVERY_S, REDRAW_S, Status

STOP_GRACE_S = 1.5  # per group; three groups stay inside the 5 s bound
JOIN_TIMEOUT_S = 120.0  # a host without the world waits this long for the run's router and world [s wall]
MONITOR_RESTARTS = 3  # a monitor that dies is started again, unless it did so this many times within ...
MONITOR_RESTART_WINDOW_S = 60.0  # ... this long [s wall]: then it crash-loops, and the run stops


Proc = subprocess.Popen[bytes] | Forked  # a child process as the launcher handles it


ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@dataclass
class Child:
    name: str
    role: str
    proc: Proc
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


ROLE_NAMES = ("router", "world", "monitor", "agents")
WORLD_WAIT_NOTE_S = 10.0  # a joining host says it is still waiting for the run's world this often [s wall]
WORLD_GONE_S = 60.0  # a joining host whose world has been out of reach this long ends its part [s wall]


@dataclass(frozen=True)
class Placement:
    """Which of a run's processes this host starts (`camnet up --only`):
    the router, the world (with its SITL endpoints), the monitor, and the
    agents of every robot (None) or of the robots named, also when one is
    added again during the run. A host without the world joins the run
    whose world it finds on its router."""

    router: bool = True
    world: bool = True
    monitor: bool = True
    robots: frozenset[str] | None = None

    @classmethod
    def parse(cls, only: str | None) -> Placement:
        """From --only's list, e.g. "world,monitor,router" or "r1,r2,router"; None or "" is everything."""
        if not only:
            return cls()
        items = [item.strip() for item in only.split(",") if item.strip()]
        robots = {item for item in items if item not in ROLE_NAMES}
        bad = sorted(r for r in robots if not re.fullmatch(ROBOT_ID, r))
        if bad or not items:
            raise ValueError(f"--only {only!r}: a list of {', '.join(ROLE_NAMES)} and robot ids, e.g. "
                             "--only world,monitor,router or --only r1,r2")
        return cls("router" in items, "world" in items, "monitor" in items,
                   None if "agents" in items else frozenset(robots))

    def owns(self, robot: str) -> bool:
        """Whether this host runs `robot`'s agent."""
        return self.robots is None or robot in self.robots

    def describe(self) -> str:
        parts = [name for name, here in (("router", self.router), ("world", self.world),
                                         ("monitor", self.monitor)) if here]
        parts.append("every agent" if self.robots is None else
                     f"the agents of {', '.join(sorted(self.robots))}" if self.robots else "no agents")
        return ", ".join(parts)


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
    placement: Placement = field(default_factory=Placement)
    children: dict[str, Child] = field(default_factory=dict)
    joined: set[tuple[str, int]] = field(default_factory=set)  # (robot, roster version) spawned for
    origin: dict[str, object] = field(default_factory=dict)  # run.json's provenance, computed once
    monitor_args: list[str] = field(default_factory=list)
    monitor_part: int = 0  # how many times the monitor was started again
    monitor_restarts: list[float] = field(default_factory=list)  # when, lately [s monotonic]
    ended: dict[str, object] = field(default_factory=dict)  # how the run ended: status, detail, t_s
    fork_agents: bool = True  # agents forked from a fork server (camnet.forkserver), not each its own program
    forks: ForkServer | None = None

    def spawn(self, name: str, role: str, module: str, *args: str, zenoh: bool = True) -> Child:
        """`python -m module [--run-id R --endpoint E] args`, its output in
        logs/<name>.log; an agent forked from the run's fork server
        (camnet.forkserver), which is started with the first."""
        log_path = self.run_dir / "logs" / f"{name.replace(' ', '_')}.log"
        run_args = ["--run-id", self.run_id, "--endpoint", self.endpoint] if zenoh else []
        env = {**os.environ, LAUNCHER_PID_ENV: str(os.getpid())}
        proc: Proc
        if role == "agent" and module == "camnet.roles" and self.fork_agents:
            proc = self.fork_server(env).spawn([*run_args, *args], log_path)
        else:
            fh = log_path.open("ab")  # a robot added again after it left appends to its log
            proc = subprocess.Popen([sys.executable, "-m", module, *run_args, *args], stdout=fh,
                                    stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                    process_group=0)  # the terminal's Ctrl-C is the launcher's to act on
            fh.close()
        child = Child(name, role, proc, log_path)
        self.children[name] = child
        return child

    def fork_server(self, env: dict[str, str]) -> ForkServer:
        """The run's fork server, started (again, where it died) when an agent is to be started. Agents do
        small linear algebra: one BLAS thread each, unless the environment says otherwise (and a server
        that forks holds no BLAS threads of its own)."""
        if self.forks is None or not self.forks.alive():
            env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **env}
            self.forks = ForkServer(self.run_dir / "logs" / "forkserver.log", env)
            proc = self.forks.start()
            self.children["forkserver"] = Child("forkserver", "forkserver", proc, self.forks.log_path)
        return self.forks

    def adopt(self, run_id: str) -> None:
        """A joining host has found its run: its folder takes the run's id
        (with -2, -3, ... where a folder of that name is here already, as when
        two parts of one run share a disk)."""
        self.run_id = run_id
        target = self.run_dir.parent / run_id
        n = 1
        while target.exists():
            n += 1
            target = self.run_dir.parent / f"{run_id}-{n}"
        self.run_dir.rename(target)
        for child in self.children.values():
            child.log_path = target / child.log_path.relative_to(self.run_dir)
        self.run_dir = target
        say(f"joined run {run_id}: run folder {target}", NOTE)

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
        """The run's router, unless one already listens on its endpoint; a
        secured run's with the credentials and access-control list made for it.
        A host whose --only leaves the router out waits for the one it names."""
        if not self.placement.router:
            say(f"this host starts no router (--only): waiting for the run's at {self.endpoint}")
            wait_for_port(self.endpoint, timeout_s=JOIN_TIMEOUT_S, proc=None)
            return
        secured = []
        if self.cfg.secured:
            tls_host = endpoint_host_port(self.endpoint)[0] if self.cfg.tls else None
            own = Path(self.cfg.security.certificates) if self.cfg.security.certificates else None
            folder = security.provision(self.run_dir, self.cfg.credentialed_ids, tls_host, own)
            acl = security.access_control(self.run_id, self.cfg.credentialed_ids)
            (folder / "acl.json").write_text(json.dumps(acl, indent=1))
            secured = ["--secrets", str(folder)]
            if self.placement != Placement():
                say(f"other hosts join with a copy of {folder}/ (camnet up CONFIG --only r1,r2 --secrets COPY); "
                    "it holds every password of the run: copy it over SSH, and delete it after", NOTE)
            say(f"secured run: credentials for {len(self.cfg.credentialed_ids)} robots, the world, the monitor and "
                "the operator; a process without them cannot join"
                + (f"; TLS links, with the certificates of {own}" if tls_host and own else
                   "; TLS links, with a certificate authority made for this run" if tls_host else ""), NOTE)
        if self.cfg.zenoh.router_endpoint and port_open(self.endpoint):
            if secured:
                raise RuntimeError(f"a router already listens on {self.endpoint}, and a secured run needs the one "
                                   "it starts itself (with this run's credentials): stop it, or set "
                                   "security.mode = \"off\"")
            say(f"using the router already listening on {self.endpoint}")
        else:
            peers = [arg for peer in self.cfg.zenoh.connect for arg in (  # camnet's TLS: over tls/, as its endpoint
                "--connect", "tls/" + peer.partition("/")[2] if self.cfg.tls else peer)]
            zfile = ["--zenoh-config", self.cfg.zenoh.config_file] if self.cfg.zenoh.config_file else []
            self.spawn("router", "router", "camnet.router", "--lease-ms", str(self.cfg.zenoh.lease_ms), *secured,
                       *peers, *zfile)
            wait_for_port(self.endpoint, timeout_s=10.0, proc=self.children["router"].proc)

    def start(self) -> None:
        """The run's processes: monitor, viewers, agents, vehicle endpoints, world."""
        cfgp = str(self.run_dir / "config.toml")
        mon_args = ["--config", cfgp, "--run-dir", str(self.run_dir)]
        grpc_port = None
        if self.web_port is not None or self.viewer:
            grpc_port = self.viewer_ports()
            mon_args += ["--grpc-port", str(grpc_port)]
        self.monitor_args = mon_args
        here = self.placement
        if here.monitor:
            self.spawn("monitor", "monitor", "camnet.roles", "monitor", *mon_args)
            if grpc_port is not None and self.web_port is not None:
                self.spawn_web_viewer(grpc_port)
            if grpc_port is not None and self.viewer:
                self.spawn_native_viewer(grpc_port)
        for rid in self.cfg.roster:
            if here.owns(rid):
                self.spawn(f"agent-{rid}", "agent", "camnet.roles", "agent", "--config", cfgp, "--robot", rid)
        if here.world:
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
            if joined == 0 or (robot, joined) in self.joined or not self.placement.owns(robot):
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
            try:
                child = self.spawn(f"agent-{robot}", "agent", "camnet.roles", "agent", *args, *(
                    ["--controls", controls] if controls else []))
            except (RuntimeError, OSError) as err:  # the fork server gone or stuck: this robot only
                say(f"{robot} joined but its agent could not be started: {err}", logging.WARNING)
                publish_event("crashed", f"agent-{robot}", f"not started: {err}")
                continue
            say(f"{robot} joined: agent process pid {child.proc.pid}")
            self.write_info()

    def restart_monitor(self, gone: Child, t_s: float) -> bool:
        """Start the monitor again after it died, recording to a part of its
        own (merged into recording.rrd at the end); the crash and the restart
        go into events.jsonl from here, as no monitor heard them. False when
        it was started again MONITOR_RESTARTS times within the last
        MONITOR_RESTART_WINDOW_S (a crash loop: a monitor that cannot run)."""
        why = f"exit code {gone.proc.returncode}"
        append_event(self.run_dir, t_s, "launcher", "crashed", "monitor", why)
        now = time.monotonic()
        recent = [t for t in self.monitor_restarts if now - t < MONITOR_RESTART_WINDOW_S]
        if len(recent) >= MONITOR_RESTARTS:
            say(f"the monitor died {len(recent) + 1} times within {MONITOR_RESTART_WINDOW_S:.0f} s: not started "
                "again", logging.ERROR)
            return False
        self.monitor_restarts = [*recent, now]
        self.monitor_part += 1
        child = self.spawn("monitor", "monitor", "camnet.roles", "monitor", *self.monitor_args,
                           "--part", str(self.monitor_part))
        detail = f"started again as pid {child.proc.pid}, recording to recording.part{self.monitor_part}.rrd"
        append_event(self.run_dir, t_s, "launcher", "restarted", "monitor", detail)
        say(f"monitor {detail}", logging.WARNING)
        self.write_info()
        return True

    def write_info(self) -> None:
        self.origin = self.origin or provenance(self.run_dir, __version__)
        info = {
            "run_id": self.run_id,
            "mode": "up",
            "endpoint": self.endpoint,
            **({} if self.placement == Placement() else {"only": self.placement.describe()}),
            "launcher_pid": os.getpid(),
            "pids": {n: c.proc.pid for n, c in self.children.items()},
            **self.origin,
            **({"ended": self.ended} if self.ended else {}),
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
        if self.forks is not None:
            self.forks.close()  # it ends once its agents have
        for group in (("world", "agent"), ("vehicle", "forkserver"), ("monitor", "viewer"), ("router",)):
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


def wait_for_port(endpoint: str, *, timeout_s: float, proc: subprocess.Popen[bytes] | None) -> None:
    """Until a router listens on `endpoint` (`proc`, the one just started, or another host's)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the Zenoh router exited with code {proc.returncode} before listening")
        if port_open(endpoint, timeout_s=0.2):
            return
        time.sleep(0.05)
    raise RuntimeError(f"the Zenoh router did not listen on {endpoint} within {timeout_s:.0f} s")


def find_run(session: zenoh.Session, endpoint: str, run_id: str, stop: threading.Event) -> str:
    """The id of the run whose world this host's router reaches (`run_id`
    where given), waiting for it up to JOIN_TIMEOUT_S: a joining host may
    start before the world's."""
    start = time.monotonic()
    noted = start
    while not stop.is_set():
        ids = set()
        for reply in session.liveliness().get(Keys(run_id or "*").alive("world"), timeout=1.0):
            if reply.ok is not None:
                ids.add(str(reply.ok.key_expr).split("/")[1])
        if run_id in ids or (not run_id and len(ids) == 1):
            return run_id or ids.pop()
        if not run_id and len(ids) > 1:
            raise RuntimeError(f"the router at {endpoint} serves several runs ({', '.join(sorted(ids))}): "
                               "give the one to join with --run-id")
        now = time.monotonic()
        if now - start > JOIN_TIMEOUT_S:
            raise RuntimeError(f"no world of {'run ' + run_id if run_id else 'a run'} on {endpoint} after "
                               f"{JOIN_TIMEOUT_S:.0f} s: start the host with --only world first (or check the "
                               "routers' zenoh.connect)")
        if now - noted > WORLD_WAIT_NOTE_S:
            noted = now
            say(f"waiting for {'run ' + run_id if run_id else 'a run'}'s world on {endpoint} "
                f"({now - start:.0f} s of at most {JOIN_TIMEOUT_S:.0f} s)")
        stop.wait(0.2)
    raise RuntimeError("interrupted while waiting for the run's world")


def check_config(session: zenoh.Session, cfg: Team, run_id: str, stop: threading.Event) -> None:
    """Refuse to join a run whose world has another config (its roster
    carries the digest of everything but [zenoh] and [security])."""
    drops = wire.DropCounter()
    inbox = Inbox(drops)
    sub = subscribe_into(session, Keys(run_id).roster, inbox, "roster")
    try:
        deadline = time.monotonic() + 5.0
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                msg = wire.decode(inbox.get(timeout=0.5)[2], drops, expect="roster")
            except queue.Empty:
                continue
            if msg is None or msg.src != "world":
                continue
            theirs = msg.body["config"]
            if theirs and theirs != cfg.digest():
                raise RuntimeError(f"run {run_id}'s world has another config (digest {theirs}, this host's "
                                   f"{cfg.digest()}): give every host the same config file and --set values "
                                   "(only [zenoh] and [security] may differ)")
            return
        raise RuntimeError(f"run {run_id}'s world sent no roster within 5 s")
    finally:
        sub.undeclare()


def up(cfg: Team, *, runs_root: Path = Path("runs"), viewer: bool = False, web_port: int | None = None,
       grpc_port: int | None = None, only: str | None = None, run_id: str = "", secrets: Path | None = None) -> int:
    """Run the scenario distributed, in real time scaled by run.time_scale:
    every process here, or (`only`) this host's part of a run across hosts
    (a part without the world joins the run, `run_id` or the one its router
    reaches; a secured run's, the one whose `secrets` were copied here)."""
    placement = Placement.parse(only)
    strangers = sorted((placement.robots or set()) - set(cfg.credentialed_ids))
    if strangers:
        say(f"--only names {', '.join(strangers)}, not in this config's team (its roster, [[events]] adds, "
            "security.spare_ids): an agent runs for it only if it is added during the run", logging.WARNING)
    if not placement.router and not cfg.zenoh.router_endpoint:
        raise ValueError("--only without router: set zenoh.router_endpoint to the router this host's processes "
                         "reach (another host's, or one of this host's own), e.g. --set "
                         "zenoh.router_endpoint=tcp/10.0.0.1:7447")
    joining = not placement.world
    if joining and cfg.secured and (secrets is None or placement.router):
        raise ValueError("this run is secured by camnet (security.mode; on by default where a run's links leave "
                         "the host), with credentials made on the world's host for each run: copy that run's "
                         "runs/<run id>/secrets/ here, give it with --secrets, and leave router out of --only "
                         "(this host's processes connect to the run's router itself). Or give every host a "
                         "zenoh.config_file with your own user/password and TLS, and a router each "
                         "(docs/deployment.md)")
    if (run_id or secrets) and not joining:
        raise ValueError("--run-id and --secrets are for a host that joins a run (--only without world)")
    if secrets is not None and not cfg.secured:
        raise ValueError("--secrets: this host's config does not secure the run (security.mode, zenoh.router_endpoint)")
    stop = stop_event()
    run_id = run_id if joining else new_run_id(cfg.run.name)
    # a joining host's folder takes the run's id once the run is found (Launcher.adopt)
    run_dir = create_run_dir(cfg, new_run_id(cfg.run.name + "-joining") if joining else run_id, runs_root)
    if secrets is not None:
        needed = [security.OPERATOR, *(security.agent_identity(r) for r in cfg.credentialed_ids
                                       if placement.owns(r))]
        try:
            found = security.adopt_copy(secrets, run_dir, needed, cfg.tls)
        except ValueError:
            shutil.rmtree(run_dir)
            raise
        if run_id and run_id != found:
            shutil.rmtree(run_dir)
            raise ValueError(f"--secrets {secrets} opens run {found}, not {run_id}")
        run_id = found
    endpoint = cfg.zenoh.router_endpoint or free_loopback_endpoint()
    if cfg.tls:  # the same address, over TLS (runtime/security.py)
        endpoint = "tls/" + endpoint.partition("/")[2]
    launcher = Launcher(cfg, registry.of(cfg), run_id, run_dir, endpoint, viewer=viewer, web_port=web_port,
                        grpc_port=grpc_port, placement=placement)
    wall_s = cfg.run.duration_s / cfg.run.time_scale
    if joining:
        say(f"joining {'run ' + run_id if run_id else 'the run'} on router {endpoint}: this host runs "
            f"{placement.describe()}", NOTE)
    else:
        say(f"run {run_id}: {len(cfg.roster)} robots, {cfg.run.duration_s:.0f} s of world time "
            f"(about {wall_s:.0f} s wall), router {endpoint}"
            + ("" if placement == Placement() else f"; this host runs {placement.describe()}"), NOTE)
    if cfg.beyond_loopback and cfg.zenoh.config_file and placement.router:
        say(f"the router listens on {endpoint} with the Zenoh settings of {cfg.zenoh.config_file}: whoever "
            "reaches it may join unless that file sets user/password (and TLS)", logging.WARNING)
    rc = 0
    try:
        launcher.start_router()
        rc = supervise(launcher, stop)
    except RuntimeError as err:
        say(f"error: {err}", logging.ERROR)
        launcher.ended = {"status": "failed", "detail": str(err).splitlines()[0]}
        rc = 1
    finally:
        launcher.stop_all()
        run_dir = launcher.run_dir  # a joining host's, named after the run it joined
        security.forget(run_dir)  # the router is gone: the credentials open nothing now
        monitor = launcher.children.get("monitor")
        clean = monitor is not None and monitor.proc.returncode == 0
        ended = launcher.ended or {"status": "interrupted", "detail": "the launcher stopped"}
        ended.setdefault("t_s", 0.0)
        launcher.ended = ended
        append_event(run_dir, float(ended["t_s"]), "launcher", "ended", "", f"{ended['status']}: {ended['detail']}")
        launcher.write_info()
        if monitor is not None:
            from camnet.monitor import finish_recording  # rerun's import, only where a recording was made

            note = finish_recording(run_dir, launcher.monitor_part, repair=not clean)
            if note:
                say(note, NOTE)
    if placement.monitor:
        report(cfg, run_dir, ended=ended)
    else:
        part_report(run_dir, launcher.run_id, placement.describe(), ended)
    return rc


class Supervisor:
    """The launcher's own session once the run's processes are up: it
    carries out kill and freeze requests, starts the agents of robots that
    join, keeps the terminal's status line (`camnet.status`) and says what
    the world does to the team and when the run falls behind, and ends with
    the world's clock (or a child that the run cannot do without)."""

    def __init__(self, launcher: Launcher, session: zenoh.Session, stop: threading.Event) -> None:
        self.launcher, self.stop = launcher, stop
        keys = Keys(launcher.run_id)
        self.drops = wire.DropCounter()
        self.inbox = Inbox(self.drops)
        self.now_s = 0.0  # the latest world time seen
        self.event_pub = session.declare_publisher(keys.event)
        self.subs = [subscribe_into(session, keys.ctl, self.inbox, "ctl"),
                     subscribe_into(session, keys.event, self.inbox, "event"),
                     subscribe_into(session, keys.world, self.inbox, "world"),
                     subscribe_into(session, keys.roster, self.inbox, "roster"),
                     subscribe_into(session, keys.telemetry_all, self.inbox, "telemetry")]
        if not launcher.placement.world:  # a joining host: its world is another host's
            self.subs.append(watch_liveliness(session, keys.alive("world"), self.inbox))
        self.world_gone_since: float | None = None  # [s monotonic] a joining host's world out of reach since
        self.clock_ended = False
        self.warmed = False
        cfg = launcher.cfg
        section = getattr(cfg, cfg.scenario, None)
        slot_s = cfg.mesh.slot_entries(cfg.n_slots) * cfg.mesh.entry_airtime_s
        self.pace = Pace(cfg.run.time_scale, cfg.tick_s,
                         f"{cfg.scenario}.lockstep" if hasattr(section, "lockstep") else None, slot_s)
        self.status = Status(cfg.run.duration_s, cfg.run.time_scale, launcher.scenario.progress, self.pace)
        self.bar: StatusBar | None = None  # on a terminal, the status redrawn in place
        self.shown = 0.0  # the wall time the status was last shown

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
        self.status.on_world(time.monotonic(), msg.t_s, msg.body["metrics"])
        for warning in self.pace.observe(time.monotonic(), msg.t_s, msg.body["metrics"]):
            say(warning, logging.WARNING)

    def on_telemetry(self, msg: wire.Message) -> None:
        values = msg.body["values"]
        sent, missed = values.get("frames_sent"), values.get("missed_slots")
        if isinstance(sent, float) and isinstance(missed, float):
            self.pace.slots(msg.src, sent, missed)

    def show_status(self) -> None:
        """The status line: redrawn on a terminal, every PLAIN_EVERY_S in a pipe."""
        now = time.monotonic()
        if now - self.shown < (REDRAW_S if self.bar else PLAIN_EVERY_S):
            return
        self.shown = now
        if self.bar:
            self.bar.show(self.status.line(now))
        else:
            say(self.status.line(now))

    def on_roster(self, msg: wire.Message) -> None:
        if msg.src == "world":
            self.launcher.spawn_joined(msg.body["members"], self.publish_event)

    def on_ctl(self, msg: wire.Message) -> None:
        action, robot = msg.body["action"], msg.body["robot"]
        if action in ("kill", "freeze") and self.launcher.placement.owns(robot):  # its own host's to answer
            done, what = self.launcher.signal_robot(robot, action)
            say(f"{action} {robot}: {what}" if done else f"{action} {robot} refused: {what}", NOTE)
            self.publish_event(action if done else "refused", robot, what, msg.body["request"])

    def on_world_token(self, up: bool) -> None:
        """A joining host: the world's liveliness token, which goes with the link to the world's host."""
        if up and self.world_gone_since is not None:
            say(f"the world is back after {time.monotonic() - self.world_gone_since:.1f} s", NOTE)
            self.world_gone_since = None
        elif not up and self.world_gone_since is None:
            self.world_gone_since = time.monotonic()
            say(f"t = {self.now_s:6.1f} s   the world is out of reach (its host, or the link to it): this host's "
                f"agents keep going; its part ends if the world stays gone {WORLD_GONE_S:.0f} s", logging.WARNING)

    def on_event(self, msg: wire.Message) -> None:
        if msg.src != "world":
            return
        b = msg.body
        if b["action"] in ("left", "added", "refused", "waiting", "absent", "vehicle"):  # vehicles: each phase...
            if b["action"] == "vehicle":
                self.status.on_vehicle(b["robot"], b["detail"])
            say(f"t = {msg.t_s:6.1f} s   {b['robot']} {b['action']} ({b['detail']})",
                logging.INFO if b["action"] == "vehicle" else NOTE)
        elif b["action"] == "end":
            say(f"world clock ended: {b['detail']}", NOTE)
            self.clock_ended = True

    # --- the run ------------------------------------------------------------------

    def drain(self, handlers: dict[str, Any], quiet_s: float = 0.3, limit_s: float = 2.0) -> None:
        """After the world's end: what it published last and is still queued
        (its final metrics, the agents' last telemetry), so the status and
        the verdict count the whole run as the run folder does."""
        deadline = time.monotonic() + limit_s
        while time.monotonic() < deadline:
            try:
                tag, _, data = self.inbox.get(timeout=quiet_s)
            except queue.Empty:
                return
            if tag == "alive":
                continue
            msg = wire.decode(data, self.drops, expect=tag)
            if msg is not None:
                handlers[tag](msg)

    def run(self) -> int:
        handlers = {"world": self.on_world, "roster": self.on_roster, "ctl": self.on_ctl, "event": self.on_event,
                    "telemetry": self.on_telemetry}
        launcher, rc = self.launcher, 0
        self.shown = time.monotonic()  # the first plain line after PLAIN_EVERY_S, a bar at once
        if not terminal_quiet():
            self.bar = StatusBar.open()
        try:
            while not self.stop.is_set() and not self.clock_ended:
                self.show_status()
                fatal = [c for c in launcher.check_children(self.publish_event)
                         if not (c.role == "monitor" and launcher.restart_monitor(c, self.now_s))]
                if fatal:
                    names = ", ".join(f"{c.name} (exit code {c.proc.returncode})" for c in fatal)
                    say(f"stopping the run: {names} is gone", logging.ERROR)
                    launcher.ended = {"status": "crashed", "detail": f"{names} gone", "t_s": self.now_s}
                    rc = 1
                    break
                world = launcher.children.get("world")
                if world is not None and world.proc.poll() == 0:
                    break  # the world finished; its end event may still be in flight
                if self.world_gone_since is not None and time.monotonic() - self.world_gone_since > WORLD_GONE_S:
                    say(f"the world has been out of reach for {WORLD_GONE_S:.0f} s: ending this host's part",
                        logging.ERROR)
                    launcher.ended = {"status": "crashed", "detail": f"the world out of reach for "
                                      f"{WORLD_GONE_S:.0f} s", "t_s": self.now_s}
                    rc = 1
                    break
                try:
                    tag, _, data = self.inbox.get(timeout=0.1)
                except queue.Empty:
                    continue
                if tag == "alive":
                    self.on_world_token(data == b"+")
                    continue
                msg = wire.decode(data, self.drops, expect=tag)
                if msg is not None:
                    handlers[tag](msg)
            if rc == 0 and not self.stop.is_set():
                self.drain(handlers)
            if self.bar:
                self.bar.close()
                self.bar = None
            say(self.status.line(time.monotonic()))
            if self.stop.is_set():
                say("interrupted: stopping every process", NOTE)
                launcher.ended = {"status": "interrupted", "detail": "SIGINT or SIGTERM to the launcher (Ctrl-C)",
                                  "t_s": self.now_s}
            elif not launcher.ended:
                launcher.ended = {"status": "completed", "detail": "the world's clock ran to its end",
                                  "t_s": self.now_s}
            for verdict in self.pace.verdict():
                say(verdict, logging.WARNING)
            # at the end of the clock, give agents a moment to exit on their own
            deadline = time.monotonic() + (0.0 if self.stop.is_set() else 1.0)
            while time.monotonic() < deadline and any(
                    c.proc.poll() is None for c in launcher.children.values() if c.role == "agent" and not c.frozen):
                time.sleep(0.05)
            launcher.check_children(self.publish_event)
        finally:
            if self.bar:
                self.bar.close()
            for sub in self.subs:
                sub.undeclare()
        return rc


def supervise(launcher: Launcher, stop: threading.Event) -> int:
    """Start the run's processes and watch it from the launcher's own session
    until it ends; its exit code. The session subscribes before anything is
    started, so the world's first notices (a vehicle's way to its start, which
    can be over before a late subscriber connects) reach the terminal."""
    conf = session_config(mode="client", endpoint=launcher.endpoint, lease_ms=launcher.cfg.zenoh.lease_ms,
                          auth=security.credentials(launcher.run_dir, security.OPERATOR),
                          zenoh_file=launcher.cfg.zenoh.config_file)
    with zenoh.open(conf) as session:
        if not launcher.placement.world:
            launcher.adopt(find_run(session, launcher.endpoint, launcher.run_id, stop))
            check_config(session, launcher.cfg, launcher.run_id, stop)
        supervisor = Supervisor(launcher, session, stop)
        launcher.start()
        say("processes: " + ", ".join(f"{n}={c.proc.pid}" for n, c in launcher.children.items()))
        return supervisor.run()
