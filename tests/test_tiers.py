"""The test tiers: `make test-fast` (the Makefile's FAST expression) still
covers every package, and every marker a test uses is registered."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

#: each package, and test files whose quick tests exercise it
PACKAGES = {
    "the generator (modelgen)": ["test_params.py", "test_codegen.py", "test_kinematics.py",
                                 "test_dynamics.py"],
    "the Python runtime": ["test_closed_loop.py", "test_faults.py", "test_runtime_io.py"],
    "the C library (host)": ["test_runtime_c.py", "test_runtime_c_drive.py"],
    "the board program": ["test_board.py", "test_board_day_one.py"],
    "the link": ["test_link.py", "test_link_auth.py", "test_link_attacks.py"],
    "the HMI server": ["test_hmi.py"],
}


def _fast_expression() -> str:
    m = re.search(r"^FAST := (.+)$", (REPO / "Makefile").read_text(), re.M)
    assert m, "the Makefile defines no FAST expression"
    return m.group(1).strip()


def _collected(*args) -> list[str]:
    proc = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q",
                           "-p", "no:cacheprovider", *args], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return [ln for ln in proc.stdout.splitlines() if "::" in ln]


@pytest.mark.slow
def test_the_fast_tier_covers_every_package():
    fast = _collected("-m", _fast_expression())
    everything = _collected()
    assert 0 < len(fast) < len(everything)
    files = {ln.split("::")[0].removeprefix("tests/") for ln in fast}
    for package, candidates in PACKAGES.items():
        assert files & set(candidates), f"the fast tier has no test of {package}"
    # the tiers it leaves out are left out
    for left_out in ("test_hmi_browser.py", "test_package.py", "test_glibc_versions.py"):
        assert left_out not in files, left_out
    # conftest's marks from a build parameter: the host case stays, the others go
    ctest = "tests/test_runtime_c.py::test_ctest_unit_tests_pass"
    assert f"{ctest}[host]" in fast
    assert f"{ctest}[myrio]" not in fast and f"{ctest}[sanitized]" not in fast
    assert f"{ctest}[myrio]" in everything and f"{ctest}[sanitized]" in everything


def test_the_durations_table_is_a_junit_reports_sums_and_bad_input_is_refused(tmp_path,
                                                                            monkeypatch):
    sys.path.insert(0, str(REPO / "tests"))
    import durations

    monkeypatch.setattr(durations, "OUT", tmp_path / "file_durations.json")
    report = tmp_path / "junit.xml"
    report.write_text('<testsuites><testsuite>'
                      '<testcase classname="tests.test_a" name="x" time="1.25"/>'
                      '<testcase classname="tests.test_a" name="y" time="2.5"/>'
                      '<testcase classname="tests.test_b" name="z" time="9"/>'
                      '</testsuite></testsuites>')
    assert durations.main([str(report)]) == 0
    table = json.loads((tmp_path / "file_durations.json").read_text())
    assert table == {"test_b.py": 9.0, "test_a.py": 3.8} and list(table) == ["test_b.py", "test_a.py"]
    (tmp_path / "bad.xml").write_text("not xml")
    (tmp_path / "empty.xml").write_text("<testsuites/>")
    for args in ([], [str(tmp_path / "missing.xml")], [str(tmp_path / "bad.xml")],
                 [str(tmp_path / "empty.xml")]):
        assert durations.main(args) == 2


@pytest.mark.slow
def test_make_test_orders_the_files_longest_first():
    """conftest's order: the table's files by their seconds, then the others."""
    seconds = json.loads((REPO / "tests" / "file_durations.json").read_text())
    files = list(dict.fromkeys(ln.split("::")[0].removeprefix("tests/") for ln in _collected()))
    known = [f for f in files if f in seconds]
    assert known == sorted(known, key=lambda f: -seconds[f])
    assert files[:len(known)] == known                        # the unknown ones after
    assert len(known) >= 0.8 * len(files), "tests/file_durations.json is stale: make test-durations"
