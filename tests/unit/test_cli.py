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
