"""The run's figures read as an engineer expects: the estimate visible on the
truth, one legend per state figure, labelled histogram axes (issue 25's warts)."""
from __future__ import annotations

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from runtime_py.report.plots import state_figure  # noqa: E402
from runtime_py.studies.mc import METRICS, write_histograms  # noqa: E402


class _Run:
    t = np.linspace(0.0, 1.0, 50)
    xi = np.tile(np.linspace(0, 1, 50)[:, None], (1, 12))
    xi_hat = xi + 1e-3
    q_des = np.zeros((50, 6))


def test_the_state_figure_has_one_legend_and_the_estimate_on_top_of_the_truth():
    fig = state_figure(plt, _Run(), 0, _Run.q_des, "Positions")
    try:
        assert len(fig.legends) == 1
        assert [t.get_text() for t in fig.legends[0].get_texts()] == \
            ["true", "estimate (EKF)", "desired"]
        for ax in fig.axes:
            assert ax.get_legend() is None
            lines = {line.get_label(): line for line in ax.get_lines()}
            true, est = lines["true"], lines["estimate (EKF)"]
            # drawn above it, narrower: the truth shows around the estimate
            assert est.get_zorder() > true.get_zorder()
            assert est.get_linewidth() < true.get_linewidth()
    finally:
        plt.close(fig)


def test_every_histogram_names_its_axes(tmp_path, monkeypatch):
    records = [{"stopped": None, **{k: float(i + j) for j, (k, _) in enumerate(METRICS)}}
               for i in range(20)]
    made = []
    real = plt.subplots

    def keep(*a, **kw):
        fig, axes = real(*a, **kw)
        made.append(axes)
        return fig, axes
    monkeypatch.setattr(plt, "subplots", keep)
    write_histograms(records, tmp_path / "histograms.png")
    shown = [ax for ax in made[0].ravel() if ax.axison]
    assert len(shown) == len(METRICS)
    for ax in shown:
        assert ax.get_xlabel() and ax.get_ylabel() == "runs"
