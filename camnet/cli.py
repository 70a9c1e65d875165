"""The `camnet` command."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from camnet.registry import load_config
from camnet.runtime.config import EVENTS, ConfigError, override_value
from camnet.runtime.proc import LOG_LEVEL_ENV, configure_logging

RUNS_DIR_HELP = "where run folders are (default: runs/ here)"


def _overrides(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise ConfigError(f"--set {pair!r}: expected KEY=VALUE, e.g. run.seed=3")
        out[key] = override_value(raw)
    return out


def _port(text: str) -> int:
    """A TCP port for an option: 1-65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a port (1-65535)")
    return port


def _load(a: argparse.Namespace):  # type: ignore[no-untyped-def]
    overrides = _overrides(a.set)
    if getattr(a, "duration", None) is not None:
        overrides["run.duration_s"] = a.duration
    return load_config(a.config, overrides)


def parser() -> argparse.ArgumentParser:
    from camnet import __version__

    p = argparse.ArgumentParser(prog="camnet", description="Distributed multi-agent runtime for camera networks.",
                                epilog="Start with `make demo`, or camnet up CONFIG with one of configs/*.toml "
                                       "(see the README)")
    p.add_argument("--version", action="version", version=f"camnet {__version__}")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="more in the terminal and in every process's log (debug lines)")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="less in the terminal: warnings, where to look and how the run ended (the logs "
                        "keep every line)")
    p.add_argument("--log-file", type=Path, help="also write the camnet command's own log lines to this file "
                                                 "(all of them, under -q too)")
    sub = p.add_subparsers(dest="cmd", metavar="COMMAND")

    def with_config(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("config", type=Path, help="a scenario file (TOML), e.g. one of the shipped configs/*.toml")
        sp.add_argument("--duration", type=float, help="world seconds to run (overrides run.duration_s)")
        sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config key, e.g. --set run.time_scale=4 (repeatable)")
        sp.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    up = sub.add_parser("up", help="run a scenario distributed: one process per robot over Zenoh")
    with_config(up)
    up.add_argument("--viewer", action="store_true", help="spawn the native Rerun viewer")
    up.add_argument("--web", action="store_true", help="serve the Rerun web viewer on 127.0.0.1")
    up.add_argument("--web-port", type=_port, default=9090,
                    help="the web viewer's port on 127.0.0.1 (with --web; taken: the next free one)")
    up.add_argument("--grpc-port", type=_port, default=None,
                    help="the live recording's port for the viewers (default: a free one); fix it to keep an SSH "
                         "tunnel across runs")
    up.add_argument("--only", metavar="PROCESSES",
                    help="this host's part of a run across hosts: a list of router, world, monitor, agents and "
                         "robot ids, e.g. --only router,world,monitor here and --only router,r1,r2 on another "
                         "host (default: every process; docs/deployment.md)")
    up.add_argument("--secrets", type=Path, default=None, metavar="DIR",
                    help="with --only and no world, in a run camnet secures: a copy of the run's "
                         "runs/<run id>/secrets/ from the world's host")
    up.add_argument("--run-id", default="",
                    help="with --only and no world: the run to join (default: the one whose world the router "
                         "reaches)")

    sim = sub.add_parser("sim", help="run a scenario in one process in virtual time")
    with_config(sim)

    sw = sub.add_parser("sweep", help="run a config once per combination of --set values (a study)",
                        description="Each --set with several values (1..10, or a,b,c) is swept, the others are "
                                    "plain overrides; the runs, sweep.csv and a plot go in runs/<id>-sweep/.")
    sw.add_argument("config", type=Path, help="a scenario file (TOML), e.g. one of the shipped configs/*.toml")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUES", required=True,
                    help="a config key and its values: run.seed=1..10 (integers, both ends), "
                         "mesh.selection=deterministic,flooding, or one value (repeatable)")
    sw.add_argument("--duration", type=float, help="world seconds per run (overrides run.duration_s)")
    sw.add_argument("--mode", choices=["sim", "up"], default="sim",
                    help="each run in virtual time in one process (sim, the default) or as a `camnet up` (up)")
    sw.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    cp = sub.add_parser("campaign", help="a seeded fault campaign against a secured `camnet up` run, with a report")
    cp.add_argument("config", type=Path, help="a scenario file (TOML) whose robots can join and leave")
    cp.add_argument("--faults", type=int, default=10, help="how many faults (default 10)")
    cp.add_argument("--spacing", type=float, default=7.0,
                    help="wall seconds from one fault to the next, at least (default 7; a fault's check waits "
                         "the Zenoh lease plus the reconnect grace and 2 s, 4.5 s by default, and a fault that "
                         "lasts longer pushes the next one later)")
    cp.add_argument("--settle", type=float, default=25.0,
                    help="wall seconds the team gets after the last fault before its H is compared (default 25)")
    cp.add_argument("--seed", type=int, default=0, help="draws the faults and their targets (default 0)")
    cp.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    inj = sub.add_parser("inject", help="inject a failure into a running `camnet up`")
    inj.add_argument("run_id", help="the run's id (its folder's name), or latest")
    inj.add_argument("action", choices=EVENTS)
    inj.add_argument("robot", nargs="?", default="", help="robot id (cut/restore: the first end)")
    inj.add_argument("args", nargs="*", help="cut/restore: the other robot; partition: groups like r1,r2 r3")
    inj.add_argument("--at", help="add: the new robot's start, x,y,z[,yaw,...] [m, rad]")
    inj.add_argument("--controls", help="add: the components it moves, e.g. x,y,z (default: all)")
    inj.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    ex = sub.add_parser("experiment", help="run one of the papers' experiments (trials, summary, plot)")
    ex.add_argument("name", nargs="?", help="the experiment (without a name: the list of them)")
    ex.add_argument("--mode", choices=["sim", "up"], default="sim",
                    help="each trial in virtual time in one process (sim, the default) or as a `camnet up` (up)")
    ex.add_argument("--quick", action="store_true", help="a short form (fewer trials, shorter stages)")
    ex.add_argument("--trials", type=int, default=None,
                    help="how many trials (default: the experiment's own, fewer with --quick)")
    ex.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                    help="set a parameter of the experiment's scenario, e.g. --param target_sigma=0.2 (repeatable; "
                         "the experiments that take it say so in their list)")
    ex.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    vw = sub.add_parser("view", help="open a run's recording in Rerun (native viewer, or web on 127.0.0.1)")
    vw.add_argument("run_id", help="the run's id (its folder's name), or latest")
    vw.add_argument("--web", action="store_true",
                    help="serve the web viewer on 127.0.0.1 (the default without a display)")
    vw.add_argument("--web-port", type=_port, default=None, help="web viewer port (default: a free one)")
    vw.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    rs = sub.add_parser("runs", help="the recent runs: id, scenario, mode, status, result (newest first)")
    rs.add_argument("--limit", type=int, default=10, help="how many (default 10)")
    rs.add_argument("--runs-dir", type=Path, default=Path("runs"), help=RUNS_DIR_HELP)

    rt = sub.add_parser("router", help="run a standalone camnet Zenoh router (multi-host runs: docs/deployment.md)")
    from camnet.router import add_arguments

    add_arguments(rt)

    return p


def _up(a: argparse.Namespace) -> int:
    from camnet.launcher import up

    return up(_load(a), runs_root=a.runs_dir, viewer=a.viewer, web_port=a.web_port if a.web else None,
              grpc_port=a.grpc_port, only=a.only, run_id=a.run_id, secrets=a.secrets)


def _sim(a: argparse.Namespace) -> int:
    from camnet.sim import run_sim

    run_sim(_load(a), runs_root=a.runs_dir)
    return 0


def _sweep(a: argparse.Namespace) -> int:
    from camnet.sweep import run

    sets = {}
    for pair in a.set:
        key, sep, raw = pair.partition("=")
        if not sep:
            raise ConfigError(f"--set {pair!r}: expected KEY=VALUES, e.g. run.seed=1..10")
        sets[key] = raw
    return run(a.config, sets, mode=a.mode, runs_root=a.runs_dir, duration=a.duration)


def _campaign(a: argparse.Namespace) -> int:
    from camnet.campaign import run_campaign

    if a.faults < 1:
        raise ValueError("--faults: at least 1")
    if not (0 < a.spacing < 1e4 and 0 <= a.settle < 1e5):
        raise ValueError("--spacing: more than 0 s; --settle: 0 s or more (finite)")
    return run_campaign(a.config, a.faults, a.seed, a.runs_dir, spacing_s=a.spacing, settle_s=a.settle)


def _inject(a: argparse.Namespace) -> int:
    from camnet.inject import NoAnswer, inject

    if a.action == "partition" and a.robot:
        a.args = [a.robot, *a.args]
        a.robot = ""
    if a.action == "add":
        if not a.robot or a.at is None:
            raise ValueError("add needs a robot id and --at x,y,z, e.g. camnet inject RUN add r4 --at 1,1,2")
        a.args = [f"at={a.at}"] + ([f"controls={a.controls}"] if a.controls else [])
    elif a.at is not None or a.controls is not None:
        raise ValueError("--at and --controls go with add")
    try:
        answer = inject(a.run_id, a.action, a.robot, a.args, runs_root=a.runs_dir)
    except NoAnswer as err:
        print(f"camnet: {err}", file=sys.stderr)
        return 1
    if answer.refused:
        print(f"camnet: run {a.run_id} refused {a.action} {a.robot}: {answer.detail}".replace("  ", " "),
              file=sys.stderr)
        return 1
    print(f"run {a.run_id}: {answer}")
    return 0


def _experiment(a: argparse.Namespace) -> int:
    from camnet.experiments import listing, run_experiment

    if a.name is None:
        print(listing())
        return 0
    run_experiment(a.name, mode=a.mode, quick=a.quick, trials=a.trials, runs_root=a.runs_dir,
                   params=_overrides(a.param))
    return 0


def _view(a: argparse.Namespace) -> int:
    from camnet.view import view

    return view(a.run_id, runs_root=a.runs_dir, web=a.web, web_port=a.web_port)


def _runs(a: argparse.Namespace) -> int:
    from camnet.runs import listing

    print(listing(a.runs_dir, a.limit))
    return 0


def _router(a: argparse.Namespace) -> int:
    from camnet.router import run

    return run(a.endpoint, a.lease_ms, peers=a.connect, zenoh_file=a.zenoh_config)


COMMANDS = {"up": _up, "sim": _sim, "sweep": _sweep, "campaign": _campaign, "inject": _inject,
            "experiment": _experiment, "view": _view, "runs": _runs, "router": _router}


def main(argv: list[str] | None = None) -> int:
    p = parser()
    a = p.parse_args(argv)
    if a.cmd is None:
        p.print_help(sys.stderr)
        return 2
    if a.verbose and a.quiet:
        p.error("-v and -q: choose one")
    if a.verbose:  # every process the command starts inherits it; -q is the terminal's alone
        os.environ[LOG_LEVEL_ENV] = "DEBUG"
    configure_logging(log_file=str(a.log_file) if a.log_file else None, quiet=a.quiet)
    try:
        return COMMANDS[a.cmd](a)
    except (ConfigError, FileNotFoundError, ValueError) as err:
        print(f"camnet: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a Ctrl-C before a command installs its own handling (while importing)
        print("camnet: interrupted", file=sys.stderr)
        return 130
