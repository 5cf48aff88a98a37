"""runtime_py.bench.edit's report: the edit path's total is generate plus the first
sim; the builds asked for separately are listed apart and not added in."""
from __future__ import annotations

from runtime_py.bench import edit


def test_the_edit_path_total_leaves_out_the_builds_asked_for_separately(capsys):
    rows = [("modelgen generate", 6.0, 5.5, 0), ("first sim step", 14.0, 12.0, 2),
            ("second sim step", 3.0, 2.9, 0), ("C runtime, myRIO build", 40.0, 38.0, 2),
            ("C runtime, host build with ASan/UBSan", 90.0, 88.0, 2)]
    edit._report(1.02, rows, 6, True)
    out = capsys.readouterr().out
    assert "fast estimator's library (stewart_fast.c, the same for every parameter file): " \
           "found built" in out
    assert "edit to the first result (generate + the first sim): 20.0 s wall, 17.5 s CPU " \
           "(target 30 s: met)" in out
    assert "of the first sim, the build of the Python library: 11.0 s" in out
    head, asked = out.split("builds asked for separately")
    assert "myRIO" not in head and "myRIO" in asked and "ASan" in asked
    edit._report(1.02, [("g", 20.0, 1, 0), ("s", 10.5, 1, 2), ("s2", 3.0, 1, 0)], 2, False)
    out = capsys.readouterr().out
    assert "target 30 s: NOT met" in out and "asked for separately" not in out
    assert "built in the first sim" in out
