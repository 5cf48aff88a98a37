"""`make run PARAMS=FILE`: the main job for another platform, leaving the
committed generated/ alone."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_run_for_another_platform(tmp_path):
    params = tmp_path / "pytest_heavier.toml"
    params.write_text((REPO / "modelgen" / "default_params.toml").read_text()
                      .replace("mass = 0.528", "mass = 0.6"))
    before = {p.name: p.read_bytes() for p in (REPO / "generated").iterdir()}
    out = REPO / "out" / "pytest_heavier"
    shutil.rmtree(out, ignore_errors=True)
    proc = subprocess.run(["make", "--no-print-directory", "run", f"PARAMS={params}"], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert {p.name: p.read_bytes() for p in (REPO / "generated").iterdir()} == before
    man = json.loads((out / "generated" / "manifest.json").read_text())
    metrics = json.loads((out / "step" / "metrics.json").read_text())
    assert man["params_sha256"] == metrics["params_sha256"] != json.loads(before["manifest.json"])[
        "params_sha256"]
    assert "replay: PASS" in proc.stdout
    shutil.rmtree(out, ignore_errors=True)
