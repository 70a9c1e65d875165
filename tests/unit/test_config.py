"""Config validation: errors name the key and the file."""

from pathlib import Path

import pytest

from camnet.config import ConfigError, load_config

CONFIGS = sorted(Path("configs").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_shipped_configs_load(path):
    cfg = load_config(path)
    assert cfg.roster


def test_misspelled_key_is_named(tmp_path):
    text = Path("configs/indoor_coverage.toml").read_text().replace("slot_len", "slot_length")
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert str(bad) in str(err.value) and "mesh.slot_length: unknown key" in str(err.value)


def test_bad_values_are_named():
    with pytest.raises(ConfigError, match="mesh.link.loss"):
        load_config("configs/indoor_coverage.toml", {"mesh.link.loss": 1.5})
    with pytest.raises(ConfigError, match="unknown robot 'r9'"):
        load_config("configs/indoor_coverage.toml", {"events": [{"t_s": 1.0, "action": "remove", "robot": "r9"}]})
    with pytest.raises(ConfigError, match="no such config file"):
        load_config("configs/nope.toml")


def test_cli_names_a_bad_override(tmp_path):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "camnet", "sim", "configs/indoor_coverage.toml", "--set", "mesh.gama=3",
         "--runs-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 2
    assert "configs/indoor_coverage.toml" in out.stderr and "mesh.gama: unknown key" in out.stderr
    assert not list(tmp_path.iterdir()), "a rejected config starts no run"
