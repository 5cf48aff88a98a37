"""``runtime_py animate``: a timeseries.csv as a GIF of the platform in 3D."""
from __future__ import annotations

import numpy as np
import pytest

from runtime_py.sim import scenarios
from runtime_py.cli.main import main
from runtime_py.report.timeseries import write_timeseries
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions


@pytest.fixture(scope="module")
def short_log(tmp_path_factory, params, compiled):
    """1 s of "dancing": a short simulation log."""
    ref = scenarios.load("dancing", params.sample_time, params=params).head(101)
    r = simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=0))
    return write_timeseries(r, tmp_path_factory.mktemp("anim") / "timeseries.csv", params)


def test_platform_points_match_the_leg_lengths(params):
    from modelgen.params import leg_lengths_np
    from runtime_py.pc.animate import platform_points

    q = np.array([0.01, -0.02, 0.34, 0.05, -0.03, 0.1])
    lengths = np.linalg.norm(platform_points(params, q) - params.base_joints, axis=1)
    np.testing.assert_allclose(lengths, leg_lengths_np(params.base_joints,
                                                       params.platform_joints, q), rtol=1e-12)


@pytest.mark.slow
def test_animate_writes_a_gif_of_a_few_frames(short_log, tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "anim.gif"
    assert main(["animate", str(short_log), "--out", str(out), "--fps", "5",
                 "--stride", "25"]) == 0
    assert "5 frames" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.n_frames == 5
        im.seek(2)
        pixels = np.asarray(im.convert("RGB"), dtype=float)
    assert pixels.std() > 10          # not a blank frame


@pytest.mark.slow
def test_animate_board_log_draws_the_estimate(short_log, tmp_path):
    """A board log has no truth (xi = nan): the estimate is drawn."""
    from runtime_py.pc.animate import pose_for_drawing
    from runtime_py.report.timeseries import read_timeseries

    text = short_log.read_text().splitlines()
    header = text[1].split(",")
    rows = []
    for line in text[2:]:
        v = line.split(",")
        rows.append(",".join("nan" if header[i].startswith("xi_") and not
                             header[i].startswith("xi_hat") else x for i, x in enumerate(v)))
    board = tmp_path / "board.csv"
    board.write_text("\n".join([text[1], *rows]) + "\n")
    q, name = pose_for_drawing(read_timeseries(board))
    assert name == "estimate" and np.all(np.isfinite(q))
    assert main(["animate", str(board), "--out", str(tmp_path / "b.gif"), "--stride", "50"]) == 0


def test_animate_refuses_a_bad_output(short_log, tmp_path, capsys):
    assert main(["animate", str(short_log), "--out", str(tmp_path / "x.png")]) == 2
    assert ".gif or an .mp4" in capsys.readouterr().err
