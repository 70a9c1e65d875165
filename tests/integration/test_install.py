"""camnet installed as a user would: a wheel, not an editable checkout, in a
fresh virtual environment outside the checkout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.long]  # the wheel build: in make test-long (five-minute budget)
ROOT = Path(__file__).resolve().parents[2]


def test_a_wheel_claims_one_import_name_and_runs_an_experiment_outside_the_checkout(tmp_path):
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet",
                            str(ROOT), "-w", str(tmp_path / "dist")], capture_output=True, text=True, timeout=180)
    assert built.returncode == 0, built.stderr
    (wheel,) = (tmp_path / "dist").glob("camnet-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"camnet", wheel.name.split("-py")[0] + ".dist-info"}
    assert "camnet/configs/indoor_coverage.toml" in names and "camnet/scenarios/stereo/world.py" in names

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    prefix = subprocess.run([str(python), "-c", "import sys; print(sys.prefix)"], capture_output=True, text=True,
                            check=True).stdout.strip()
    # this environment's pip, into the new one (--ignore-installed: else it would uninstall this one's camnet)
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", "--ignore-installed",
                    "--prefix", prefix, str(wheel)], check=True, timeout=180)
    # the dependencies from this environment, as a plain path entry (its editable camnet is not activated)
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(python), "-c", "import camnet, camnet.scenarios.coverage as c; print(c.__file__)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=60)
    assert where.returncode == 0 and where.stdout.startswith(str(site)), (where.stdout, where.stderr)

    out = subprocess.run([str(python), "-m", "camnet", "experiment", "coverage-indoor-removal", "--quick",
                          "--runs-dir", "runs"], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    (summary,) = (elsewhere / "runs").glob("*/summary.json")
    s = json.loads(summary.read_text())
    assert s["experiment"] == "coverage-indoor-removal" and s["trials"] == 2 and s["converged"]
