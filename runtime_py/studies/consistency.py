"""EKF consistency: NEES and NIS over Monte Carlo runs against their chi-square bands.

Per sample k of a run: NEES_k = e_k^T P_k^-1 e_k, e_k = xi_hat_k - xi_k (12,)
the estimation error of the state (the disturbance d has no true value in the
plant, so the 12 x 12 block of the filter's P is used); NIS_k = the sum over
the m_k channels the update accepted of nu_i^2 / s_i (the controller's
``innovation()``). For a consistent filter, over N runs:

- per sample: N mean(NEES_k) ~ chi2(N n), n = 12; sum(NIS_k) ~ chi2(sum m_k).
  The run-average of each sample is compared with its two-sided 95 % band, and
  about 95 % of the samples should lie inside it;
- time-averaged: N K mean(NEES) ~ chi2(N K n) over all K samples (and likewise
  the NIS), which assumes independent samples: true of the innovations of a
  consistent filter, not of its estimation errors (correlated from one sample
  to the next), so the NEES band is narrower than its real spread.

The truth the filter is tested against carries the noise its model assumes
(:func:`model_noise_params`, :class:`DisturbedPlant`): every leg's force off
by white noise of ``estimation.leg_force_noise_std`` held over each sample,
and a generalized disturbance acceleration d walking at
``estimation.disturbance_rate_std`` per sqrt(s) in translation and
``rotational_disturbance_rate_std`` in rotation, from 0. Without them the
filter's Q covers noise the plant does not have and the NEES is low for that
reason alone (CHANGELOG.md: 8.15 against 12).

Verdict (:func:`verdict`): PASS when, for NEES and for NIS, at least
:data:`MIN_INSIDE` of the samples have their run-average inside the band.
The per-state ratios mean(e_i^2) / mean(P_ii) (1 when consistent) tell
which states the filter is too sure (> 1) or too unsure (< 1) of.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from runtime_py.report.timeseries import STATE_NAMES

#: the two-sided probability of the bands
LEVEL = 0.95
#: the fraction of samples whose run-average must lie inside the band to pass
MIN_INSIDE = 0.90
def model_noise_params(params):
    """``params`` with the simulated plant's leg-force noise set to the one the
    filter's Q assumes (``simulation.actuator_force_noise_std`` =
    ``estimation.leg_force_noise_std``)."""
    return replace(params, actuator_force_noise_std=params.leg_force_noise_std)


def disturbance_walk(rng: np.random.Generator, n: int, dt: float, rate_std) -> np.ndarray:
    """(n, 6) a random walk from 0 with increments N(0, rate_std^2 dt) per
    sample of ``dt`` s (the filter's model of d: Q_dd = diag(rate_std^2) dt);
    ``rate_std`` a scalar or (6,) (``Params.disturbance_rate_stds``)."""
    steps = rng.standard_normal((n, 6)) * (np.asarray(rate_std, dtype=float) * np.sqrt(dt))
    steps[0] = 0.0
    return np.cumsum(steps, axis=0)


class DisturbedPlant:
    """A plant (``plants.GeneratedPlant`` or alike) whose platform also feels the
    generalized acceleration ``d[k]`` (6,) over sample k: the leg forces
    F + J^-T M d at the true pose of the sample's start (the filter's model:
    qdd = M^-1 (J^T F - h) + d). ``compiled`` gives M and J; everything
    else is the wrapped plant's."""

    def __init__(self, plant, compiled, d: np.ndarray):
        self._plant, self._d, self._k = plant, d, 0
        self._mass, self._jac = compiled.functions["mass_matrix"], compiled.functions["leg_jacobian"]
        self.name = plant.name + ", with the filter's disturbance walk"

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def step(self, forces: np.ndarray) -> None:
        q = self._plant.state[:6]
        self._mass.in_buf[0][:] = q
        self._mass.call()
        self._jac.in_buf[0][:] = q
        self._jac.call()
        m = self._mass.out_buf[0].reshape((6, 6), order="F")
        j = self._jac.out_buf[0].reshape((6, 6), order="F")
        d = self._d[min(self._k, len(self._d) - 1)]
        self._k += 1
        self._plant.step(forces + np.linalg.solve(j.T, m @ d))


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(K,) e_k^T P_k^-1 e_k of errors ``err`` (K, n) and covariances ``cov`` (K, n, n)."""
    return np.einsum("ki,ki->k", err, np.linalg.solve(cov, err[..., None])[..., 0])


def chi2_band(dof, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """The (lo, hi) quantiles (1 - level) / 2 and (1 + level) / 2 of chi2(dof)."""
    from scipy.stats import chi2
    a = (1 - level) / 2
    dof = np.asarray(dof, dtype=float)
    return chi2.ppf(a, dof), chi2.ppf(1 - a, dof)


def run_record(result, covariances: np.ndarray, nis: np.ndarray, nis_dof: np.ndarray) -> dict:
    """The consistency figures of one run of K samples (``result.xi_hat``,
    ``result.xi`` (K, n), n even: positions then velocities): per sample
    ``nees``, ``nis`` (nan where no update ran) and ``nis_dof`` (lists), per
    state the sums of e_i^2 and P_ii over the samples (n each), the means of
    the NEES of the position and of the velocity half. ``covariances`` (K, n, n)
    the filter's P of the state after each sample, ``nis`` (K,), ``nis_dof`` (K,)."""
    err = result.xi_hat - result.xi
    k, n = err.shape
    cov = covariances[:k]
    q, qd = slice(0, n // 2), slice(n // 2, n)
    return {"n_state": n, "nees": nees(err, cov).tolist(), "nis": [float(x) for x in nis[:k]],
            "nis_dof": [int(m) for m in nis_dof[:k]],
            "err2_sum": (err ** 2).sum(axis=0).tolist(),
            "var_sum": np.einsum("kii->i", cov).tolist(),
            "nees_q_mean": float(nees(err[:, q], cov[:, q, q]).mean()),
            "nees_qd_mean": float(nees(err[:, qd], cov[:, qd, qd]).mean())}


def aggregate(records: list[dict]) -> dict:
    """The figures of N runs of equal length (the records of :func:`run_record`):
    per sample the run-averages and bands (arrays), the time averages, their
    bands and fractions inside, and the per-state ratios."""
    n_runs = len(records)
    n_state = records[0]["n_state"]
    ne = np.array([r["nees"] for r in records])              # (N, K)
    ni = np.array([r["nis"] for r in records], dtype=float)
    dof = np.array([r["nis_dof"] for r in records])
    ni = np.where(dof > 0, ni, 0.0)
    k = ne.shape[1]
    nees_mean = ne.mean(axis=0)
    lo, hi = chi2_band(n_runs * n_state)
    nees_lo, nees_hi = lo / n_runs, hi / n_runs
    d_k = dof.sum(axis=0)                                     # (K,) channels over the runs
    has = d_k > 0
    nis_mean = ni.sum(axis=0) / n_runs
    lo_k, hi_k = chi2_band(np.where(has, d_k, 1))
    nis_lo, nis_hi = lo_k / n_runs, hi_k / n_runs
    t_nees = float(ne.mean())
    t_lo, t_hi = chi2_band(n_runs * k * n_state)
    d_all = int(d_k.sum())
    t_nis = float(ni.sum() / d_all) if d_all else math.nan          # per channel
    tn_lo, tn_hi = chi2_band(max(d_all, 1))
    err2 = np.sum([r["err2_sum"] for r in records], axis=0)
    var = np.sum([r["var_sum"] for r in records], axis=0)
    inside = (nees_mean >= nees_lo) & (nees_mean <= nees_hi)
    inside_nis = (nis_mean >= nis_lo) & (nis_mean <= nis_hi)
    return {
        "runs": n_runs, "samples": k, "n_state": n_state, "level": LEVEL,
        "nees_mean_k": nees_mean, "nees_band": (float(nees_lo), float(nees_hi)),
        "nis_mean_k": np.where(has, nis_mean, np.nan), "nis_lo_k": np.where(has, nis_lo, np.nan),
        "nis_hi_k": np.where(has, nis_hi, np.nan), "nis_dof_mean_k": d_k / n_runs,
        "nees_inside": float(inside.mean()),
        "nis_inside": float(inside_nis[has].mean()) if has.any() else math.nan,
        "nees_time": t_nees,
        "nees_time_band": (float(t_lo / (n_runs * k)), float(t_hi / (n_runs * k))),
        "nis_time_per_channel": t_nis,
        "nis_time_band_per_channel": (float(tn_lo / max(d_all, 1)), float(tn_hi / max(d_all, 1))),
        "nis_channels_mean": float(d_k[has].mean() / n_runs) if has.any() else 0.0,
        "state_ratio": (err2 / var).tolist(),
        "nees_q_mean": float(np.mean([r["nees_q_mean"] for r in records])),
        "nees_qd_mean": float(np.mean([r["nees_qd_mean"] for r in records])),
    }


def verdict(figures: dict) -> bool:
    """PASS: NEES and NIS each inside their per-sample band for >= MIN_INSIDE of the samples."""
    return bool(figures["nees_inside"] >= MIN_INSIDE and figures["nis_inside"] >= MIN_INSIDE)


def _in(x, band) -> str:
    return "inside" if band[0] <= x <= band[1] else "outside"


def report(figures: dict) -> str:
    """The figures as text, ending with the pass/fail line."""

    f = figures
    lo, hi = f["nees_band"]
    tl, th = f["nees_time_band"]
    nl, nh = f["nis_time_band_per_channel"]
    names = STATE_NAMES if f["n_state"] == len(STATE_NAMES) else range(f["n_state"])
    ratio = "  ".join(f"{n} {r:.3g}" for n, r in zip(names, f["state_ratio"]))
    verdict_line = (f"consistency: {'PASS' if verdict(f) else 'FAIL'}: averaged over {f['runs']} "
                    f"runs, NEES inside its 95 % band for {100 * f['nees_inside']:.1f} % of the "
                    f"samples, NIS for {100 * f['nis_inside']:.1f} % "
                    f"(>= {100 * MIN_INSIDE:.0f} % needed)")
    return "\n".join([
        f"EKF consistency over {f['runs']} runs of {f['samples']} samples (n = {f['n_state']} "
        f"states; NIS on {f['nis_channels_mean']:.2f} channels per sample on average)",
        f"  NEES, run-average per sample: mean over the samples "
        f"{float(np.mean(f['nees_mean_k'])):.3f} (ideal {f['n_state']}), 95 % band "
        f"[{lo:.3f}, {hi:.3f}], inside for {100 * f['nees_inside']:.1f} % of the samples",
        f"  NEES, time-averaged: {f['nees_time']:.4f}, band [{tl:.4f}, {th:.4f}] (independent "
        f"samples assumed): {_in(f['nees_time'], f['nees_time_band'])}",
        f"  NEES of the blocks: q {f['nees_q_mean']:.3f}, qd {f['nees_qd_mean']:.3f} (ideal "
        f"{f['n_state'] // 2} each)",
        f"  NIS, run-average per sample: inside its band for {100 * f['nis_inside']:.1f} % of "
        f"the samples",
        f"  NIS per channel, time-averaged: {f['nis_time_per_channel']:.4f}, band "
        f"[{nl:.4f}, {nh:.4f}] (ideal 1): {_in(f['nis_time_per_channel'], (nl, nh))}",
        f"  per state mean(e^2) / mean(P_ii) (1 ideal; < 1: P too large, > 1: too small):",
        f"    {ratio}",
        verdict_line])


def plot(figures: dict, dt: float, path) -> None:
    """NEES and NIS per sample (run-averages) with their bands, and the per-state ratios (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = figures
    t = np.arange(f["samples"]) * dt
    fig, axes = plt.subplots(3, 1, figsize=(11, 10), layout="constrained")
    ax = axes[0]
    ax.plot(t, f["nees_mean_k"], lw=0.6, color="tab:blue", label=f"NEES, mean of {f['runs']} runs")
    for y in f["nees_band"]:
        ax.axhline(y, color="black", ls="--", lw=0.8)
    ax.axhline(f["n_state"], color="tab:green", lw=0.8, label=f"n = {f['n_state']}")
    ax.set_title(f"NEES: inside the 95 % band (dashed) for {100 * f['nees_inside']:.1f} % of "
                 "the samples")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(t, f["nis_mean_k"], lw=0.6, color="tab:orange", label="NIS, mean of the runs")
    ax.plot(t, f["nis_lo_k"], "k--", lw=0.8)
    ax.plot(t, f["nis_hi_k"], "k--", lw=0.8)
    ax.plot(t, f["nis_dof_mean_k"], color="tab:green", lw=0.8, label="channels m (mean)")
    ax.set_title(f"NIS: inside the 95 % band (dashed) for {100 * f['nis_inside']:.1f} % of "
                 "the samples")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    names = (STATE_NAMES if f["n_state"] == len(STATE_NAMES)
             else [str(i) for i in range(f["n_state"])])
    ax.bar(names, f["state_ratio"], color="tab:purple")
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_title("per state: mean(e_i^2) / mean(P_ii) over runs and samples (1: consistent)")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)
