"""Every mutant of `make mutate` (tests/mutation/mutants.toml) still applies: its snippet occurs once in its
file and the tests it names exist. Code that moves on leaves a mutant that no longer matches, and the
runner stops at it; this finds it in `make test` instead of at the next `make mutate`."""

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("mutation_run", ROOT / "tests" / "mutation" / "run.py")
run = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = run  # its dataclasses look their module up
spec.loader.exec_module(run)


@pytest.mark.parametrize("mutant", run.load(), ids=lambda m: m.id)
def test_the_mutant_applies(mutant):
    text = (ROOT / mutant.file).read_text()
    assert text.count(mutant.old) == 1, f"{mutant.id}: `old` occurs {text.count(mutant.old)} times in {mutant.file}"
    assert mutant.mutated() != text
    for test in mutant.tests:
        assert (ROOT / test.split("::")[0]).is_file(), test
