"""Every process `camnet up` starts, by role:

    python -m camnet.roles --run-id R --endpoint E world   --config C [--vehicle-url ROBOT=URL ...]
    python -m camnet.roles --run-id R --endpoint E agent   --config C --robot ID [--controls X,Y] [--joined V]
    python -m camnet.roles --run-id R --endpoint E monitor --config C --run-dir D [--grpc-port P] [--part N]

Each reads the run folder's resolved config, finds its scenario in the
registry, opens its own Zenoh client session and runs the scenario's side
in the runtime's shell for that role (`world_sim.process`,
`agents.process`, `camnet.monitor`). The router is `python -m camnet.router`.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from camnet import registry
from camnet.runtime import security
from camnet.runtime.bus import one_thread_runtime, open_client
from camnet.runtime.proc import stop_event


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m camnet.roles", description="A process of a `camnet up` run.")
    p.add_argument("--run-id", required=True)
    p.add_argument("--endpoint", required=True, help="the run's Zenoh router, e.g. tcp/127.0.0.1:7447")
    roles = p.add_subparsers(dest="role", required=True)
    world = roles.add_parser("world", help="the world: truth, clock, roster")
    world.add_argument("--vehicle-url", action="append", default=[], metavar="ROBOT=URL",
                       help="where the SITL endpoint of ROBOT listens (camnet up passes these)")
    agent = roles.add_parser("agent", help="one robot's controller, estimator and mesh node")
    agent.add_argument("--robot", required=True)
    agent.add_argument("--controls", default="", help="a robot added at run time: the components it moves")
    agent.add_argument("--joined", type=int, default=0,
                       help="a robot added at run time: the roster version it joined at")
    monitor = roles.add_parser("monitor", help="the run's recording and run folder")
    monitor.add_argument("--run-dir", type=Path, required=True)
    monitor.add_argument("--grpc-port", type=int, default=None)
    monitor.add_argument("--part", type=int, default=0,
                         help="the monitor's place in the run: 0 the first, N the Nth started again (its own file)")
    for sp in (world, agent, monitor):
        sp.add_argument("--config", type=Path, required=True, help="the run folder's resolved config.toml")
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    cfg = registry.load_config(a.config)
    scenario = registry.of(cfg)
    identity = {"world": security.WORLD, "monitor": security.MONITOR}.get(a.role) or \
        security.agent_identity(a.robot)
    auth = security.credentials(a.config.parent, identity)  # the run folder's, where the run is secured
    if a.role == "monitor":
        from camnet.monitor import Monitor

        stop = stop_event()  # holds the recording: SIGTERM, so it can close it
        with open_client(a.endpoint, cfg.zenoh.lease_ms, auth, cfg.zenoh.config_file) as session:
            return Monitor(cfg, scenario, session, a.run_id, a.run_dir, stop, grpc_port=a.grpc_port,
                           part=a.part).run()
    stop = stop_event(death_signal=signal.SIGKILL)  # holds no data; may be frozen
    if a.role == "world":
        from camnet.world_sim.process import WorldProcess

        urls = dict(pair.split("=", 1) for pair in a.vehicle_url)
        side = scenario.world(cfg, vehicle_urls=urls, live=True)
        try:
            with open_client(a.endpoint, cfg.zenoh.lease_ms, auth, cfg.zenoh.config_file) as session:
                return WorldProcess(cfg, scenario, side, session, a.run_id, stop).run()
        finally:
            side.close()
    from camnet.agents.process import AgentProcess

    robot = scenario.robot(cfg, a.robot, controls=a.controls, joined=a.joined)
    one_thread_runtime()
    with open_client(a.endpoint, cfg.zenoh.lease_ms, auth, cfg.zenoh.config_file) as session:
        links_log = a.config.parent / "logs" / f"links-{a.robot}.csv" if cfg.mesh.link_log else None
        return AgentProcess(cfg, scenario, robot, a.robot, session, a.run_id, stop, joined=a.joined,
                            links_log=links_log).run()


if __name__ == "__main__":
    raise SystemExit(main())
