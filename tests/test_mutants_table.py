"""The mutation table of `make mutants` (tests/mutants/run.py) stays current:
every mutant's text occurs exactly once in its file, and changes it. A stale
mutant is not run at all ("not applied"), so the table must follow the code."""
import importlib.util
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _mutants():
    spec = importlib.util.spec_from_file_location("mutants_run", REPO / "tests/mutants/run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.MUTANTS


@pytest.mark.parametrize("mutant", _mutants(), ids=lambda m: m[0])
def test_every_mutant_applies_once(mutant):
    name, path, old, new, tests = mutant
    text = (REPO / path).read_text()
    assert text.count(old) == 1, f"{name}: its text occurs {text.count(old)} times in {path}"
    assert new != old
    assert tests, f"{name}: no tests to kill it"
