"""The command line as a newcomer meets it: help, version, provenance."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

from camnet import __version__
from camnet.cli import main
from camnet.runtime.runfolder import provenance


def test_bare_camnet_prints_its_commands_and_exits_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert "usage: camnet" in err and "up " in err and "inject" in err and "Start with `make demo`" in err


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"camnet {__version__}"


def test_every_option_has_help():
    from camnet.cli import parser

    p = parser()
    for action in p._subparsers._group_actions[0].choices.values():  # each command's parser
        for opt in action._actions:
            if opt.option_strings and opt.dest != "help":
                assert opt.help, f"{action.prog} {opt.option_strings[0]} has no help"


def test_provenance_names_the_version_commit_command_and_config(tmp_path):
    (tmp_path / "config.toml").write_text('scenario = "coverage"\n')
    info = provenance(tmp_path, __version__)
    assert info["camnet_version"] == __version__ and info["command"] == sys.argv
    assert info["config_sha256"] == hashlib.sha256(b'scenario = "coverage"\n').hexdigest()
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:  # a checkout (as make test runs in)
        assert info["git_commit"] == head.stdout.strip() and isinstance(info["git_dirty"], bool)


def make_run(root, name, mode, *, scenario="coverage", summary=None, launcher_pid=None):
    import json

    d = root / name
    d.mkdir(parents=True)
    info = {"run_id": name, "mode": mode} | ({"launcher_pid": launcher_pid} if launcher_pid else {})
    (d / "run.json").write_text(json.dumps(info))
    (d / "config.toml").write_text(f'scenario = "{scenario}"\n')
    if summary is not None:
        (d / "summary.json").write_text(json.dumps(summary))
    return d


def test_camnet_runs_lists_status_and_result_newest_first_and_latest_finds_the_newest(tmp_path, capsys):
    import os

    from camnet.runtime.runfolder import find_run_dir

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stages = [{"H_end": 3.25e-5, "n_robots": 3}, {"H_end": 4.5e-5, "n_robots": 2}]
    make_run(tmp_path, "20260101-000001-a", "sim", summary={"stages": stages})
    make_run(tmp_path, "20260101-000002-b", "up", scenario="tracking", summary={"team_beta_pct": 61.25,
                                                                                 "late_controls": 4})
    make_run(tmp_path, "20260101-000003-c", "up", launcher_pid=dead.pid)
    make_run(tmp_path, "20260101-000004-d", "sim")
    make_run(tmp_path, "20260101-000005-e", "up", launcher_pid=os.getpid())
    (tmp_path / "not-a-run").mkdir()
    assert main(["runs", "--runs-dir", str(tmp_path), "--limit", "4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["id", "scenario", "mode", "status", "result"]
    rows = [line.split()[:4] for line in lines[1:5]]
    assert rows == [["20260101-000005-e", "coverage", "up", "running"],
                    ["20260101-000004-d", "coverage", "sim", "incomplete"],
                    ["20260101-000003-c", "coverage", "up", "stopped"],
                    ["20260101-000002-b", "tracking", "up", "done"]]
    assert "team beta 61.2 %, 4 late controls" in lines[4] and lines[5] == "... and 1 older (--limit N)"
    assert main(["runs", "--runs-dir", str(tmp_path)]) == 0
    assert "H_end 4.5000e-05, 2 robots in the last of 2 stages" in capsys.readouterr().out
    assert find_run_dir("latest", tmp_path).name == "20260101-000005-e"
    with pytest.raises(FileNotFoundError, match="no runs under"):
        find_run_dir("latest", tmp_path / "empty")
