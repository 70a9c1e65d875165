"""`camnet campaign` (issue 21, deliverable 5): ten seeded faults against a
secured indoor run (seed 165 draws agent kills and a stop past the grace,
each robot taken out brought back later by an add, a loss burst on one
link, world and monitor stalls, a monitor kill); each had its effect
and no other, nothing a fault did not aim at died, the robots it did not aim
at kept their slot and control rates, no spoof took effect, the run
completed with a recording that verifies, and the team left settled within
5 % of a fault-free run of it. A fault every 5 s (the check after each waits
the lease, the grace and 1 s: 3.5 s) and 12 s to settle: about 80 s, make test's
longest test (the 100-fault campaign, at 7 s, is `make bench-campaign`)."""

from __future__ import annotations

import json

import pytest
from helpers import camnet_command

pytestmark = pytest.mark.realtime


def test_a_ten_fault_campaign_has_no_collateral_damage(tmp_path):
    rc, said = camnet_command("campaign", "configs/indoor_coverage.toml", "--faults", "10", "--seed", "165",
                              "--spacing", "5", "--settle", "12", "--runs-dir", str(tmp_path), timeout_s=400)
    assert rc == 0, said
    (folder,) = tmp_path.iterdir()  # runs/<id>-campaign/
    report = json.loads((folder / "report.json").read_text())
    kinds = {f["kind"] for f in report["faults"]}
    assert len(report["faults"]) == 10 and {"kill", "stop_long", "add", "kill_monitor", "burst",
                                            "stall_world"} <= kinds, kinds
    assert [(f["kind"], f["target"]) for f in report["faults"][:2]] == [("kill", "r1"), ("add", "r1")], \
        "r1 killed, then brought back"
    assert report["collateral"] == 0 and report["spoofs_taking_effect"] == 0 and report["end_problems"] == []
    assert all(not f["problems"] for f in report["faults"]), report["faults"]
    assert abs(report["H_end"] / report["H_fault_free"] - 1) < 0.05
    assert report["spacing_s"] == 5 and report["settled_s"] > 0
    assert "| kill | r1 | SIGKILL agent-r1" in (folder / "report.md").read_text()
    assert (folder / "campaign.png").stat().st_size > 0
