"""The Python controller's fast sample (modelgen/fast_sample.py: fast_predict,
fast_update, fast_law; runtime_py/reference/fast.py: FastController's clean
sample): every check refuses what it guards and nothing else (on the CasADi
functions, so that a change to the builder is tested without a regeneration),
the checks that replace LAPACK's against LAPACK, the common case is clean, and
the estimator's code does not depend on the parameters' values. That a clean
sample's outputs are the reference implementation's is
tests/test_fast_controller.py's (step by step and in closed loop, with faults)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from modelgen import codegen
from modelgen.fast_sample import (
    CONDITION_MARGIN, LAW_CHECKS, LAW_SETTINGS, PIVOT_MARGIN, UPDATE_CHECKS, UPDATE_SETTINGS,
    _cholesky_pivots_ok, _one_norm_condition,
)
from modelgen.model import NE
from runtime_py.native.compiled import fast_source_key
from runtime_py.reference import fast
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions
from runtime_py.sim.scenarios import dancing, step

import casadi as cs


@pytest.fixture(scope="module")
def running(params, compiled):
    """A FastController 40 samples into "step" (clean samples by then), and
    the next sample's inputs."""
    backend = CompiledBackend(compiled)
    log = simulate(step(params.sample_time).head(60), params, backend,
                   SimOptions(seed=2, controller="python-reference"))
    ctl = fast.FastController(backend)
    for k in range(40):
        ctl.step(log.y[k], log.q_des[k], log.qd_des[k], log.qdd_des[k])
    assert ctl._clean_ready
    return ctl, (log.y[40], log.q_des[40], log.qd_des[40], log.qdd_des[40])


def _inputs(ctl, sample):
    """The three calls' inputs of the controller's next sample (copies), as
    the clean sample fills them."""
    y, q, qd, qdd = sample
    pred, upd, law = ctl._fast
    i, w = fast.schedule_point(ctl._heights, float(ctl.x[2]))
    ctl._sched.at(i, w, ctl._sched_buf)
    p_in = [ctl.x.copy(), ctl.accel.copy(), ctl._sched_flat["psi"].copy()]
    u_in = [b.copy() for b in upd.in_buf]
    u_in[3], u_in[4], u_in[5] = ctl.P.reshape(-1).copy(), ctl._phi_flat.copy(), \
        ctl._sched_flat["e"].copy()
    u_in[6], u_in[7], u_in[8] = ctl.forces.copy(), ctl._q_flat.copy(), np.asarray(y, float)
    stuck = u_in[12]
    stuck[:12], stuck[12:24], stuck[24:36] = (ctl.health.last, ctl.health.have_last,
                                              ctl.health.repeats)
    u_in[13] = ctl.drift.parity[:, :9].reshape(-1).copy()
    l_in = [None] + [b.copy() for b in law.in_buf[1:]]
    l_in[1][:6], l_in[1][6:12], l_in[1][12:18] = q, qd, qdd
    return p_in, u_in, l_in


def _run(model, p_in, u_in, l_in, after_predict=None):
    """(update's checks, law's checks, update's clean, law's clean) on the
    CasADi functions (column-major buffers reshaped to the functions' shapes);
    ``after_predict(u_in)`` may change fast_predict's outputs."""
    def shaped(f, bufs):
        return [np.reshape(b, (f.size1_in(i), f.size2_in(i)), order="F")
                for i, b in enumerate(bufs)]
    x_pred, y_pred, H = model.fast_predict(*shaped(model.fast_predict, p_in))
    u = list(u_in)
    u[0], u[1], u[2] = (np.array(v).reshape(-1, order="F") for v in (x_pred, y_pred, H))
    if after_predict is not None:
        after_predict(u)
    clean_u, checks_u, x_next, *_ = model.fast_update(*shaped(model.fast_update, u))
    l_in = list(l_in)
    l_in[0] = np.array(x_next).ravel()
    clean_l, checks_l, *_ = model.fast_law(*shaped(model.fast_law, l_in))
    return (dict(zip(UPDATE_CHECKS, np.array(checks_u).ravel())),
            dict(zip(LAW_CHECKS, np.array(checks_l).ravel())),
            float(clean_u), float(clean_l))


def _setting(names, name):
    return names.index(name)


def test_every_check_refuses_what_it_guards_and_nothing_else(model, running):
    ctl, sample = running
    base = _inputs(ctl, sample)
    upd_checks, law_checks, cu, cl = _run(model, *base)
    assert cu == cl == 1.0 and all(upd_checks.values()) and all(law_checks.values())
    S, L = (lambda n: _setting(UPDATE_SETTINGS, n)), (lambda n: _setting(LAW_SETTINGS, n))

    def case(edit):
        p_in, u_in = [b.copy() for b in base[0]], [b.copy() for b in base[1]]
        l_in = [None] + [b.copy() for b in base[2][1:]]
        if getattr(edit, "after_predict", False):
            return _run(model, p_in, u_in, l_in, edit)
        edit(p_in, u_in, l_in)
        return _run(model, p_in, u_in, l_in)

    def nan_reading(p, u, l):
        u[8][7] = np.nan

    def high_reading(p, u, l):           # just above its plausible range
        u[8][0] = u[11][12] + 1e-9

    def low_reading(p, u, l):
        u[8][10] = u[11][10] - 1e-9

    def stuck_reading(p, u, l):          # leg 3's n-th equal reading (n its window)
        u[12][2] = u[8][2]
        u[12][24 + 2] = u[12][36 + 2] - 2

    def spike(p, u, l):                  # beyond the gate: gated, not accepted
        u[8][1] += 0.05

    def drift_alarm(p, u, l):            # a CUSUM past its threshold whatever z adds
        u[13][4] = u[13][9 + 4] = sum(u[14][S(n)] for n in ("drift_h", "drift_k", "drift_clip"))

    def parity_unposed(u):               # no pose column in the pose channels' rows
        H = u[2].reshape(NE, 12).T       # (12, NE) from column-major
        H[:9, :6] = 0.0
        u[2][:] = H.T.reshape(-1)
    parity_unposed.after_predict = True

    def infinite(p, u, l):
        u[3][5 * NE + 5] = np.inf

    def indefinite(p, u, l):             # the last gyro bias's variance negative:
        P = u[3].reshape(NE, NE)         # only the whole P's factor sees it
        P[-1, :] = P[:, -1] = 0.0
        P[-1, -1] = -1e-6

    def weak(p, u, l):
        u[14][S("leg_weak")] = 0.5       # every e_hat near 0 is below it

    def outside(p, u, l):
        l[3][L("workspace_max")] = 0.1

    def fast_reference(p, u, l):
        l[1][18 + 2] = -1.0              # a rate limit no qd_des meets (the law unchanged)

    def ill_conditioned(p, u, l):
        l[3][L("max_condition")] = 1.0

    def saturating(p, u, l):
        l[3][L("force_max")] = 1.0

    def infinite_gain(p, u, l):          # u NaN (inf times a zero error): the paper's
        l[2][:] = np.inf                 # mode predicts with u (the saturated F stays finite)
        l[3][L("paper")] = 1.0

    cases = {"screened": nan_reading, "screened ": high_reading, "screened  ": low_reading,
             "not_stuck": stuck_reading, "accepted": spike,
             "no_drift_alarm": drift_alarm, "parity_posed": parity_unposed,
             "finite": infinite, "covariance_pd": indefinite, "not_weak": weak,
             "in_workspace": outside, "reference_valid": fast_reference,
             "well_conditioned": ill_conditioned, "forces_in_limits": saturating,
             "law_finite": infinite_gain}
    assert {c.strip() for c in cases} == set(UPDATE_CHECKS) | set(LAW_CHECKS)
    for label, edit in cases.items():
        name = label.strip()
        u_checks, l_checks, cu, cl = case(edit)
        checks = {**u_checks, **l_checks}
        assert checks[name] == 0.0, label
        assert min(cu, cl) == 0.0, label
    # what fails with each (a dropped reading is not accepted either; an
    # infinite P or gain spoils what follows): nothing else
    company = {"screened": {"accepted"}, "finite": None, "law_finite": None, "accepted": None}
    for label, edit in cases.items():
        name = label.strip()
        if company.get(name, set()) is None:
            continue
        u_checks, l_checks, _, _ = case(edit)
        failed = {k for k, v in {**u_checks, **l_checks}.items() if v == 0.0}
        assert failed == {name} | company.get(name, set()), (label, failed)

    def one_short(p, u, l):              # the (n - 1)-th: not yet
        stuck_reading(p, u, l)
        u[12][24 + 2] -= 1
    assert case(one_short)[0]["not_stuck"] == 1.0

    def inside(p, u, l):                 # at the ends of the range: plausible
        u[8][0], u[8][10] = u[11][12], u[11][10]
    assert case(inside)[0]["screened"] == 1.0


def test_the_pivot_and_condition_checks_agree_with_lapack():
    """The checks replacing numpy.linalg.cholesky and numpy.linalg.cond, on
    matrices far from their thresholds (within PIVOT_MARGIN and
    CONDITION_MARGIN of one, a sample goes the step-by-step way)."""
    rng = np.random.default_rng(11)
    n = 9
    P = cs.SX.sym("P", n, n)
    pd = cs.Function("pd", [P], [_cholesky_pivots_ok(P, n, PIVOT_MARGIN)])
    J = cs.SX.sym("J", 6, 6)
    cond, ok = _one_norm_condition(J, 1e-6)
    cond_f = cs.Function("cond", [J], [cond, ok])
    for trial in range(200):
        a = rng.standard_normal((n, n))
        m = a @ a.T + (0.1 if trial % 2 else -0.5) * np.eye(n) * rng.random()
        try:
            np.linalg.cholesky(m)
            lapack = True
        except np.linalg.LinAlgError:
            lapack = False
        mine = bool(float(pd(m)))
        if mine:
            assert lapack, trial         # clean only where LAPACK agrees
        elif lapack:                     # refused with LAPACK succeeding: near the edge only
            assert np.linalg.eigvalsh(m).min() < 1e-6 * np.abs(m).max(), trial
        j = rng.standard_normal((6, 6)) + 3 * np.eye(6)
        c, trusted = (float(v) for v in cond_f(j))
        assert trusted == 1.0
        assert c == pytest.approx(np.linalg.cond(j, 1), rel=1e-9), trial
    assert float(cond_f(np.ones((6, 6)))[1]) == 0.0      # singular: not trusted


def test_the_common_sample_is_clean(params, compiled, monkeypatch):
    """On "step" with the sensors' noise nearly every sample is clean (the
    first and the start are step by step): the fast path is the path taken."""
    seen = {"clean": 0, "tried": 0}
    clean_sample = fast.FastController._clean_sample

    def counted(self, *args):
        out = clean_sample(self, *args)
        seen["tried"] += 1
        seen["clean"] += out is not None
        return out
    monkeypatch.setattr(fast.FastController, "_clean_sample", counted)
    ref = step(params.sample_time).head(1000)
    simulate(ref, params, CompiledBackend(compiled), SimOptions(seed=5))
    assert seen["clean"] >= 0.99 * (len(ref.t) - 1), seen


def test_a_tuning_without_mean_steps_is_never_on_the_fast_path(compiled):
    """The paper's mode (no mean steps: fast_predict does not cover it) steps
    through the reference's methods."""
    ctl = fast.FastController(CompiledBackend(compiled), paper=True)
    assert ctl._fast is None and not ctl._ready()


@pytest.mark.slow
def test_the_fast_estimator_does_not_depend_on_the_parameters_values(params):
    """stewart_fast.c after its header is the same for other masses, inertias
    and sample times (its library is then built once per machine), and the
    committed one's."""
    def body_key(p):
        files = codegen.render(p)
        return fast_source_key(files["stewart_fast.c"].decode())
    shipped = fast_source_key((Path(__file__).resolve().parent.parent / "generated" /
                               "stewart_fast.c").read_text())
    heavier = params.replace(platform_mass=params.platform_mass * 1.3)
    assert body_key(heavier) == shipped


def test_sensors_noisier_than_configured_give_the_references_run(params, compiled, monkeypatch):
    """Readings 4x noisier than the tuning says: every sample is still clean
    (nothing gated), and the NIS runs high, so the surprise test's history and
    running mean, kept by clean samples too, decide whether e's covariance
    restarts (a history kept by the step-by-step samples alone restarts it
    all along): the same estimates and statuses as the reference."""
    ref = step(params.sample_time).head(800)
    backend = CompiledBackend(compiled)
    tried = {"clean": 0}
    clean_sample = fast.FastController._clean_sample

    def counted(self, *args):
        out = clean_sample(self, *args)
        tried["clean"] += out is not None
        return out
    monkeypatch.setattr(fast.FastController, "_clean_sample", counted)
    runs = [simulate(ref, params, backend, SimOptions(controller=c, noise_scale=4.0, seed=3))
            for c in ("python-reference", "python")]
    assert tried["clean"] >= 0.9 * len(ref.t)
    for name in ("xi_hat", "F", "status"):
        a, b = getattr(runs[0], name), getattr(runs[1], name)
        assert np.all(np.abs(b - a) <= 1e-12 * np.maximum(1.0, np.abs(a))), name


def test_two_controllers_in_one_process_keep_their_own_state(params, compiled, monkeypatch):
    """Each controller binds its state and keeps its constants in buffers of
    its own (CompiledFunction.clone): two controllers stepped in turn, one
    without feed-forward and force limits, give what each gives alone (a
    shared buffer would have the first read the second's estimate and
    settings); both take the fast path."""
    backend = CompiledBackend(compiled)
    logs = [simulate(ref.head(300), params, backend, SimOptions(controller="python-reference"))
            for ref in (step(params.sample_time), dancing())]

    def run(ctl, log, k):
        return ctl.step(log.y[k], log.q_des[k], log.qd_des[k], log.qdd_des[k])[1].copy()
    options = ({}, {"feedforward": False, "saturate": False})
    alone = []
    for log, opt in zip(logs, options):
        ctl = fast.FastController(backend, **opt)
        alone.append([run(ctl, log, k) for k in range(300)])
    pair = [fast.FastController(backend, **opt) for opt in options]
    clean_sample, seen = fast.FastController._clean_sample, []
    monkeypatch.setattr(fast.FastController, "_clean_sample",
                        lambda self, *a: seen.append(self) or clean_sample(self, *a))
    for k in range(300):
        for i in (0, 1):
            assert np.array_equal(run(pair[i], logs[i], k), alone[i][k]), (i, k)
    assert seen.count(pair[0]) > 250 and seen.count(pair[1]) > 250
