"""``runtime_py study stuck``: frozen and drifting channels against the stuck
and drift tests (:mod:`runtime_py.reference.channel_health`), one seeded run each in the C loop on the
generated plant with the fault written into its readings: when the channel
was isolated (WARN_CHANNEL_ISOLATED) and, where the rest cannot fix the
pose, declared (WARN_UNOBSERVABLE), measured from the fault's start; the
final e_t; the smallest distance of a true leg length to its limits; the
status counts. The fault-free runs show that no channel is isolated without
a fault."""
from __future__ import annotations

import itertools
import math

import numpy as np

from runtime_py.contracts import WARN_CHANNEL_ISOLATED, WARN_UNOBSERVABLE
from runtime_py.reference.channel_health import (
    OBSERVABLE_STD_GROWTH, pose_information, pose_variances)
from runtime_py.reference.controller import PythonController
from runtime_py.report.metrics import errors
from runtime_py.sim.faults import schedule
from runtime_py.sim.options import SimOptions
from runtime_py.sim.scenarios import dancing, step
from runtime_py.studies.tables import run, status_counts_text

#: (label, scenario, fault specs, actuators, the fault's start in s or None)
CASES = (
    ("no fault", "step", (), "ideal", None),
    ("no fault", "dancing", (), "ideal", None),
    ("no fault", "step", (), "p16", None),
    ("no fault", "dancing", (), "p16", None),
    ("encoder 2 stuck for 40 s", "step", ("encoder-stuck,leg=2,t=10,d=40",), "ideal", 10.0),
    ("encoder 2 stuck for 40 s", "dancing", ("encoder-stuck,leg=2,t=5,d=40",), "ideal", 5.0),
    ("encoder 2 stuck for 40 s", "step", ("encoder-stuck,leg=2,t=10,d=40",), "p16", 10.0),
    ("encoders 2 and 5 stuck from 12 s", "step",
     ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=5,t=12,d=48"), "ideal", 12.0),
    ("encoders 2, 3 and 5 stuck from 12 s", "step",
     ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=3,t=12,d=48",
      "encoder-stuck,leg=5,t=12,d=48"), "ideal", 12.0),
    ("encoders 2 and 5 stuck, IMU out, from 12 s", "step",
     ("encoder-stuck,leg=2,t=12,d=48", "encoder-stuck,leg=5,t=12,d=48",
      "imu-dropout,t=12,d=48"), "ideal", 12.0),
    ("gyro stuck from 10 s", "step", ("gyro-stuck,t=10,d=50",), "ideal", 10.0),
    # the drift test (channel_health): a growing offset, inside the gate
    ("encoder 2 drifting 1 mm/s from 10 s", "step", ("drift,channel=s2,rate=0.001,t=10",),
     "ideal", 10.0),
    ("encoder 5 drifting -1 mm/s from 5 s", "dancing", ("drift,channel=s5,rate=-0.001,t=5",),
     "ideal", 5.0),
    ("encoder 2 drifting 1 mm/s for 30 s", "step", ("drift,channel=s2,rate=0.001,t=10,d=30",),
     "p16", 10.0),
    ("roll drifting 2 mrad/s from 10 s", "step", ("drift,channel=phi,rate=0.002,t=10",),
     "ideal", 10.0),
    ("encoder 2 reading 3 mm long", "step", ("imu-bias,channel=s2,value=0.003,d=60",),
     "ideal", 0.0),
    ("gyro wz drifting 0.005 rad/s per s from 10 s", "step",
     ("drift,channel=wz,rate=0.005,t=10",), "ideal", 10.0),
)

COLUMNS = (("case", "case"), ("scenario", "scenario"), ("legs", "legs"),
           ("stable", "stable"), ("isolated", "isolated after (s)"),
           ("declared", "unobservable after (s)"), ("e_t", "final e_t"),
           ("margin", "leg limit margin (mm)"), ("status", "status:count"))


def _after(conditions: np.ndarray, code: int, k0: int, dt: float) -> str:
    hits = np.flatnonzero((conditions[k0:].astype(np.int64) >> code) & 1)
    return "-" if hits.size == 0 else f"{hits[0] * dt:.2f}"


def leg_margin(xi: np.ndarray, backend) -> float:
    """The smallest distance (m) of a leg length at the states xi (N, 12) to
    the generated limits."""
    f = backend.functions["leg_lengths"]
    c = backend.constants
    lo, hi = c["STEWART_MIN_LEG_LENGTH"], c["STEWART_MAX_LEG_LENGTH"]
    worst = math.inf
    for q in xi[:, :6]:
        f.in_buf[0][:] = q
        f.call()
        s = f.out_buf[0]
        worst = min(worst, float(np.min(s - lo)), float(np.min(hi - s)))
    return worst


def study_stuck(params, backend, seed: int = 0) -> list[dict]:
    dt = params.sample_time
    rows = []
    for label, scenario, specs, actuators, t0 in CASES:
        ref = {"step": step, "dancing": dancing}[scenario]()
        faults = schedule(specs, ref.t.size, dt) if specs else None
        opts = SimOptions(seed=seed, loop="c", controller="c", actuators=actuators)
        r = run(ref, params, backend, opts, faults=faults)
        res = r.result
        e_t, _ = errors(res)
        k0 = 0 if t0 is None else int(round(t0 / dt))
        rows.append({"case": label, "scenario": scenario, "legs": actuators,
                     "stable": "yes" if r.stopped is None else f"no (stops at {res.t[-1]:.2f} s)",
                     "isolated": _after(res.conditions, WARN_CHANNEL_ISOLATED, k0, dt),
                     "declared": _after(res.conditions, WARN_UNOBSERVABLE, k0, dt),
                     "e_t": f"{e_t[-1]:.4g}", "margin": f"{leg_margin(res.xi, backend) * 1e3:.1f}",
                     "status": status_counts_text(res)})
    return rows


OBSERVABILITY_COLUMNS = (("out", "channels out"), ("sets", "sets"),
                         ("growth", "largest std growth"), ("observable", "observable"))


def observability_rows(backend) -> list[dict]:
    """At the home pose, for k = 1..4 legs out (every set of k), with and
    without the IMU's angles: the largest growth of a pose coordinate's
    one-sample std over the sets, against all twelve channels
    (channel_health.pose_observable's criterion), and for how many sets the
    rest fix the pose."""


    py = PythonController(backend)
    J = py.leg_jacobian(py.home)

    def variances(kept):
        return pose_variances(pose_information(J, py.r, kept))
    full = variances(np.ones(12, dtype=bool))
    rows = []
    for imu in (True, False):
        for k in range(1, 5):
            worst, ok, sets = 0.0, 0, 0
            for legs in itertools.combinations(range(6), k):
                kept = np.ones(12, dtype=bool)
                kept[list(legs)] = False
                if not imu:
                    kept[6:9] = False
                v = variances(kept)
                g = math.inf if v is None else float(np.sqrt(np.max(v / full)))
                worst = max(worst, g)
                ok += g <= OBSERVABLE_STD_GROWTH
                sets += 1
            rows.append({"out": f"{k} leg{'s' if k > 1 else ''}" + ("" if imu else ", IMU angles"),
                         "sets": sets, "growth": "singular" if worst == math.inf else f"{worst:.1f}",
                         "observable": f"{ok} of {sets}"})
    return rows
