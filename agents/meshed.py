"""What the robot sides of the stepped scenarios share: a mesh node, fed
air frames and rosters, whose TDMA slot is the robot's report time."""

from __future__ import annotations

from collections.abc import Callable

from camnet.mesh.node import MeshNode
from camnet.runtime.sides import TickOutput


class Meshed:
    node: MeshNode

    def on_air(self, t_s: float, data: bytes, sender: str = "") -> None:
        self.node.receive(t_s, data, sender)

    def on_roster(self, version: int, slots: list[str]) -> None:
        self.node.set_roster(version, slots)

    def next_wake_s(self, t_s: float) -> float:
        return self.node.next_wake_s(t_s)

    def slot(self, t_s: float, values: Callable[[], dict[str, object]]) -> TickOutput:
        """The TDMA slot and deliveries; in the slot, once per frame, a report
        of the robot's `values` and the node's."""
        self.node.deliver_due(t_s)
        air = self.node.maybe_transmit(t_s)
        if air is None:
            return TickOutput()
        if not self.node.report_due(t_s):  # a large team reports once a second
            return TickOutput(air=air)
        mesh, heard = self.node.report(t_s)
        return TickOutput(air=air, telemetry={**values(), **mesh}, heard=heard)
