"""A run camnet secures itself, across two hosts (network namespaces,
tests/netns.py): the world's host listens beyond loopback, so the run has
per-run credentials and TLS by default; the other host joins with a copy of
the run's secrets folder (`camnet up --only r1,r2,r3 --secrets COPY`), as
docs/deployment.md says. The team converges as on one host, a client on the
agents' host without credentials is refused, and neither host keeps the
credentials after the run. About 30 s."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
from helpers import wait_until
from netns import Hosts, unavailable

from camnet.runtime.runfolder import read_metrics

pytestmark = pytest.mark.realtime

def test_a_secured_run_across_two_hosts_with_a_copy_of_its_secrets(tmp_path):
    reason = unavailable()
    if reason:
        pytest.skip(f"the multi-host test needs network namespaces: {reason}")
    with Hosts(["w", "a"]) as hosts:
        router = f"tcp/{hosts.address('w')}:7447"
        common = ["configs/indoor_coverage.toml", "--duration", "30", "--set", "events=[]",
                  "--set", f"zenoh.router_endpoint={router}"]
        logs = {host: tmp_path / f"{host}.out" for host in ("w", "a")}
        with logs["w"].open("wb") as log:
            w = hosts.popen("w", [sys.executable, "-m", "camnet", "up", *common, "--only", "router,world,monitor",
                                  "--runs-dir", str(tmp_path / "w")], log)
        # the folder is whole once its run_id is written: what a user copies over SSH
        secrets = wait_until(lambda: list((tmp_path / "w").glob("*/secrets/run_id")), 30, "the run's secrets")
        copy = tmp_path / "copy"
        shutil.copytree(secrets[0].parent, copy)
        with logs["a"].open("wb") as log:
            a = hosts.popen("a", [sys.executable, "-m", "camnet", "up", *common, "--only", "r1,r2,r3",
                                  "--secrets", str(copy), "--runs-dir", str(tmp_path / "a")], log)
        try:
            probe = hosts.refuses_without_credentials("a", router.replace("tcp/", "tls/"))
            assert probe.returncode == 3, probe.stdout + probe.stderr
            rcs = (w.wait(timeout=90), a.wait(timeout=90))
        except BaseException:
            for host, path in logs.items():
                print(f"--- host {host} ---\n{path.read_text(errors='replace')[-3000:]}")
            raise
        assert rcs == (0, 0), {h: p.read_text()[-2000:] for h, p in logs.items()}
    out_a = logs["a"].read_text()
    assert "joined run" in out_a and "TLS" in logs["w"].read_text()
    (w_dir,) = [p for p in (tmp_path / "w").iterdir() if (p / "run.json").exists()]
    (a_dir,) = [p for p in (tmp_path / "a").iterdir() if (p / "run.json").exists()]
    assert a_dir.name == w_dir.name
    H = [v for _, src, name, v in read_metrics(w_dir) if src == "world" and name == "H"]
    assert H[-1] < 0.75 * H[0], H[::10]  # converged as `make demo`'s first stage does (0.70)
    assert not (w_dir / "secrets").exists() and not (a_dir / "secrets").exists()
    assert Path(copy).exists()  # the user's own copy is the user's to delete (the docs say so)
