"""`camnet inject RUN_ID ACTION ROBOT [ARGS]`: a failure into a running run,
and the run's answer.

The request is checked here first (the scenario takes the action; its robots
and groups have the action's form), then published as a ctl message with an
id of its own on the run's router; the world answers `remove`, `add ROBOT
at=x,y,z [controls=x,y,...]` (a new robot, which takes a free TDMA slot and
gets its own agent process from the launcher) and the link changes (`cut A
B`, `restore A B`, `partition a,b c,d`, `heal`, which every agent's link
emulator carries out) after checking the robots against the world as it is;
the launcher answers `kill` and `freeze`. The answer is an event repeating
the request's id: what was done, or why not.
"""

from __future__ import annotations

import json
import queue
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from camnet.mesh import wire
from camnet.registry import load_config
from camnet.runs import describe
from camnet.runtime import security
from camnet.runtime.bus import Keys, session_config
from camnet.runtime.config import EVENTS
from camnet.runtime.runfolder import find_run_dir

ACTIONS = EVENTS
REACH_TIMEOUT_MS = 2000  # a live router on a loaded machine answers well within this
ANSWER_TIMEOUT_S = 5.0  # the world answers at its next tick; the launcher within its 0.1 s loop


class NoAnswer(Exception):
    """The request went out, but no answer came: the run may be gone or too busy."""


@dataclass(frozen=True)
class Answer:
    """What the run said to a request: who answered, the action it reports
    (`refused`, or what was done: `left`, `added`, `waiting`, `accepted`,
    `kill`, `freeze`) and its detail."""

    source: str
    action: str
    robot: str
    detail: str

    @property
    def refused(self) -> bool:
        return self.action == "refused"

    def __str__(self) -> str:
        return f"{self.source}: {self.action} {self.robot}".rstrip() + (f" ({self.detail})" if self.detail else "")


def inject(run_id: str, action: str, robot: str, args: list[str], *, runs_root: Path = Path("runs"),
           answer_timeout_s: float = ANSWER_TIMEOUT_S) -> Answer:
    """Send the request and wait for the run's answer. Raises ValueError when
    the request is malformed, the run is not a `camnet up` or its router
    does not answer; NoAnswer when no answer comes within `answer_timeout_s`."""
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; one of {', '.join(ACTIONS)}")
    run_dir = find_run_dir(run_id, runs_root)
    info = json.loads((run_dir / "run.json").read_text())
    if info.get("mode") != "up":
        raise ValueError(f"run {run_id} was a `camnet sim` run; inject works on a running `camnet up`")
    state = describe(run_dir)
    if state["status"] != "running":  # its launcher wrote how it ended, or is gone
        raise ValueError(f"run {run_id} is not running: {state['status']}"
                         + (f", {state['result']}" if state["result"] else "") + " (camnet runs lists the runs)")
    cfg = load_config(run_dir / "config.toml")
    cfg.check_request(action, robot, args)  # the run decides, but what cannot be done is refused here
    keys = Keys(run_id)
    request = secrets.token_hex(6)
    try:
        session = zenoh.open(session_config(mode="client", endpoint=info["endpoint"],
                                            connect_timeout_ms=REACH_TIMEOUT_MS,
                                            auth=security.credentials(run_dir, security.OPERATOR)))
    except zenoh.ZError as err:
        raise ValueError(f"run {run_id}'s router at {info['endpoint']} does not answer (has the run ended? "
                         f"see {run_dir / 'events.jsonl'}): {str(err).split(' at /')[0]}") from None  # no Rust path
    answers: queue.Queue[bytes] = queue.Queue()
    with session as s:
        sub = s.declare_subscriber(keys.event, lambda sample: answers.put(sample.payload.to_bytes()))
        s.put(keys.ctl, wire.encode("ctl", "inject", 0.0, action=action, robot=robot, args=args, request=request),
              congestion_control=zenoh.CongestionControl.BLOCK)
        try:
            return _answer(answers, request, answer_timeout_s, run_id)
        finally:
            sub.undeclare()


def _answer(answers: queue.Queue[bytes], request: str, timeout_s: float, run_id: str) -> Answer:
    drops = wire.DropCounter()
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            data = answers.get(timeout=left)
        except queue.Empty:
            break
        msg = wire.decode(data, drops, expect="event")
        if msg is not None and msg.body["request"] == request and msg.src in ("world", "launcher"):
            b = msg.body
            return Answer(msg.src, b["action"], b["robot"], b["detail"])
    raise NoAnswer(f"no answer from run {run_id} within {timeout_s:.0f} s: its world or launcher is gone, "
                   "or too busy to answer (the request may still be carried out)")
