"""What the world sides of stepped scenarios share (`camnet.runtime.sides`,
mode `stepped`): the step counter, who replied to which step, the replies
that came late, and the observation of each new step.

Step k (world time k dt): the world applies what each robot last sent
(holding a late one: counted per robot), steps the truth and sends each
robot its readings; the robot replies for step k + 1. Step 0 is the robots'
first reply, from their priors, before anything moves. A subclass is the
scenario's referee: its truth, sensing and scoring.
"""

from __future__ import annotations

from typing import Any

from camnet.runtime.config import SteppedTeam
from camnet.runtime.sides import Notice, Observation, WorldBase


class SteppedWorld(WorldBase):
    """A stepped world side; subclasses give `k`, `robots`, `first_sense`,
    `drop`, `step` and `on_reply`, and fill `last_drive` as replies come in."""

    mode = "stepped"

    def __init__(self, cfg: SteppedTeam) -> None:
        self.lockstep = bool(cfg.section.lockstep)
        self.dt_s = cfg.dt
        self.ticks = cfg.steps
        self.last_drive: dict[str, int] = {}  # robot -> step of its last reply
        self.late: dict[str, list[int]] = {}  # robot -> steps that moved on a held reply
        self.controls_due = 0  # replies the steps so far were owed (robots x steps): what late_controls is out of

    k: int  # the step the world is at

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    @property
    def robots(self) -> list[str]:
        raise NotImplementedError

    @property
    def late_controls(self) -> int:
        """Steps, over all robots, that moved on a held reply (its new one was late)."""
        return sum(map(len, self.late.values()))

    def count_late(self) -> list[str]:
        """Before a step: note every robot whose reply to step k is not in; those robots."""
        self.controls_due += len(self.robots)
        late = [rid for rid in self.robots if self.last_drive.get(rid, -1) != self.k]
        for rid in late:
            self.late.setdefault(rid, []).append(self.k + 1)
        return late

    def awaiting(self) -> list[str]:
        return [rid for rid in self.robots if self.last_drive.get(rid, -1) != self.k]

    def first_sense(self, robot: str) -> dict[str, Any]:
        """Step 0's readings for `robot` (a `SENSE` body)."""
        raise NotImplementedError

    def start(self) -> Observation:
        return Observation(self.t_s, senses={rid: self.first_sense(rid) for rid in self.robots})

    def step(self) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
        """One step: each robot's readings (`SENSE` bodies) and the `world` body."""
        raise NotImplementedError

    def advance(self) -> Observation:
        senses, world = self.step()
        return Observation(self.t_s, senses=senses, world=world)

    def drop(self, robot: str) -> bool:
        """Forget `robot`; False if it was not in the world."""
        raise NotImplementedError

    def remove(self, robot: str, why: str) -> list[Notice]:
        return [Notice("left", robot, why)] if self.drop(robot) else []

    def end_notes(self) -> tuple[str, list[str]]:
        lines = [f"{rid}: {len(steps)} late replies, at steps {steps[:20]}{' ...' if len(steps) > 20 else ''}"
                 for rid, steps in sorted(self.late.items())]
        return f"{self.late_controls} late replies", lines
