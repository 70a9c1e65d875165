"""`camnet inject RUN_ID ACTION ROBOT [ARGS]`: a failure into a running run.

Publishes a ctl message on the run's router: the world acts on `remove` and
`add ROBOT at=x,y,z [controls=x,y,...]` (a new robot, which takes a free TDMA
slot and gets its own agent process from the launcher), the
launcher on `kill` and `freeze`, every agent's link emulator on `cut A B`,
`restore A B`, `partition a,b c,d` and `heal`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import zenoh

from camnet.mesh import wire
from camnet.registry import load_config
from camnet.runtime.bus import Keys, session_config
from camnet.runtime.config import EVENTS
from camnet.runtime.runfolder import find_run_dir

ACTIONS = EVENTS
REACH_TIMEOUT_MS = 2000  # a live router on a loaded machine answers well within this


def inject(run_id: str, action: str, robot: str, args: list[str], *, runs_root: Path = Path("runs")) -> str:
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; one of {', '.join(ACTIONS)}")
    run_dir = find_run_dir(run_id, runs_root)
    info = json.loads((run_dir / "run.json").read_text())
    if info.get("mode") != "up":
        raise ValueError(f"run {run_id} was a `camnet sim` run; inject works on a running `camnet up`")
    cfg = load_config(run_dir / "config.toml")
    cfg.check_request(action, robot, args)  # the world decides, but what cannot be done is refused here
    keys = Keys(run_id)
    try:
        session = zenoh.open(session_config(mode="client", endpoint=info["endpoint"],
                                            connect_timeout_ms=REACH_TIMEOUT_MS))
    except zenoh.ZError as err:
        raise ValueError(f"run {run_id}'s router at {info['endpoint']} does not answer (has the run ended? "
                         f"see {run_dir / 'events.jsonl'}): {err}") from None
    with session as s:
        s.put(keys.ctl, wire.encode("ctl", "inject", 0.0, action=action, robot=robot, args=args))
        time.sleep(0.2)  # let the put leave before the session closes
    return f"sent {action} {robot} {' '.join(args)}".strip() + f" to run {run_id}"
