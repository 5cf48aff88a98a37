"""Options a careless user gets wrong are refused before anything runs: one
``error:`` line that names the option, exit 2, no traceback, nothing written
(issue 25's warts: a negative seed, a NaN or negative noise scale, a negative
replay tolerance, a port beyond 65535, a Monte Carlo duration longer than its
scenario)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CASES = {
    "sim seed -1": (["sim", "step", "--seed", "-1"], "--seed"),
    "sim seed 2**64": (["sim", "step", "--seed", str(2**64)], "--seed"),
    "sim noise nan": (["sim", "step", "--noise-scale", "nan"], "--noise-scale"),
    "sim noise inf": (["sim", "step", "--noise-scale", "inf"], "--noise-scale"),
    "sim noise -1": (["sim", "step", "--noise-scale", "-1"], "--noise-scale"),
    "replay tolerance -1": (["replay", "{out}", "--tolerance", "-1"], "--tolerance"),
    "replay tolerance nan": (["replay", "{out}", "--tolerance", "nan"], "--tolerance"),
    "mc seed -1": (["mc", "step", "--runs", "2", "--seed", "-1", "--out", "{out}"], "--seed"),
    "mc duration 1000": (["mc", "step", "--runs", "2", "--duration", "1000", "--out", "{out}"],
                         "--duration 1000 s is longer than the scenario 'step'"),
    "hmi port 99999": (["hmi", "--port", "99999"], "--port"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_option_is_one_line_and_exit_2(case, tmp_path):
    args, named = CASES[case]
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "runtime_py",
                           *[a.replace("{out}", str(out)) for a in args]],
                          capture_output=True, text=True, cwd=REPO, timeout=120)
    errors = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert proc.returncode == 2 and len(errors) == 1, proc.stderr
    assert named in errors[0], errors
    assert "Traceback" not in proc.stderr
    assert not out.exists()                  # nothing written: no study folder, no spec.json


def test_the_argument_types_name_the_rule():
    import argparse

    from modelgen.cli_common import nonnegative_float, port, port_or_any, positive_float, seed
    assert seed("0") == 0 and seed(str(2**64 - 1)) == 2**64 - 1
    assert nonnegative_float("0") == 0.0 and positive_float("1e-9") == 1e-9
    assert port("65535") == 65535 and port_or_any("0") == 0
    for kind, text, rule in [(seed, "-1", "[0, 2**64)"), (seed, "1.5", "not an integer"),
                             (nonnegative_float, "-0.5", ">= 0"),
                             (positive_float, "0", "> 0"), (positive_float, "x", "not a number"),
                             (port, "0", "[1, 65535]"), (port_or_any, "65536", "[0, 65535]")]:
        with pytest.raises(argparse.ArgumentTypeError, match=rf"{__import__('re').escape(rule)}"):
            kind(text)
