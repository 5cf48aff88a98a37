"""Apply each mutant of MUTANTS to a scratch copy of the repository and run the
tests that should kill it; print which the suite kills.

    python tests/mutants/run.py [NAME ...]        (make mutants)

A mutant is a plausible bug: one exact text replacement in one file (it must
match exactly once). A mutant is killed when its tests fail. Not part of the
test suite: each mutant rebuilds what it touches (a minute or two each).
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

C_UNIT = ["tests/test_runtime_c.py", "-k", "ctest_unit_tests_pass and host"]
PY_FT = ["tests/test_fault_tolerance.py", "tests/test_fk_control.py"]
MUJOCO = ["tests/test_mujoco_plant.py"]
#: the closed-loop tests on MuJoCo alone (the issue: they must catch a model error too)
MUJOCO_LOOP = ["tests/test_mujoco_plant.py", "-k", "closed_loop"]

DRIVE = ["tests/test_drive.py"]
#: the plant FMU against FMPy and plant_step
FMU = ["tests/test_fmu.py"]
#: the closed-loop FMU against FMPy and the C loop
FMU_LOOP = ["tests/test_fmu_closed_loop.py"]
MODELGEN_CLI = ["tests/test_modelgen_cli.py"]
CLI_OPTIONS = ["tests/test_cli_options.py"]
#: no import inside a function that no listed rule allows
IMPORTS_IN_FUNCTIONS = ["tests/test_imports.py", "-k", "inside_functions_are_listed"]
#: the Python loop's fast path against the reference implementation, step by step and in closed loop
FAST = ["tests/test_fast_controller.py"]
#: the fast sample's checks, each on its own trigger (CasADi functions)
FAST_SAMPLE = ["tests/test_fast_sample.py"]
#: the fast path's generated functions against the reference's, on the CasADi model
FAST_MODEL = ["tests/test_fast_controller.py", "-k", "generated_drift_parity or sparse_ekf_step"]
#: the myrio backend against the faithful fake of NI's C Support (host build)
MYRIO_FAKE = ["tests/test_board_myrio.py", "-k", "test_backend_against_the_fake and host"]
#: the structured EKF against the dense one written out in the test (both runtimes; C alone)
EKF_DENSE = ["tests/test_ekf_structure.py"]
EKF_DENSE_C = ["tests/test_ekf_structure.py", "-k", "dense"]
#: the gyro bias: its estimate and its re-learning on a mismatched plant
GYRO_BIAS = ["tests/test_gyro_bias.py", "-k", "relearnt and wz"]
GYRO_LOCKOUT = ["tests/test_gyro_bias.py", "-k", "jump"]
GYRO_BIAS_GEN = GYRO_BIAS[:1] + ["tests/test_fk_control.py", "-k",
                                 "(relearnt and wz) or physical_tuning_is_consistent"]
#: the leg effectiveness: both runtimes on a weak leg's replayed loop, the 0.3x
#: declaration, the dense EKF (e columns), the tuning's force inputs, the sweep's corner
LEG_PARITY = ["tests/test_leg_effectiveness.py", "-k", "agree_with_a_weak_leg"]
LEG_DECLARED = ["tests/test_leg_effectiveness.py", "-k", "0_3x_its_force_is_declared"]
LEG_SWEEP = ["tests/test_leg_effectiveness.py", "-k", "tracked and 4-0.7-step"]
LEG_GEN = ["tests/test_fk_control.py", "-k", "physical_tuning_is_consistent"]
#: e with delayed fusion (parity through the replayed e columns), and e's
#: restart after a declaration (the fuzzed inputs, then clean data: status 0)
LEG_LATENCY = ["tests/test_latency.py", "-k", "latency_and_a_weak_leg"]
LEG_RESTART = ["tests/test_fault_tolerance.py", "-k", "fuzzed"]
#: a leg that changes mid-run ("dancing", leg 4 at 0.7x from 0.5 s): e's
#: covariance restarted by the update's NIS, and the loss re-learnt
LEG_MIDRUN = ["tests/test_leg_effectiveness.py", "-k", "changes_mid_run and 4-0.7"]
#: e on P16 legs: both runtimes replayed past a 0.3x leg's declaration, the
#: 1.3x corner that cycled before, the 0.3x declaration, the driven maps and
#: duty forces against the drive model
LEG_P16_PARITY = ["tests/test_leg_effectiveness.py", "-k", "agree_with_a_weak_p16_leg"]
LEG_P16_SWEEP = ["tests/test_leg_effectiveness.py", "-k", "duty_is_tracked and 5-1.3-step"]
LEG_P16_DECLARED = ["tests/test_leg_effectiveness.py", "-k", "0_3x_its_duty_is_declared"]
LEG_P16_MAPS = ["tests/test_leg_effectiveness.py", "-k", "driven_input_maps"]
LEG_P16_FORCES = ["tests/test_leg_effectiveness.py", "-k", "duty_forces_match"]
#: d's rotation walking at its own rate: the generated Q_d against the parameter
#: file, and the combined mismatch (centre of mass 1 cm off) on "dancing"
D_ROTATION = ["tests/test_ekf_structure.py", "tests/test_fault_tolerance.py", "-k",
              "walks_at or combined_mismatch_is_tracked"]
#: kinematic calibration: the fit on independent synthetic logs, the table, and
#: both runtimes on the calibrated code (parity and the estimate; slow)
CALIB = ["tests/test_calibration.py"]
CALIB_FIT = CALIB + ["-k", "within_0_3_mm_at_the_sensors_noise or garbage or cover"]
CALIB_RUNTIMES = CALIB + ["-k", "both_runtimes"]
#: the link's attacks (issue 21): the SIL board on loopback, the operator and an attacker
LINK_ATTACKS = ["tests/test_link_attacks.py"]
#: the contracts: regenerated and compared, read back, the sensor model three ways
CONTRACTS = ["tests/test_contracts.py"]
#: both codecs against the committed golden vectors (a layout changed in the definition
#: changes both codecs alike: only fixed bytes tell)
LINK_GOLDEN = ["tests/test_link.py", "-k", "golden"]
LINK_COMMANDS = ["tests/test_link.py", "-k", "commands_upload_and_log_fetch"]
#: the C loop against the Python loop on P16 legs (the potentiometers)
C_LOOP_P16 = ["tests/test_c_loop.py", "-k", "P16"]
BOARD_SIM_P16 = ["tests/test_board.py", "-k", "sil_equals_the_python_simulation and p16 and host"]
LINK_CODEC = ["tests/test_link.py", "-k", "golden or signed_byte"]
#: stuck channels: the issue's rows in the C loop, parity, windows, observability
STUCK = ["tests/test_stuck_channels.py"]
STUCK_ROWS = ["tests/test_stuck_channels.py", "-k", "runs_on_the_rest or without_the_imu"]
STUCK_PARITY = ["tests/test_stuck_channels.py", "-k", "agree_through"]

#: drifting channels: both runtimes through a drift, the closed-loop rows, the CUSUM's parts
DRIFT_PARITY = ["tests/test_drift_channels.py", "-k", "agree_through_a_drift or two_legs"]
DRIFT_ROWS = ["tests/test_drift_channels.py", "-k", "runs_on_the_rest"]
DRIFT_UNIT = ["tests/test_drift_channels.py", "-k", "cusum or restarts or parity_residuals"]

#: delayed fusion (issue 20, latency): parity with latency on, a late group
#: refused, the horizon's estimate at its own sample, the figures
LAT_PARITY = ["tests/test_latency.py", "-k", "agree_with_latency"]
LAT_LATE = ["tests/test_latency.py", "-k", "refused_counted"]
LAT_TIMING = ["tests/test_latency.py", "-k", "own_sample"]
LAT_FIGURES = ["tests/test_latency.py", "-k", "figures and dancing and group"]
#: the board and the link (issue 20, latency): the injected delay's age in the
#: SIL run (slow: a generated variant), the link's clock estimate and IMU gates
#: (the C unit test and the end-to-end test), the delay fault's start
BOARD_AGES = ["tests/test_board.py", "-k", "tracks_as_the_sim"]
LINK_CLOCK = ["tests/test_link.py", "-k", "age_from_the_pcs or golden_vectors_on_host"]
LINK_CLOCK_E2E = ["tests/test_link.py", "-k", "age_from_the_pcs"]
DELAY_START = ["tests/test_faults.py", "-k", "delay"]
DELAY_START_C = ["tests/test_c_loop.py", "-k", "late and start"]

#: the myRIO build for NI Linux RT (issue 22): every ARM artifact's glibc
#: versions, attributes and math; NI's sources as they are (shim, layout)
GLIBC_ARTIFACTS = ["tests/test_glibc_versions.py", "-k", "every_arm_artifact"]
NI_SOURCES = ["tests/test_board_myrio.py", "-k", "given_ni_sources"]
NI_LAYOUT = ["tests/test_board_myrio.py", "-k", "another_c_support_layout"]

#: name, file, old text, new text, the tests that should kill it
#: the HMI's guard (issue 21): token, Host, Origin, POST type and size, cookie
#: (on a recording source: nothing to compile)
HMI_GUARD = ["tests/test_hmi.py", "-k", "(wrong_token or rebinding or cross_origin or simple_cross "
             "or oversized or http_only)"]
#: the HMI's upload checks: the limits before the spline, the check in a thread
#: runtime_py deploy against the test's own sshd
DEPLOY = ["tests/test_deploy.py"]
HMI_UPLOAD = ["tests/test_hmi.py", "-k", "upload_limits or link_source_is_checked"]
#: the page's logic in chromium on a SIL board whose telemetry's clock the test
#: can stop (the host build of stewart_board is made in the mutant's copy)
HMI_PAGE = ["tests/test_hmi_browser.py", "-k", "page_logic"]

#: stewart_board --self-test, --timing, --check-wiring (the sim backend, host)
DAY_ONE_SELF_TEST = ["tests/test_board_day_one.py", "-k", "self_test"]
DAY_ONE_TIMING = ["tests/test_board_day_one.py", "-k", "timing_on_the_host"]
DAY_ONE_WIRING = ["tests/test_board_day_one.py", "-k", "check_wiring"]
#: the loop's margins, design, force-delay (the simulated breaking delay: slow)
MARGINS = ["tests/test_margins.py", "-m", "not slow"]
MARGINS_SIM = ["tests/test_margins.py", "-k", "simulated_loop_breaks"]
#: issue 25's warts
WARTS_CSV = ["tests/test_cli_errors.py", "-k", "margin or well_formed"]
WARTS_IDENTIFY = ["tests/test_identify.py", "-k", "random_data"]
WARTS_PLOTS = ["tests/test_plots.py"]

MUTANTS = [
    ("identify: a fitted parameter's wide interval accepted", "runtime_py/identify/fit.py",
     "                and e.ci > MAX_RELATIVE_INTERVAL * abs(e.value)]",
     "                and False]", WARTS_IDENTIFY),
    ("trajectory check: the controller's leg margin left out", "runtime_py/sim/scenarios.py",
     "    lo, hi = params.min_length + LEG_LENGTH_MARGIN, params.max_length - LEG_LENGTH_MARGIN",
     "    lo, hi = params.min_length, params.max_length", WARTS_CSV),
    ("trajectory parse: numpy's comment lines skipped", "runtime_py/sim/scenarios.py",
     'dtype=float, comments=None,', 'dtype=float,', WARTS_CSV),
    ("plots: the estimate drawn under the truth", "runtime_py/report/plots.py",
     '    ax.plot(t, est, color="tab:blue", lw=0.8, zorder=3, label="estimate (EKF)")',
     '    ax.plot(t, est, color="tab:blue", lw=0.8, zorder=1, label="estimate (EKF)")',
     WARTS_PLOTS),
    ("margins: the cut loop closed with negative feedback", "runtime_py/studies/margins.py",
     "        return control.feedback(self.plant, self.controller, sign=1)",
     "        return control.feedback(self.plant, self.controller, sign=-1)", MARGINS),
    ("margins: the delay margin is the phase margin, not over the crossover",
     "runtime_py/studies/margins.py",
     "        if pm / w < best[0]:\n            best = (pm / w, w)\n    return best\n\n\ndef uniform",
     "        if pm < best[0]:\n            best = (pm, w)\n    return best\n\n\ndef uniform", MARGINS),
    ("margins: an axis broken with the others open", "runtime_py/studies/margins.py",
     "    return m[:, i, i] - np.einsum(", "    return m[:, i, i] + 0 * np.einsum(", MARGINS),
    ("margins: the forces' fraction of a sample late dropped", "runtime_py/studies/margins.py",
     "    taps = {whole: 1.0 - frac, whole + 1: frac}", "    taps = {whole: 1.0, whole + 1: 0.0}",
     MARGINS),
    ("force-delay: the fraction of a sample dropped", "runtime_py/sim/faults.py",
     "            if frac:\n                u += frac", "            if False:\n                u += frac",
     MARGINS),
    ("design: the velocity weight without the 2 kp of the Riccati equation",
     "runtime_py/studies/design.py",
     "    return r * wn ** 4, max(0.0, 2.0 * r * wn ** 2 * (2.0 * damping ** 2 - 1.0))",
     "    return r * wn ** 4, max(0.0, 2.0 * r * wn ** 2 * (2.0 * damping ** 2))", MARGINS),
    ("delay study: a run that stops counts as holding", "runtime_py/studies/delay.py",
     "    if stopped is not None or result is None:\n        return True",
     "    if stopped is not None or result is None:\n        return False", MARGINS_SIM),
    ("drive efficiency: driving and back-driven swapped", "modelgen/drive.py",
     "    w = 0.5 * (1 + cs.tanh(force * s_dot / d.power_smoothing))",
     "    w = 0.5 * (1 - cs.tanh(force * s_dot / d.power_smoothing))", DRIVE),
    ("drive: reflected inertia's coupling sign flipped", "modelgen/physics.py",
     "    rhs_f = f_net - m_r * (cs.mtimes(J_x, minv_b) + jdot_qd)",
     "    rhs_f = f_net + m_r * (cs.mtimes(J_x, minv_b) + jdot_qd)", DRIVE),
    ("drive efficiency picked by the motor's power", "modelgen/physics.py",
     "        resid = drv.efficiency_factor(dp, F_x, sd_x) * F_x + cs.mtimes(a_m, F_x) - rhs_f",
     "        resid = drv.efficiency_factor(dp, f_mot, sd_x) * F_x + cs.mtimes(a_m, F_x) - rhs_f",
     DRIVE),
    ("legs' Coriolis term: sign flipped", "modelgen/model.py",
     "             - cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))",
     "             + cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))", MUJOCO),
    ("leg parts' inertia missing", "modelgen/physics.py",
     "    k_rot = p.top_mass * p.top_com_distance ** 2 + p.top_inertia + p.bottom_inertia",
     "    k_rot = p.top_mass * p.top_com_distance ** 2", MUJOCO),
    ("legs' Coriolis term: sign flipped (closed loop only)", "modelgen/model.py",
     "             - cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))",
     "             + cs.gradient(t_leg, qp) + cs.gradient(v_leg, qp))", MUJOCO_LOOP),
    ("leg parts' inertia missing (closed loop only)", "modelgen/physics.py",
     "    k_rot = p.top_mass * p.top_com_distance ** 2 + p.top_inertia + p.bottom_inertia",
     "    k_rot = p.top_mass * p.top_com_distance ** 2", MUJOCO_LOOP),
    ("C saturation: +50 N clamped to -50 N", "runtime_c/src/controller/law.c",
     "else if (f[i] > STEWART_MAX_FORCE) { f[i] = STEWART_MAX_FORCE; saturated = 1; }",
     "else if (f[i] > STEWART_MAX_FORCE) { f[i] = STEWART_MIN_FORCE; saturated = 1; }", C_UNIT),
    ("C predicts with u when saturated", "runtime_c/src/controller/law.c",
     "if (tu->predict_with_u || !saturated) {", "if (tu->predict_with_u || saturated >= 0) {",
     C_UNIT),
    ("Python predicts with u when saturated", "runtime_py/reference/law.py",
     "a = u if self.paper else u_applied", "a = u",
     ["tests/test_runtime_io.py::test_force_saturation"]),
    ("Python update: g = P h / s, not / sqrt(s)", "modelgen/ekf_kernels.py",
     "    g = ph * (1 / cs.sqrt(s_safe))", "    g = ph * (1 / s_safe)", EKF_DENSE),
    ("C prediction: the d columns of [F G] left out", "runtime_c/src/controller/ekf.c",
     "        for (int k = j + 1; k < nd; ++k) {",
     "        for (int k = j + 1; k < nd && k < NX; ++k) {",
     EKF_DENSE_C),
    ("C prediction: the d rows' cross-covariance from the first rows of L only", "runtime_c/src/controller/ekf.c",
     "        for (int k = 0; k <= m && k < nd; ++k) {", "        for (int k = 0; k <= m && k < NX; ++k) {",
     EKF_DENSE_C),
    ("C predicts from a re-initialization's stale factor", "runtime_c/src/controller/api.c",
     "w->factored = (sm->pd && !sm->reinit) ? 1.0 : 0.0;", "w->factored = sm->pd ? 1.0 : 0.0;",
     PY_FT),
    ("C prediction: Q_dd left out", "runtime_c/src/controller/ekf.c",
     "pn[m + NE * k] = p[m + NE * k] + qd[(m - NX) + NR * (k - NX)];",
     "pn[m + NE * k] = p[m + NE * k] + 0.0 * qd[(m - NX) + NR * (k - NX)];", EKF_DENSE_C),
    ("Python: the gyro bias left out of the gyro's measurement model", "modelgen/model.py",
     "    return cs.vertcat(y[:GYRO_CHANNELS[0]], y[GYRO_CHANNELS[0]:] + x[BIAS:BIAS + NB])",
     "    return cs.vertcat(y[:GYRO_CHANNELS[0]], y[GYRO_CHANNELS[0]:] + 0 * x[BIAS:BIAS + NB])",
     GYRO_BIAS),
    ("the gyro bias's random walk dropped from Q", "modelgen/control_design.py",
     "    q_b = params.gyro_bias_rate_std ** 2 * dt",
     "    q_b = 0.0 * params.gyro_bias_rate_std ** 2 * dt", GYRO_BIAS_GEN),
    ("C update: the gyro bias's columns skipped", "runtime_c/src/controller/ekf.c",
     "            if (cj >= n) continue;                   /* a gyro bias not estimated: 0 */",
     "            if (cj >= n || cj >= NX + NQ) continue;", EKF_DENSE_C),
    ("C: a gated gyro's bias never restarts", "runtime_c/src/controller/ekf.c",
     "        if (c->gyro_gated[a] < STEWART_REINIT_SAMPLES) continue;",
     "        if (c->gyro_gated[a] < STEWART_REINIT_SAMPLES || 1) continue;", GYRO_LOCKOUT),
    ("Python: a gated gyro's bias never restarts", "runtime_py/reference/ekf.py",
     "            if self.gyro_gated[a] >= self.reinit_samples:",
     "            if self.gyro_gated[a] >= self.reinit_samples and False:", GYRO_LOCKOUT),
    ("C update: the odd last state's gain dropped", "runtime_c/src/controller/ekf.c",
     "            x[n - 1] += pht * step;", "            x[n - 1] += 0.0 * pht * step;", EKF_DENSE_C),
    ("C prediction: the odd last row's cross-covariance zeroed", "runtime_c/src/controller/ekf.c",
     "        for (int i = 0; i < NX; ++i) pn[m + NE * i] = r0[i];",
     "        for (int i = 0; i < NX; ++i) pn[m + NE * i] = 0.0 * r0[i];", EKF_DENSE_C),
    ("C update: whole columns downdated below the diagonal only", "runtime_c/src/controller/linalg.h",
     "        for (int v = 0; v < n2; ++v) sl_store2(aj + 2 * v, sl_msub2(",
     "        for (int v = j / 2; v < n2; ++v) sl_store2(aj + 2 * v, sl_msub2(",
     EKF_DENSE_C),
    ("C update: P h^T reads a lower-stored column's stale upper part", "runtime_c/src/controller/ekf.c",
     "for (int r = 0; r < cj; ++r) col[r] = p[cj + NE * r];",
     "for (int r = 0; r < cj; ++r) col[r] = pj[r];", EKF_DENSE_C),
    ("C update: the lower-stored columns not downdated", "runtime_c/src/controller/linalg.h",
     "            sl_store2(aj + 2 * v, sl_msub2(sl_load2(aj + 2 * v), gv[v], gj));",
     "            sl_store2(aj + 2 * v, sl_msub2(sl_load2(aj + 2 * v), gv[v], sl_scale2(gj, 0.0)));",
     EKF_DENSE_C),
    ("C update: the legs' deferred downdates never applied", "runtime_c/src/controller/ekf.c",
     "    if (n_pending) sl_sym_downdate_rest(n, NQ, p, NE, pending, NE, n_pending);",
     "    if (0) sl_sym_downdate_rest(n, NQ, p, NE, pending, NE, n_pending);",
     ["tests/test_fault_tolerance.py", "-k", "agree_under_faults"]),   # only with the rates dropped
    ("C update: a body rate read before the deferred downdates are applied",
     "runtime_c/src/controller/ekf.c",
     "        if (!whole_only && n_pending) {", "        if (0 && !whole_only && n_pending) {",
     EKF_DENSE_C),
    ("C update: a deferred downdate's second column skips the vectors", "runtime_c/src/controller/linalg.h",
     "            c1[v] = sl_msub2(c1[v], t, g1);",
     "            c1[v] = sl_msub2(c1[v], t, sl_scale2(g1, 0.0));", C_UNIT),
    ("C commit: the step's covariance slot never becomes the committed one",
     "runtime_c/src/controller/ekf.c",
     "    if (tu->disturbance) sc_work_of(c)->cov_in_slot = sc_work_of(c)->cov_in_slot == 1.0 ? 0.0 : 1.0;",
     "    if (tu->disturbance) sc_work_of(c)->cov_in_slot = sc_work_of(c)->cov_in_slot;", EKF_DENSE_C),
    ("C read-out: a lower-stored column's stale upper part read", "runtime_c/src/controller/api.c",
     "                dst[i + n * j] = (j < NQ || i >= j) ? p[i + NE * j] : p[j + NE * i];",
     "                dst[i + n * j] = p[i + NE * j];", EKF_DENSE_C),
    ("C update: downdate P + g g^T", "runtime_c/src/controller/linalg.h",
     "n2; ++v) sl_store2(aj + 2 * v, sl_msub2(sl_load2(aj + 2 * v), gv[v], gj));",
     "n2; ++v) sl_store2(aj + 2 * v, sl_madd2(sl_load2(aj + 2 * v), gv[v], gj));", C_UNIT),
    # the half-done estimate committed where a reader sees it (x_now): writing c->x alone
    # is not observable, the lost estimate is re-initialized from the home pose first
    ("C commits the estimate on STEWART_ERR_NUMERIC", "runtime_c/src/controller/ekf.c",
     "        sc_lose(c, sm->k);                      /* the next good legs re-initialize */\n"
     "        sm->happened |= HAPPENED(STEWART_ERR_NUMERIC);\n",
     "        sc_lose(c, sm->k);                      /* the next good legs re-initialize */\n"
     "        memcpy(c->x, x, sizeof c->x);\n        memcpy(c->x_now, x, sizeof c->x_now);\n"
     "        sm->happened |= HAPPENED(STEWART_ERR_NUMERIC);\n", C_UNIT),
    ("C roll plausibility check removed", "runtime_c/src/controller/ekf.c",
     "            else if (i < 8) ok = fabs(y[i]) <= STEWART_MAX_TILT_ANGLE;",
     "            else if (i == 7) ok = fabs(y[i]) <= STEWART_MAX_TILT_ANGLE;", C_UNIT),
    ("Python roll plausibility check removed", "runtime_py/reference/controller.py",
     "        plausible[6:8] = np.abs(y[6:8]) <= MAX_TILT_ANGLE",
     "        plausible[6:8] = np.abs(y[6:8]) <= [np.inf, MAX_TILT_ANGLE]",
     ["tests/test_fault_tolerance.py", "-k", "agree_under_faults"]),
    ("C gate removed", "runtime_c/src/controller/ekf.c",
     "        if (tu->gate > 0.0 && !(nu * nu <= tu->gate * tu->gate * s)) {",
     "        if (0) {", C_UNIT),
    ("C drops the whole update on one bad channel", "runtime_c/src/controller/ekf.c",
     "        if (!usable[i]) continue;", "        if (!usable[i]) break;", C_UNIT),
    ("C never re-initializes a lost estimate", "runtime_c/src/controller/ekf.c",
     "    if (!c->started || sm->lost) return", "    if (!c->started) return", C_UNIT),
    ("C condition limit ignored", "runtime_c/src/controller/law.c",
     "    if (!(cond <= STEWART_MAX_JACOBIAN_CONDITION)) return STEWART_ERR_ILL_CONDITIONED;",
     "    (void)cond;", C_UNIT),
    ("C conditions: the worst status's bit alone", "runtime_c/src/controller/api.c",
     "    c->conditions = happened;", "    c->conditions = 1u << most_severe(happened);", C_UNIT),
    ("Python conditions: the worst status's bit alone", "runtime_py/reference/controller.py",
     "        self.conditions = sum(1 << code for code in happened)",
     "        self.conditions = 1 << most_severe(sum(1 << code for code in happened))",
     ["tests/test_fault_tolerance.py", "-k", "hide_a_gated"]),
    ("C loop: conditions not recorded", "runtime_c/src/sim/stewart_sim.c",
     "        if (out->conditions &&", "        if (0 &&",
     ["tests/test_c_loop.py", "-k", "every_condition"]),
    ("supervisor: re-initialization read from the conditions only, not the status",
     "runtime_c/apps/board/supervisor.c",
     "    const uint32_t seen = out->conditions | (st >= 0 && st < 32 ? 1u << st : 0u);",
     "    const uint32_t seen = out->conditions;", C_UNIT),
    ("supervisor: the status alone, the conditions ignored", "runtime_c/apps/board/supervisor.c",
     "    const uint32_t seen = out->conditions | (st >= 0 && st < 32 ? 1u << st : 0u);",
     "    const uint32_t seen = (st >= 0 && st < 32 ? 1u << st : 0u);", C_UNIT),
    ("supervisor: a skipped period does not break the re-initialization run",
     "runtime_c/apps/board/supervisor.c",
     "(sv->reinit_run > 0 && period == sv->reinit_last + 1)", "(sv->reinit_run > 0)", C_UNIT),
    ("C law: the 1 / (1 + e_hat) compensation dropped", "runtime_c/src/controller/law.c",
     "        double fc = f[i] / k;", "        double fc = f[i];", LEG_SWEEP),
    ("Python law: the 1 / (1 + e_hat) compensation dropped", "runtime_py/reference/law.py",
     "        f_cmd = f_des / k", "        f_cmd = f_des / 1.0", LEG_PARITY),
    ("C prediction: the e columns of [F G] with their sign flipped", "runtime_c/src/controller/ekf.c",
     "                phi[r + NX * (EFF + l)] = (ga[k] + w * (gb[k] - ga[k])) * forces[l];",
     "                phi[r + NX * (EFF + l)] = -(ga[k] + w * (gb[k] - ga[k])) * forces[l];",
     EKF_DENSE_C),
    ("Python prediction: the e columns of Phi left out", "runtime_py/reference/ekf.py",
     "            phi[:12, EFF:EFF + NEF] = force_columns(self.tuning, x[2], effort,",
     "            phi[:12, EFF:EFF + NEF] = 0.0 * force_columns(self.tuning, x[2], effort,",
     EKF_DENSE),
    ("generator: the force inputs' sign flipped", "modelgen/control_design.py",
     "        gfs.append(exact.matmul(phis[-1][:12, 12:12 + ND], m_inv_jt))",
     "        gfs.append(-exact.matmul(phis[-1][:12, 12:12 + ND], m_inv_jt))", LEG_GEN),
    ("C: a weak leg never declared", "runtime_c/src/controller/api.c",
     "        for (int l = 0; l < NEF; ++l) weak |= xn[EFF + l] < STEWART_LEG_WEAK_EFFECTIVENESS;",
     "        for (int l = 0; l < NEF; ++l) weak |= 0 && xn[EFF + l] < STEWART_LEG_WEAK_EFFECTIVENESS;",
     LEG_DECLARED),
    ("Python: a weak leg never declared", "runtime_py/reference/controller.py",
     "            happened.add(WARN_LEG_WEAK)            # a leg under half its force (or e restarted)",
     "            pass", LEG_PARITY),
    ("delayed fusion (Python): the replay's e columns dropped", "runtime_py/reference/ekf.py",
     "            phi[:12, EFF:EFF + NEF] = force_columns(self.tuning, x_law[2],",
     "            phi[:12, EFF:EFF + NEF] = 0.0 * force_columns(self.tuning, x_law[2],",
     LEG_LATENCY),
    ("delayed fusion (C): the replay's e columns dropped", "runtime_c/src/controller/ekf.c",
     "                xp[r] += (ga[k] + w * (gb[k] - ga[k])) * f[l] * d;",
     "                xp[r] += 0.0 * (ga[k] + w * (gb[k] - ga[k])) * f[l] * d;", LEG_LATENCY),
    ("Python: e never restarts after a declaration", "runtime_py/reference/ekf.py",
     "        if self.weak_run < self.reinit_samples:", "        if True:", LEG_RESTART),
    ("C: e never restarts after a declaration", "runtime_c/src/controller/ekf.c",
     "    if (c->weak_run < STEWART_REINIT_SAMPLES) return;", "    if (1) return;", LEG_RESTART),
    ("C: e's covariance never restarts on a surprise", "runtime_c/src/controller/ekf.c",
     "    if (!(c->surprise_n == N && total > limit * N)) return;",
     "    if (1) return;", LEG_MIDRUN),
    # (the mid-run run passes with e's correlations with xi and d kept: what
    # breaks it is keeping e's own, measured in the Python loop; the C
    # runtime must drop them all, as Python does: parity)
    ("C: the surprise restart keeps e's correlations with xi and d", "runtime_c/src/controller/ekf.c",
     "        for (int k = 0; k < b; ++k) p[b + NE * k] = 0.0;\n"
     "        for (int r = b; r < NE; ++r) p[r + NE * b] = 0.0;\n    }\n"
     "    for (int b = EFF; b < EFF + NEF; ++b)\n        p[b + NE * b] = STEWART_EFFECTIVENESS_RELEARN_SHARE",
     "        for (int k = EFF; k < b; ++k) p[b + NE * k] = 0.0;\n"
     "        for (int r = b; r < NE; ++r) p[r + NE * b] = 0.0;\n    }\n"
     "    for (int b = EFF; b < EFF + NEF; ++b)\n        p[b + NE * b] = STEWART_EFFECTIVENESS_RELEARN_SHARE",
     LEG_PARITY),
    ("tiers: a test parametrized on the myRIO build not marked qemu", "tests/conftest.py",
     'TIER_PARAMETERS = {"myrio": "qemu", "arm": "qemu", "sanitized": "sanitize"}',
     'TIER_PARAMETERS = {"arm": "qemu", "sanitized": "sanitize"}', ["tests/test_tiers.py"]),
    ("tiers: the browser tests left in the fast tier", "tests/test_hmi_browser.py",
     "pytestmark = pytest.mark.browser   # the tier: chromium",
     "pytestmark = []   # the tier: chromium", ["tests/test_tiers.py"]),
    ("build: a folder built once is never built again (inputs not compared)",
     "runtime_py/native/c_build.py", "    if _BUILT.get(key) == (inputs, _configured_at(out)):",
     "    if key in _BUILT:", ["tests/test_builds.py", "-k", "second_build"]),
    ("build: NI's source folder (-DNAME=DIR) left out of the inputs",
     "runtime_py/native/c_build.py", "    roots = [SOURCE, Path(generated)]\n    roots += ",
     "    roots = [SOURCE, Path(generated)]\n    roots = roots or ", ["tests/test_builds.py", "-k", "second_build"]),
    ("build: the generated code compiled where it is under a launcher (no copy)",
     "runtime_c/CMakeLists.txt",
     'if(CMAKE_C_COMPILER_LAUNCHER AND NOT MYRIO_COMPILER STREQUAL "zig")',
     'if(FALSE)', ["tests/test_builds.py", "-k", "ccache"]),
    ("build: the copy for zig too (its cache keys on the path)",
     "runtime_c/CMakeLists.txt",
     'if(CMAKE_C_COMPILER_LAUNCHER AND NOT MYRIO_COMPILER STREQUAL "zig")',
     'if(CMAKE_C_COMPILER_LAUNCHER)', ["tests/test_builds.py", "-k", "ccache"]),
    ("sanitized: the pointer checks dropped for the code written by hand too",
     "runtime_c/CMakeLists.txt",
     "  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)",
     "  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer\n"
     "                      -fno-sanitize=alignment,null,pointer-overflow,object-size)",
     ["tests/test_builds.py", "-k", "sanitized_build_drops"]),
    ("builds: the runtime's folders without ccache (make run's compiles not reused)",
     "runtime_py/native/c_build.py", "        launcher = ccache\n", "        launcher = None\n",
     ["tests/test_builds.py", "-k", "through_ccache"]),
    ("builds: ccache's own default cache, not the build root's",
     "runtime_py/native/c_build.py",
     '        env.setdefault("CCACHE_DIR", str(paths.build_root() / "ccache"))\n', "",
     ["tests/test_builds.py", "-k", "through_ccache"]),
    ("builds: launcher=False lets the environment's launcher in",
     "runtime_py/native/c_build.py", '        launcher = ""            # none',
     '        launcher = None            # none', ["tests/test_builds.py", "-k", "through_ccache"]),
    ("lab: a latency folder named by the variant alone (another generator's reused)",
     "runtime_py/studies/lab.py", "    for name in GENERATED_FILES:\n        key.update(",
     "    for name in ():\n        key.update(", ["tests/test_study_lab.py", "-k", "named_by"]),
    ("paper mode, drive stage: the last height's driven acceleration (C: the first)",
     "runtime_py/reference/ekf.py", "driven_accelerations=driven_accelerations[:1])",
     "driven_accelerations=driven_accelerations[-1:])",
     ["tests/test_leg_effectiveness.py", "-k", "papers_law"]),
    ("C: the update's NIS not summed (no surprise ever)", "runtime_c/src/controller/ekf.c",
     "        *nis += nu * nu / s;", "        *nis += 0.0 * nu * nu / s;", LEG_MIDRUN),
    ("C: the surprise's limit not raised with the NIS's running mean",
     "runtime_c/src/controller/ekf.c",
     "    double limit = STEWART_EFFECTIVENESS_SURPRISE_RATIO * c->nis_mean;",
     "    double limit = 0.0 * c->nis_mean;", ["tests/test_fault_tolerance.py", "-k", "five_times"]),
    ("Python: e's covariance never restarts on a surprise", "runtime_py/reference/ekf.py",
     "        if not (len(h) == EFFECTIVENESS_SURPRISE_CYCLES",
     "        if True or not (len(h) == EFFECTIVENESS_SURPRISE_CYCLES", LEG_PARITY),
    ("C drive stage: the duty not divided by 1 + e_hat", "runtime_c/src/controller/law.c",
     "        double v = fabs(ff[l]) >= 1.0 ? duty[l] : duty[l] / gain;",
     "        double v = duty[l];", LEG_P16_SWEEP),
    ("Python drive stage: the duty not divided by 1 + e_hat", "runtime_py/reference/law.py",
     "        scaled = np.where(np.abs(ff) >= 1.0, duty, duty / gain)",
     "        scaled = duty", LEG_P16_PARITY),
    ("C: driven legs' e columns from the ideal legs' force inputs",
     "runtime_c/src/controller/ekf.c",
     "    return c->drive != STEWART_DRIVE_STAGE_NONE ? tu->driven_force_inputs : tu->force_inputs;",
     "    return tu->force_inputs;", LEG_P16_PARITY),
    ("Python drive stage: a clipped feed-forward duty divided too", "runtime_py/reference/law.py",
     "        scaled = np.where(np.abs(ff) >= 1.0, duty, duty / gain)",
     "        scaled = duty / gain", ["tests/test_actuators.py", "-k", "without_the_governor"]),
    ("Python: driven legs' e columns from the ideal legs' force inputs", "runtime_py/reference/ekf.py",
     "    table = tuning.driven_force_inputs if driven else tuning.force_inputs",
     "    table = tuning.force_inputs", LEG_P16_PARITY),
    ("C: driven legs' effort left at 0 (e not estimated)", "runtime_c/src/controller/api.c",
     "        memcpy(c->drive_effort, w->effort, sizeof c->drive_effort);",
     "        memset(c->drive_effort, 0, sizeof c->drive_effort);", LEG_P16_DECLARED),
    ("C: the servo's force left out of the prediction", "runtime_c/src/controller/law.c",
     "(STEWART_DRIVE_SERVO_PREDICTION_SHARE * extra[l]);", "(0.0 * extra[l]);", LEG_P16_PARITY),
    ("Python duty forces: the dead zone's slope left out", "runtime_py/reference/law.py",
     "    slope = 1.0 - 0.5 * (hi / np.sqrt(hi_sq) - lo / np.sqrt(lo_sq))",
     "    slope = 1.0", LEG_P16_FORCES),
    ("generator: the rotor's inertia left out of the driven map", "modelgen/control_design.py",
     "    screw = drive.reflected_inertia * leg_mobility + k0 * np.eye(NEF)",
     "    screw = 0.0 * leg_mobility + k0 * np.eye(NEF)", LEG_P16_MAPS),
    ("analysis: e's bookkeeping eigenvalues (1) counted as a mode of the loop",
     "runtime_py/studies/analysis.py", "        x_hat2[EFF:EFF + NEF] = 0.0   # e: held (the docstring)",
     "        pass", ["tests/test_closed_loop.py", "-k", "paper_loop_is_unstable"]),
    ("generator: d's rotation walks at the translation's rate", "modelgen/params.py",
     "        return np.array([self.disturbance_rate_std] * 3 + [self.rotational_disturbance_rate_std] * 3)",
     "        return np.array([self.disturbance_rate_std] * 6)", D_ROTATION),
    ("generator: d's translation and rotation rates swapped", "modelgen/params.py",
     "        return np.array([self.disturbance_rate_std] * 3 + [self.rotational_disturbance_rate_std] * 3)",
     "        return np.array([self.rotational_disturbance_rate_std] * 3 + [self.disturbance_rate_std] * 3)",
     D_ROTATION),
    ("consistency study: the truth's walk at one rate for all six", "runtime_py/studies/consistency.py",
     "    steps = rng.standard_normal((n, 6)) * (np.asarray(rate_std, dtype=float) * np.sqrt(dt))",
     "    steps = rng.standard_normal((n, 6)) * (np.max(rate_std) * np.sqrt(dt))",
     ["tests/test_consistency.py", "-k", "walk"]),
    ("C: a restarted e's declaration not held", "runtime_c/src/controller/ekf.c",
     "    c->weak_hold = STEWART_REINIT_SAMPLES;", "    c->weak_hold = 0;", LEG_DECLARED),
    ("Python: a restarted e's declaration not held", "runtime_py/reference/ekf.py",
     "        self.weak_hold = self.reinit_samples", "        self.weak_hold = 0", LEG_PARITY),
    ("supervisor: a weak leg not faulted", "runtime_c/apps/board/supervisor.c",
     "    if (seen & (1u << STEWART_WARN_LEG_WEAK)) {", "    if (0) {", C_UNIT),
    ("calibration: the Python runtime adds the leg offset", "runtime_py/reference/controller.py",
     "            y[:6] -= self.leg_offset", "            y[:6] += self.leg_offset",
     CALIB_RUNTIMES),
    ("calibration: the C runtime ignores the leg offset", "runtime_c/src/controller/api.c",
     "    for (int l = 0; l < NL; ++l) y_cal[l] -= STEWART_LEG_LENGTH_OFFSET[l];",
     "    for (int l = 0; l < NL; ++l) (void)STEWART_LEG_LENGTH_OFFSET[l];", CALIB_RUNTIMES),
    ("calibration: the generator never emits the offset", "modelgen/constants_emit.py",
     "    if leg_offset:\n        arrays.append(",
     "    if False:\n        arrays.append(", CALIB + ["-k", "generator_emits"]),
    ("calibration: platform joint corrections not applied", "modelgen/params.py",
     "        plat = plat + calibration[\"platform_joint_correction\"]",
     "        plat = plat", CALIB + ["-k", "moves_the_joints"]),
    ("calibrate: the model's offset sign flipped", "runtime_py/identify/calibration.py",
     "        out[j, :6] = np.linalg.norm(legs, axis=1) + o",
     "        out[j, :6] = np.linalg.norm(legs, axis=1) - o", CALIB_FIT),
    ("calibrate: intervals without the residual variance", "runtime_py/identify/calibration.py",
     "    cov = scale ** 2 * np.linalg.inv(info)",
     "    cov = np.linalg.inv(info)", CALIB_FIT),
    ("calibrate: the rank check dropped", "runtime_py/identify/calibration.py",
     "    if not condition < MAX_CONDITION:", "    if False:", CALIB_FIT),
    ("calibrate: the residual check dropped", "runtime_py/identify/calibration.py",
     "    if not scale < MAX_RESIDUAL_SCALE:", "    if False:", CALIB_FIT),
    ("C stuck test: window widened", "runtime_c/src/controller/ekf.c",
     "                if (c->stuck_repeats[i] + 1 >= n) {",
     "                if (c->stuck_repeats[i] + 1 >= 20 * n) {", STUCK_ROWS),
    ("C stuck test: a flagged channel still fused", "runtime_c/src/controller/ekf.c",
     "        if (c->isolated[i] || c->drifting[i]) {     /* stuck, or drifting (drift_tests) */\n"
     "            usable[i] = 0;\n",
     "        if (c->isolated[i] || c->drifting[i]) {     /* stuck, or drifting (drift_tests) */\n",
     STUCK_ROWS),
    ("C stuck test: the observability check dropped", "runtime_c/src/controller/ekf.c",
     "        if (!pose_observable(c, usable)) sm->happened",
     "        if (0 && !pose_observable(c, usable)) sm->happened", STUCK_ROWS),
    ("C stuck test: any frame counts (noise-free inputs isolate)",
     "runtime_c/src/controller/ekf.c",
     "        if (fresh && n > 0) {", "        if (n > 0) {", C_UNIT),
    ("Python stuck test: a flagged channel still fused", "runtime_py/reference/controller.py",
     "        usable = screened & ~isolated", "        usable = screened.copy()", STUCK_PARITY),
    ("Python stuck test: re-admitted without hysteresis", "runtime_py/reference/channel_health.py",
     "                if self.clean[i] >= READMIT_SAMPLES:", "                if self.clean[i] >= 1:",
     STUCK_PARITY),
    ("Python stuck test: the P16 legs' ADC quantum ignored", "runtime_py/reference/channel_health.py",
     "        quantum = adc_lsb(",
     "        quantum = 0.0 * adc_lsb(", STUCK),
    ("Python observability: always observable", "runtime_py/reference/channel_health.py",
     "    return bool(np.all(part <= OBSERVABLE_STD_GROWTH ** 2 * full))", "    return True", STUCK),
    ("supervisor: [board] reinit_budget_s ignored (0.5 s whatever it says)",
     "runtime_c/apps/board/supervisor.c",
     "    cfg->reinit_budget = (int32_t)ceil(STEWART_BOARD_REINIT_BUDGET_S * r);\n", "",
     ["tests/test_board_myrio.py", "-k", "other_configuration"]),
    ("supervisor: WARN_UNOBSERVABLE not a fault", "runtime_c/apps/board/supervisor.c",
     "    if (seen & (1u << STEWART_WARN_UNOBSERVABLE)) {", "    if (0) {", C_UNIT),
    ("delayed fusion (Python): the horizon's own sample fused again, one sample off",
     "runtime_py/reference/controller.py", "        slot = (h + 1) % self.buffer_samples",
     "        slot = h % self.buffer_samples", LAT_TIMING),
    ("delayed fusion (C): fused one sample off", "runtime_c/src/controller/ekf.c",
     "    const uint32_t slot = (sm->horizon + 1u) % NBUF;",
     "    const uint32_t slot = sm->horizon % NBUF;", LAT_PARITY),
    ("delayed fusion (C): no forward prediction, the law on the horizon's estimate",
     "runtime_c/src/controller/ekf.c", "    for (uint32_t j = h; j != k; ++j) {",
     "    for (uint32_t j = h; j != h; ++j) {", LAT_FIGURES),
    ("delayed fusion (Python): no forward prediction", "runtime_py/reference/ekf.py",
     "        for j in range(h, k):", "        for j in range(h, h):", LAT_PARITY),
    ("delayed fusion (C): replayed steps not linearized about the law's estimate",
     "runtime_c/src/controller/ekf.c",
     "        for (int r = 0; r < NX; ++r) xp[r] += (ca[r] + w * (cb[r] - ca[r])) * d;",
     "        (void)ca; (void)cb; (void)d;", LAT_FIGURES),
    ("late readings (Python): the horizon's gate one sample wider", "runtime_py/reference/ekf.py",
     "            if age > self.horizon:", "            if age > self.horizon + 1:", LAT_LATE),
    ("late readings (C): the horizon's gate one sample wider",
     "runtime_c/src/controller/ekf.c", "        if (c->ages[g] > HORIZON) {",
     "        if (c->ages[g] > HORIZON + 1) {", LAT_LATE),
    ("Python loop: the readings' true age not passed", "runtime_py/sim/loop.py",
     '        ages = faults.ages(k) if hasattr(faults, "ages") else (0, 0)',
     "        ages = (0, 0)", LAT_PARITY),
    ("C loop: the readings' true age not passed", "runtime_c/src/sim/stewart_sim.c",
     "            if (held == 6) ages[g] = age;", "            if (held == 6) ages[g] = 0;",
     LAT_PARITY),
    ("board: the readings' ages not passed to the controller", "runtime_c/apps/board/board_app.c",
     "stewart_controller_set_measurement_ages(&a->ctrl, s->age[0], s->age[1]);",
     "stewart_controller_set_measurement_ages(&a->ctrl, 0, 0);", BOARD_AGES),
    ("board sim: delay-imu's age not told", "runtime_c/apps/board/io/sim/board_io_sim.c",
     "        if (hi == 12) age[1] = (int)it->arg;", "        if (hi == 12) age[1] = 0;",
     BOARD_AGES),
    ("link clock: the offset's sign flipped", "runtime_c/apps/board/link/link.c",
     "    c->offset_us[c->next] = (int64_t)(peer_us - t1_us) - rtt / 2;",
     "    c->offset_us[c->next] = (int64_t)(t1_us - peer_us) + rtt / 2;", LINK_CLOCK),
    ("link clock: the offset applied with the wrong sign", "runtime_c/apps/board/link/link.c",
     "    const int64_t age_us = (int64_t)(now_us - taken_us) + offset;",
     "    const int64_t age_us = (int64_t)(now_us - taken_us) - offset;", LINK_CLOCK_E2E),
    ("link clock: the largest round trip chosen", "runtime_c/apps/board/link/link.c",
     "if (c->rtt_us[i] < c->rtt_us[best]) best = i;",
     "if (c->rtt_us[i] > c->rtt_us[best]) best = i;", LINK_CLOCK),
    ("link clock: no future gate", "runtime_c/apps/board/link/link.c",
     "    if (age_us < -bound) return LINK_AGE_FUTURE;", "    (void)bound;", LINK_CLOCK_E2E),
    ("link clock: the future gate without the error bound", "runtime_c/apps/board/link/link.c",
     "    if (age_us < -bound) return LINK_AGE_FUTURE;",
     "    if (age_us < 0) return LINK_AGE_FUTURE;", LINK_CLOCK),
    ("link: the PC's IMU's age not passed", "runtime_c/apps/board/link/link_board.c",
     "    if (fresh) s->age[1] = age;", "    (void)age;", LINK_CLOCK_E2E),
    ("delay fault (Python): the first reading repeated until one arrives",
     "runtime_py/sim/faults.py", "            y[ch] = self._history[src, ch] if src >= 0 else np.nan",
     "            y[ch] = self._history[max(src, 0), ch]", DELAY_START),
    ("delay fault (C loop): the first reading repeated until one arrives",
     "runtime_c/src/sim/stewart_sim.c",
     "        const double *past = from >= 0 ? in->history + (size_t)from * 12 : NULL;",
     "        const double *past = in->history + (size_t)(from > 0 ? from : 0) * 12;",
     DELAY_START_C),
    ("C drift test: skipped", "runtime_c/src/controller/ekf.c",
     "    drift_tests(c, z, accepted, watched);",
     "    if (0) drift_tests(c, z, accepted, watched);", DRIFT_ROWS),
    ("C drift test: the CUSUM's lower side's sign flipped", "runtime_c/src/controller/ekf.c",
     "l = *low - zc - STEWART_DRIFT_K;", "l = *low + zc - STEWART_DRIFT_K;", DRIFT_PARITY),
    ("C drift test: threshold widened", "runtime_c/src/controller/ekf.c",
     "    double worst = STEWART_DRIFT_H;", "    double worst = 4.0 * STEWART_DRIFT_H;",
     DRIFT_PARITY),
    ("C drift test: the parity sums not restarted on an isolation",
     "runtime_c/src/controller/ekf.c",
     "    for (int i = 0; i < NP; ++i) c->drift_high[i] = c->drift_low[i] = 0.0;",
     "    (void)0;", DRIFT_PARITY),
    ("Python drift test: the CUSUM's lower side's sign flipped", "runtime_py/reference/channel_health.py",
     "        sums[1, i] = max(0.0, sums[1, i] - zc - DRIFT_K)",
     "        sums[1, i] = max(0.0, sums[1, i] + zc - DRIFT_K)", DRIFT_UNIT),
    ("Python drift test: threshold widened", "runtime_py/reference/channel_health.py",
     "        worst, which = DRIFT_H, -1", "        worst, which = 4.0 * DRIFT_H, -1", DRIFT_UNIT),
    ("Python drift test: the parity sums not restarted on an isolation",
     "runtime_py/reference/channel_health.py", "        self.parity[:, :9] = 0.0\n", "        pass\n",
     DRIFT_UNIT),
    ("Python drift test: a parity residual's variance with the wrong sign",
     "runtime_py/reference/channel_health.py",
     "        var = r[i] - float(w @ w) if kept[i] else r[i] + float(w @ w)",
     "        var = r[i] + float(w @ w) if kept[i] else r[i] + float(w @ w)", DRIFT_UNIT),
    ('hmi: the token not checked',
     'runtime_py/pc/hmi/server.py',
     '        if not (self._right(query.get("token", [""])[-1]) or self._right(cookie)):',
     '        if False:', HMI_GUARD),
    ('hmi: the Host not checked',
     'runtime_py/pc/hmi/server.py',
     '        if name not in self.names or host_port != str(port):',
     '        if False:', HMI_GUARD),
    ("hmi: the Host's port not checked",
     'runtime_py/pc/hmi/server.py',
     '        if name not in self.names or host_port != str(port):',
     '        if name not in self.names:', HMI_GUARD),
    ('hmi: the Origin not checked',
     'runtime_py/pc/hmi/server.py',
     '        if origin is not None and origin != f"http://{host}":',
     '        if False:', HMI_GUARD),
    ("hmi: a POST's Content-Type not checked",
     'runtime_py/pc/hmi/server.py',
     '            if kind != "application/json":',
     '            if False:', HMI_GUARD),
    ('hmi: the POST body limit widened to 1 GiB',
     'runtime_py/pc/hmi/server.py',
     'JSON_MAX_BYTES = 1 << 20',
     'JSON_MAX_BYTES = 1 << 30', HMI_GUARD),
    ('hmi: Content-Length not checked before the body',
     'runtime_py/pc/hmi/server.py',
     '            if length > JSON_MAX_BYTES:',
     '            if False:', HMI_GUARD),
    ('hmi: a chunked body read whole',
     'runtime_py/pc/hmi/server.py',
     '        if len(data) > limit:',
     '        if False:', HMI_GUARD),
    ('hmi: the cookie not HttpOnly',
     'runtime_py/pc/hmi/server.py',
     'f"{self.cookie_name(port)}={self.token}; Path=/; HttpOnly; "',
     'f"{self.cookie_name(port)}={self.token}; Path=/; "', HMI_GUARD),
    ("hmi: WebSocket messages up to uvicorn's 16 MiB",
     'runtime_py/pc/hmi/server.py',
     '                                     ws_max_size=WS_MAX_BYTES, lifespan="on")',
     '                                     lifespan="on")', HMI_GUARD),
    ('hmi upload: checked on the event loop',
     'runtime_py/pc/hmi/source.py',
     '    return await asyncio.to_thread(load_upload, params, dt, name, text)',
     '    return load_upload(params, dt, name, text)', HMI_UPLOAD),
    ('hmi upload: the parsed rows not counted',
     'runtime_py/pc/hmi/source.py',
     '    if len(rows) > UPLOAD_MAX_ROWS:',
     '    if False:', HMI_UPLOAD),
    ('hmi upload: the span not checked',
     'runtime_py/pc/hmi/source.py',
     '    if span > UPLOAD_MAX_SPAN_S:',
     '    if False:', HMI_UPLOAD),
    ('hmi upload: the size not checked',
     'runtime_py/pc/hmi/source.py',
     '        if size > UPLOAD_MAX_BYTES:',
     '        if False:', HMI_UPLOAD),
    ('hmi upload: the limits checked after the spline',
     'runtime_py/pc/hmi/source.py',
     '        too_big = upload_problem(text, rows)\n        if too_big:\n            raise ValueError(too_big)\n        return scenarios.load(str(path), dt, params=params), rows',
     '        ref = scenarios.load(str(path), dt, params=params)\n        too_big = upload_problem(text, rows)\n        if too_big:\n            raise ValueError(too_big)\n        return ref, rows', HMI_UPLOAD),
    ('hmi page: stale only after 2.5 s',
     'runtime_py/pc/hmi/static/app.js',
     'const STALE_MS = 250;',
     'const STALE_MS = 2500;', HMI_PAGE),
    ('hmi page: stale judged by arrivals alone',
     'runtime_py/pc/hmi/static/app.js',
     '      if (msg.period !== hmi.lastPeriod) {',
     '      if (true) {', HMI_PAGE),
    ('hmi page: commands left enabled when stale',
     'runtime_py/pc/hmi/static/app.js',
     "  for (const el of document.querySelectorAll('.cmd')) el.disabled = stale;",
     '', HMI_PAGE),
    ('hmi page: commands sent when stale',
     'runtime_py/pc/hmi/static/app.js',
     "  if (hmi.stale && cmd.type !== 'estop') {",
     '  if (false) {', HMI_PAGE),
    ('hmi page: the reference drawn in FAULT',
     'runtime_py/pc/hmi/static/app.js',
     "  return m.state !== 'FAULT' && m.q_des.some((v) => v !== 0);",
     '  return true;', HMI_PAGE),
    ("hmi page: the plots' time jumps back at a reset",
     'runtime_py/pc/hmi/static/app.js',
     '  if (clock.lastRaw !== null && m.t < clock.lastRaw) clock.offset',
     '  if (false) clock.offset', HMI_PAGE),
    ('hmi page: no home detent',
     'runtime_py/pc/hmi/static/app.js',
     '    return Math.abs(v - hmi.info.home[i] * scale) <= DETENT[i] ? hmi.info.home[i] : v / scale;',
     '    return v / scale;', HMI_PAGE),
    ('hmi page: reset without its confirmation',
     'runtime_py/pc/hmi/static/app.js',
     "$('reset').addEventListener('click', () => askReset(true));",
     "$('reset').addEventListener('click', () => send({ type: 'reset' }));", HMI_PAGE),
    ('hmi page: plots 170 px high, as before',
     'runtime_py/pc/hmi/static/app.js',
     '  return { width: Math.max(200, el.clientWidth - 2), height: Math.max(50, el.clientHeight - extra - 2) };',
     '  return { width: Math.max(200, el.clientWidth - 2), height: 170 };', HMI_PAGE),
    ("exact: expm drops a coordinate with a zero row but a moving column",
     "modelgen/exact.py", "if a[i, :].any() or a[:, i].any()]",
     "if a[i, :].any() and a[:, i].any()]",
     ["tests/test_portability.py", "-k", "left_alone"]),
    ("build: the controller libraries on every generated function again (issue 24 undone)",
     "runtime_c/CMakeLists.txt",
     "set(STEWART_OBJECTS $<TARGET_OBJECTS:stewart_objects>\n"
     "    $<TARGET_OBJECTS:stewart_controller_generated_objects>)",
     "set(STEWART_OBJECTS $<TARGET_OBJECTS:stewart_objects>\n"
     "    $<TARGET_OBJECTS:stewart_controller_generated_objects>\n"
     "    $<TARGET_OBJECTS:stewart_generated_objects>)",
     ["tests/test_builds.py", "-k", "holds_only_the_controllers and host"]),
    ("build: the host's controller generated code at the release -O3 (not the others)",
     "runtime_c/CMakeLists.txt",
     "  foreach(t ${STEWART_GENERATED_TARGETS})\n    target_compile_options(${t} PRIVATE ${_stewart_generated_opt})",
     "  foreach(t stewart_generated_objects)\n    target_compile_options(${t} PRIVATE ${_stewart_generated_opt})",
     ["tests/test_builds.py", "-k", "compiles_at_O1"]),
    ("build: the host's generated code at the release -O3 (three times the compile)",
     "runtime_c/CMakeLists.txt", '  set(_stewart_generated_opt "-O1")\n', "",
     ["tests/test_builds.py", "-k", "compiles_at_O1"]),
    ("build: the cross builds' generated code at -O1 too (not the board's step)",
     "runtime_c/CMakeLists.txt",
     'if(CMAKE_C_COMPILER_ID STREQUAL "GNU" AND NOT CMAKE_CROSSCOMPILING)\n  set(_stewart_generated_opt',
     'if(CMAKE_C_COMPILER_ID STREQUAL "GNU" OR TRUE)\n  set(_stewart_generated_opt',
     ["tests/test_builds.py", "-k", "keeps_the_release_flags"]),
    ("bench-c --arm-profile: -g on the generated code too (its own compile, 40 s more)",
     "runtime_c/CMakeLists.txt",
     "set(STEWART_GENERATED_TARGETS stewart_controller_generated_objects stewart_generated_objects\n",
     "add_compile_options(${STEWART_HAND_CODE_FLAGS})\n"
     "set(STEWART_GENERATED_TARGETS stewart_controller_generated_objects stewart_generated_objects\n",
     ["tests/test_bench_c.py"]),
    ("bench-c --arm-profile: no -g on the code written by hand (no inline chains)",
     "runtime_c/CMakeLists.txt", "  add_compile_options(${_stewart_hand_flags})\n", "",
     ["tests/test_bench_c.py"]),
    ("bench-c --arm-profile: the 100-step run not subtracted", "runtime_py/bench/c_step.py",
     "    for steps, sign in ((300, 1), (100, -1)):", "    for steps, sign in ((300, 1),):",
     ["tests/test_bench_c.py"]),
    ("bench-c --arm-profile: a block counted by its first instruction only",
     "runtime_py/bench/c_step.py", "            for pc in blocks.get(start, ()):",
     "            for pc in blocks.get(start, ())[:1]:", ["tests/test_bench_c.py"]),
    ("C link MAC: any tag accepted", "runtime_c/apps/board/link/link_mac.c",
     "    const int ok = crypto_verify_16(want, tag) == 0;", "    const int ok = 1;", C_UNIT),
    ("C link MAC: half the tag compared", "runtime_c/apps/board/link/link_mac.c",
     "    const int ok = crypto_verify_16(want, tag) == 0;",
     "    const int ok = memcmp(want, tag, LINK_TAG_BYTES / 2) == 0;", C_UNIT),
    ("C key file: readable by others accepted", "runtime_c/apps/board/link/link_mac.c",
     "    if (st.st_mode & (S_IRWXG | S_IRWXO)) {", "    if (0) {", C_UNIT),
    ("Python link MAC: half the tag compared", "runtime_py/pc/link/auth.py",
     "    return hmac.compare_digest(tag(key, data), bytes(mac))",
     "    return hmac.compare_digest(tag(key, data)[:8], bytes(mac)[:8])",
     ["tests/test_link_auth.py"]),
    ("Python key file: readable by others accepted", "runtime_py/pc/link/auth.py",
     "    if st.st_mode & 0o077:", "    if False:", ["tests/test_link_auth.py"]),
    ("keygen: an existing key overwritten", "runtime_py/pc/link/auth.py",
     "    if path.exists() and not force:", "    if False:", ["tests/test_link_auth.py"]),
    ("board: a session's datagrams acted on without their tag", "runtime_c/apps/board/link/link_board.c",
     "    if (link_authenticate(buf, n, &l->key) != LINK_OK) { l->rx_bad_mac++; return; }\n"
     "    if (starting)", "    if (starting)", LINK_ATTACKS),
    ("board: a HELLO answered without its tag", "runtime_c/apps/board/link/link_board.c",
     "        if (link_authenticate(buf, n, &l->key) != LINK_OK) { l->rx_bad_mac++; return; }\n"
     "        hello(l, &m, from);", "        hello(l, &m, from);", LINK_ATTACKS),
    ("board: replays not refused", "runtime_c/apps/board/link/link_board.c",
     "    if (!fresh) {", "    if (!fresh && 0) {", LINK_ATTACKS),
    ("board: answers to a datagram's source", "runtime_c/apps/board/link/link_board.c",
     "    const struct sockaddr_in *to = &l->peer;", "    const struct sockaddr_in *to = from;",
     LINK_ATTACKS),
    ("board: a HELLO starts its session at once", "runtime_c/apps/board/link/link_board.c",
     "    p->used = 1;", "    p->used = 1;\n    if (0 == 0) { l->session = id; l->peer = *from; }",
     LINK_ATTACKS),
    ("client: the board's HELLO's session not checked", "runtime_py/pc/link/client.py",
     "                and msg.session == session_id(self.key, self._nonce, msg.payload.nonce))",
     "                or True)", LINK_ATTACKS),
    ("client: a stale HELLO answer ends the connect", "runtime_py/pc/link/client.py",
     "                self.stats.stale_hellos += 1",
     "                raise LinkError(\"not of this HELLO's session\")", LINK_ATTACKS),
    ("client: a socket with the board's own address kept", "runtime_py/pc/link/client.py",
     '            if self._transport.get_extra_info("sockname")[:2] != (host, port):',
     "            if True:", LINK_ATTACKS),
    ("client: the tag not checked", "runtime_py/pc/link/codec.py",
     "    if key is not None and not link_auth.verify(key, data[:signed], data[signed:signed + TAG_BYTES]):",
     "    if False:", LINK_CODEC),
    ("fake myRIO: no MXP pull-up (unconnected lines read low)",
     "runtime_c/tests/fakes/myrio/fake_myrio.c", "        int up = c < 2; ", "        int up = 0; ",
     MYRIO_FAKE),
    ("fake myRIO: MyRio_IsNotSuccess back to < 0 (warnings are success)",
     "runtime_c/tests/fakes/myrio/MyRio.h", "((status) != NiFpga_Status_Success)",
     "((status) < NiFpga_Status_Success)", MYRIO_FAKE),
    ("fake myRIO: MyRio_Close does not reset the FPGA", "runtime_c/tests/fakes/myrio/fake_myrio.c",
     "    if (fk.session) reset_fpga();\n", "", MYRIO_FAKE),
    ("fake myRIO: the PWM's invert bit ignored", "runtime_c/tests/fakes/myrio/fake_myrio.c",
     "    return (cnfg & Pwm_Inverted) ? 1.0 - duty : duty;", "    return duty;", MYRIO_FAKE),
    ("fake myRIO: a deselected PWM reaches its pin", "runtime_c/tests/fakes/myrio/fake_myrio.c",
     "        if (pwm >= 0 && ((sel >> pwms[c][pwm].bit) & 1u)) {", "        if (pwm >= 0) {",
     MYRIO_FAKE),
    ("fake myRIO: indicators take writes", "runtime_c/tests/fakes/myrio/fake_myrio.c",
     "    if (kind == FAKE_WRITE && is_indicator(i)) {", "    if (0) {", MYRIO_FAKE),
    ("myrio backend: an unwired MXP E-stop read as released (active low)",
     "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "1 :\n            (int)((in >> g.estop.bit) & 1u) == STEWART_BOARD_ESTOP_ACTIVE_HIGH;",
     "1 :\n            (int)((in >> g.estop.bit) & 1u) == 0;", MYRIO_FAKE),
    ("myrio backend: an active E-stop waits for the next write", "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "    if (out->estop) (void)outputs_zero();", "", MYRIO_FAKE),
    ("myrio backend: the enable pins left to their pull-ups until routed",
     "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "        Dio_WriteBit(&g.en[i], NiFpga_False);\n        if (verify_output_low(&g.en[i]) != 0) return -1;\n",
     "", MYRIO_FAKE),
    ("myrio backend: no MyRio_Close after a failed MyRio_Open", "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "        (void)MyRio_Close();        /* a session it left open", "        /* a session it left open",
     MYRIO_FAKE),
    ("myrio backend: SPI / encoder / I2C bits on our DIO pins kept", "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "        v = (uint8_t)((v & ~g.sysselect_clear[c]) | g.sysselect_mask[c]);",
     "        v = (uint8_t)(v | g.sysselect_mask[c]);", MYRIO_FAKE),
    ("myrio backend: an E-stop that reads released when cut accepted",
     "runtime_c/apps/board/io/myrio/board_io_myrio.c",
     "    if (STEWART_BOARD_ESTOP_PRESENT &&\n"
     "        STEWART_BOARD_ESTOP_ACTIVE_HIGH != (STEWART_BOARD_ESTOP_CONNECTOR != 2))\n"
     "        return BOARD_IO_ERR_OPEN;\n", "",
     ["tests/test_board_myrio.py", "-k", "refuses_an_estop"]),
    # ---- runtime_py deploy (issue 22)
    ("deploy: a failed self-test still installs", "runtime_py/pc/deploy.py",
     "            if test.exit_status != 0:\n", "            if test.exit_status != 0 and False:\n", DEPLOY),
    ("deploy: the key installed readable by others", "runtime_py/pc/deploy.py",
     'Upload("key", Path(key).read_bytes(), t.path(KEY_PATH), 0o600)',
     'Upload("key", Path(key).read_bytes(), t.path(KEY_PATH), 0o644)', DEPLOY),
    ("deploy: a newer glibc accepted", "runtime_py/pc/deploy.py",
     "too_new = [v for v in versions if v > MAX_GLIBC]", "too_new = []", DEPLOY),
    ("deploy: any machine's program accepted", "runtime_py/pc/deploy.py",
     "if machine != EM_ARM or bits != 1 or endian != 1:", "if False:", DEPLOY),
    ("deploy: unknown host keys trusted", "runtime_py/pc/deploy.py",
     "known_hosts=str(known_hosts) if known_hosts else ()", "known_hosts=None", DEPLOY),
    ("deploy: NI-RIO's version not compared", "runtime_py/pc/deploy.py",
     "if version[:2] < MIN_NI_RIO:", "if False:", DEPLOY),
    ("deploy: the bitfile not checked", "runtime_py/pc/deploy.py",
     "    if r.exit_status != 0:\n        raise DeployError(f\"the bitfile",
     "    if False:\n        raise DeployError(f\"the bitfile", DEPLOY),
    ("deploy: staged files left after a failed self-test", "runtime_py/pc/deploy.py",
     "            if test.exit_status != 0:\n                await _remove(conn, ups)\n",
     "            if test.exit_status != 0:\n", DEPLOY),
    ("deploy: a failed copy's staged files left", "runtime_py/pc/deploy.py",
     "except (asyncssh.SFTPError, OSError, DeployError) as exc:",
     "except (asyncssh.SFTPError, OSError) as exc:", DEPLOY),
    ("deploy: the board's machine not checked", "runtime_py/pc/deploy.py",
     'if not machine.startswith("armv7"):', "if False:", DEPLOY),
    # stewart_board's day-one modes (runtime_c/apps/board/day_one.c, tests/test_board_day_one.py)
    ("day one: the self-test ignores a leg off", "runtime_c/apps/board/day_one.c",
     "        off |= !ok;\n", "        (void)ok;\n", DAY_ONE_SELF_TEST),
    ("day one: the timing JSON drops the last bin", "runtime_c/apps/board/day_one.c",
     'for (int b = 0; b < TIMING_BINS; ++b) fprintf(fh, "%s%ld"',
     'for (int b = 0; b < TIMING_BINS - 1; ++b) fprintf(fh, "%s%ld"', DAY_ONE_TIMING),
    ("day one: the histogram's first bin never filled", "runtime_c/apps/board/day_one.c",
     "while (b > 0 && us < EDGES_US[b]) --b;", "while (b > 1 && us < EDGES_US[b]) --b;",
     DAY_ONE_TIMING),
    ("day one: check-wiring moves with the E-stop active", "runtime_c/apps/board/day_one.c",
     "    if (s.estop) {                          /* refuse to move anything */",
     "    if (0) {                          /* refuse to move anything */", DAY_ONE_WIRING),
    ("day one: check-wiring ignores the E-stop during a pulse", "runtime_c/apps/board/day_one.c",
     "        if (s.estop) { io->safe(io);", "        if (0) { io->safe(io);", DAY_ONE_WIRING),
    ("day one: check-wiring's direction sign lost", "runtime_c/apps/board/day_one.c",
     "L->moved * d < 0 ? -1 : 0;", "L->moved * d < 0 ? 1 : 0;", DAY_ONE_WIRING),
    ("day one: check-wiring pulses outward near the top of the stroke", "runtime_c/apps/board/day_one.c",
     "                       ? -o->duty : o->duty;", "                       ? o->duty : o->duty;",
     DAY_ONE_WIRING),
    ("board sim: --sim-reverse-leg ignored", "runtime_c/apps/board/io/sim/board_io_sim.c",
     "(s->cfg.reversed_legs >> i & 1u) ? -cmd->duty[i]", "(s->cfg.reversed_legs >> i & 1u) ? cmd->duty[i]",
     DAY_ONE_WIRING),
    ("myrio: zig's glibc version suffix dropped", "runtime_c/cmake/myrio-toolchain.cmake",
     '      set(_args "-target arm-linux-gnueabi.2.24 ")', '      set(_args "-target arm-linux-gnueabi ")',
     GLIBC_ARTIFACTS),
    ("myrio: zig without -mfloat-abi=softfp", "runtime_c/cmake/myrio-toolchain.cmake",
     'set(_myrio_flags "-mcpu=cortex_a9+vfp3 -mfloat-abi=softfp -fno-unwind-tables',
     'set(_myrio_flags "-mcpu=cortex_a9+vfp3 -fno-unwind-tables', GLIBC_ARTIFACTS),
    ("myrio: zig without -mcpu (its generic ARM CPU)", "runtime_c/cmake/myrio-toolchain.cmake",
     'set(_myrio_flags "-mcpu=cortex_a9+vfp3 -mfloat-abi=softfp',
     'set(_myrio_flags "-mfloat-abi=softfp', GLIBC_ARTIFACTS),
    ("myrio: libgcc not linked (Zig's compiler_rt math)", "runtime_c/cmake/myrio-toolchain.cmake",
     '  set(CMAKE_C_STANDARD_LIBRARIES_INIT "\\"${MYRIO_LIBGCC}\\"")\n', "", GLIBC_ARTIFACTS),
    ("myrio: the myRIO.h shim not on NI's include path", "runtime_c/apps/board/io/myrio/myrio.cmake",
     '  target_include_directories(myrio_c_support SYSTEM PRIVATE "${_shim}")\n', "", NI_SOURCES),
    ("myrio: the myRIO.h shim on every consumer's path", "runtime_c/apps/board/io/myrio/myrio.cmake",
     'target_include_directories(myrio_c_support SYSTEM PRIVATE "${_shim}")',
     'target_include_directories(myrio_c_support SYSTEM PUBLIC "${_shim}")', NI_SOURCES),
    ("myrio: the C Support layout not checked", "runtime_c/apps/board/io/myrio/myrio.cmake",
     "  if(_missing)\n", "  if(FALSE)\n", NI_LAYOUT),
    # the board's app executes the link's commands (board_app_execute)
    ("board app: RESUME accepted outside HOLD", "runtime_c/apps/board/board_app.c",
     "if (a->sv.state != SV_HOLD || a->stop) return BOARD_APP_REFUSED_STATE;",
     "if (a->stop) return BOARD_APP_REFUSED_STATE;", LINK_COMMANDS),
    ("board app: RESET accepted outside FAULT", "runtime_c/apps/board/board_app.c",
     "if (a->sv.state != SV_FAULT || (a->link_used && !a->link_ok)) return BOARD_APP_REFUSED_STATE;",
     "if (a->link_used && !a->link_ok) return BOARD_APP_REFUSED_STATE;", LINK_COMMANDS),
    # the contracts (modelgen/contracts/): generated once, compared, not copied
    ("contracts: the definition's round truncates", "modelgen/contracts/sensors.py",
     "float(round(x))", "float(int(x))", CONTRACTS),
    ("contracts: formulas rendered without their parentheses", "modelgen/contracts_emit.py",
     'return f"({a} {_OPS[type(node.op)]} {b})"', 'return f"{a} {_OPS[type(node.op)]} {b}"',
     CONTRACTS),
    ("contracts: the C clip sends NaN to the rail", "modelgen/templates/stewart_sensors.h.j2",
     "return x < lo ? lo : (x > hi ? hi : x);", "return !(x >= lo) ? lo : (x > hi ? hi : x);",
     CONTRACTS),
    ("contracts: two status codes' numbers swapped (numeric order no longer severity order)",
     "modelgen/contracts/controller.py",
     '    Status("WARN_CHANNEL_ISOLATED", 17,\n'
     '           "a measurement channel is stuck: isolated, the estimator runs on the rest",\n'
     '           "step: a channel is isolated by the stuck or the drift test (above): left "\n'
     '           "out of the EKF and of any re-initialization, every sample until "\n'
     '           "re-admitted; the pose is still observable without it. Counted per "\n'
     '           "channel (stewart_controller_isolations)."),\n'
     '    Status("WARN_GATED", 18,',
     '    Status("WARN_CHANNEL_ISOLATED", 18,\n'
     '           "a measurement channel is stuck: isolated, the estimator runs on the rest",\n'
     '           "step: a channel is isolated by the stuck or the drift test (above): left "\n'
     '           "out of the EKF and of any re-initialization, every sample until "\n'
     '           "re-admitted; the pose is still observable without it. Counted per "\n'
     '           "channel (stewart_controller_isolations)."),\n'
     '    Status("WARN_GATED", 17,', CONTRACTS),
    ("contracts: two codes swapped in the severity order", "modelgen/contracts/controller.py",
     '"WARN_MEASUREMENT_LATE", "WARN_CHANNEL_ISOLATED", "WARN_GATED")',
     '"WARN_MEASUREMENT_LATE", "WARN_GATED", "WARN_CHANNEL_ISOLATED")', CONTRACTS),
    ("C step: the least severe condition reported, not the most", "runtime_c/src/controller/api.c",
     "    for (int code = STEWART_OK + 1; code < STEWART_N_STATUS; ++code)",
     "    for (int code = STEWART_N_STATUS - 1; code > STEWART_OK; --code)", C_UNIT),
    ("supervisor: the last error before the warnings not a control fault",
     "runtime_c/apps/board/supervisor.c",
     "    if ((st > STEWART_OK && st < STEWART_WARN_FIRST && st != STEWART_ERR_FORWARD_KINEMATICS)",
     "    if ((st > STEWART_OK && st < STEWART_WARN_FIRST - 1 && st != STEWART_ERR_FORWARD_KINEMATICS)",
     C_UNIT),
    ("contracts: two heartbeat fields swapped", "modelgen/contracts/link.py",
     '        Field("echo_seq", "u32", "and its seq"),\n'
     '        Field("rx_count", "u32", "valid datagrams received from the peer"),',
     '        Field("rx_count", "u32", "valid datagrams received from the peer"),\n'
     '        Field("echo_seq", "u32", "and its seq"),', LINK_GOLDEN),
    ("sim: the potentiometers read without their noise", "runtime_py/sim/loop.py",
     "y[:6] = potentiometer_legs(s, noise[k, :6] / params.leg_length_std,",
     "y[:6] = potentiometer_legs(s, 0.0 * noise[k, :6],", C_LOOP_P16),
    ("C loop: the potentiometers' noise not normalized", "runtime_c/src/sim/stewart_sim.c",
     "noise[i] / cfg->leg_length_std * STEWART_POT_NOISE_STD", "noise[i] * STEWART_POT_NOISE_STD",
     C_LOOP_P16),
    ("board sim: the potentiometers' noise the encoders'", "runtime_c/apps/board/io/sim/board_io_sim.c",
     "z * STEWART_POT_NOISE_STD", "z * STEWART_LEG_LENGTH_STD", BOARD_SIM_P16),
    # modelgen fmu: the plant as an FMI 2.0 co-simulation FMU (tests/test_fmu.py)
    ("fmu: the legs' forces rotated (F[2] drives leg 1)", "modelgen/templates/fmu/plant_fmu.c",
     "    for (int i = 0; i < NF; ++i) force[i] = p->real[FMU_VR_F + i];",
     "    for (int i = 0; i < NF; ++i) force[i] = p->real[FMU_VR_F + (i + 1) % NF];", FMU),
    ("fmu: a step of 1.5 sample times rounded, not refused", "modelgen/templates/fmu/plant_fmu.c",
     "    if (!(n >= 1.0) || fabs(n_real - n) > 1e-6 || n > 1e9) {",
     "    if (!(n >= 1.0) || fabs(n_real - n) > 0.5 || n > 1e9) {", FMU),
    ("fmu: another model description's GUID accepted", "modelgen/templates/fmu/plant_fmu.c",
     "    else if (!fmuGUID || strcmp(fmuGUID, FMU_GUID) != 0)",
     "    else if (!fmuGUID)", FMU),
    ("fmu: the initial state (q0, qd0) not applied", "modelgen/templates/fmu/plant_fmu.c",
     "    initial_state(p, p->xi);\n    if (update_outputs(p, p->xi) != 0) {\n        p->phase = FAILED;",
     "    if (update_outputs(p, p->xi) != 0) {\n        p->phase = FAILED;", FMU),
    ("fmu: the GUID the same for any code", "modelgen/fmu_export.py",
     "        digest.update(name.encode() + b\"\\0\" + sources[name] + b\"\\0\")",
     "        digest.update(name.encode())", FMU),
    ("fmu: an output can be set", "modelgen/templates/fmu/plant_fmu.c",
     "        if (!is_input && !is_parameter) return fail(p, \"%s\", \"an output cannot be set\");",
     "", FMU),
    # modelgen fmu --closed-loop: the plant and the C controller (tests/test_fmu_closed_loop.py)
    ("closed-loop fmu: qd_des and qdd_des swapped", "modelgen/templates/fmu/closed_loop_fmu.c",
     "ref + NQ,\n                                                          ref + 2 * NQ, forces);",
     "ref + 2 * NQ,\n                                                          ref + NQ, forces);",
     FMU_LOOP),
    ("closed-loop fmu: a leg outside its limits not refused",
     "modelgen/templates/fmu/closed_loop_fmu.c",
     "        if (y[i] < STEWART_MIN_LEG_LENGTH || y[i] > STEWART_MAX_LEG_LENGTH) {",
     "        if (y[i] < 0.0) {", FMU_LOOP),
    ("closed-loop fmu: the feed-forward off", "modelgen/templates/fmu/closed_loop_fmu.c",
     "stewart_controller_set_feedforward(&p->ctrl, 1)",
     "stewart_controller_set_feedforward(&p->ctrl, 0)", FMU_LOOP),
    # modelgen's command line as a new user meets it (tests/test_modelgen_cli.py)
    ("generate: the legs' hold check never fires", "modelgen/codegen.py",
     "    if not bad:\n        return True", "    if True:\n        return True", MODELGEN_CLI),
    ("generate: a failed exact design a traceback", "modelgen/cli.py",
     "    except ExactError as exc:", "    except ZeroDivisionError as exc:", MODELGEN_CLI),
    ("warnings: Python's format, not one line", "modelgen/cli_common.py",
     "            warnings.showwarning = print_warning", "            pass", MODELGEN_CLI),
    # the options a careless user gets wrong (tests/test_cli_options.py)
    ("options: a negative seed accepted", "modelgen/cli_common.py",
     "    if not 0 <= value < 2**64:", "    if not -2**63 <= value < 2**64:", CLI_OPTIONS),
    ("options: a duration past the scenario's end accepted", "runtime_py/studies/tables.py",
     "    if duration > length + 0.5 * dt:", "    if duration > 1e9 * length:", CLI_OPTIONS),
    # the Python loop's fast path against the reference implementation (issue 25)
    ("Python fast path: the schedules at the lower height, not interpolated",
     "runtime_py/reference/fast_parts.py",
     "    return i, (z - heights[i]) / (heights[i + 1] - heights[i])", "    return i, None",
     FAST),
    ("Python fast path: the e columns of Phi at zero force", "runtime_py/reference/fast.py",
     "            np.multiply(self._e_cols, effort, out=self._phi_in[:12, EFF:EFF + NEF])",
     "            np.multiply(self._e_cols, 0.0 * effort, out=self._phi_in[:12, EFF:EFF + NEF])",
     FAST),
    ("Python fast path: a stuck channel isolated one sample late",
     "runtime_py/reference/fast_parts.py",
     "        flagged = tested & (self.repeats + 1 >= self.windows)",
     "        flagged = tested & (self.repeats + 1 > self.windows)", FAST),
    ("Python fast path: the drift CUSUM's lower side's sign flipped",
     "runtime_py/reference/fast_parts.py",
     "        np.copyto(low, np.maximum(0.0, low - zc - DRIFT_K), where=active)",
     "        np.copyto(low, np.maximum(0.0, low + zc - DRIFT_K), where=active)", FAST),
    ("Python fast path: a parity residual's variance with the wrong sign",
     "runtime_py/reference/fast_parts.py",
     "    var = np.where(kept[sel], r[sel] - ww, r[sel] + ww)",
     "    var = np.where(kept[sel], r[sel] + ww, r[sel] + ww)", FAST),
    ("Python fast path: gated channels not counted", "runtime_py/reference/fast.py",
     "            self._counts[2] += gated\n", "            pass\n", FAST),
    # the fast sample: three generated calls, committed only when clean (issue 25)
    ("fast sample: the screening's upper bound dropped", "modelgen/fast_sample.py",
     "    screened = [cs.logic_and(y[i] >= lo[i], y[i] <= hi[i]) for i in range(ny)]",
     "    screened = [y[i] >= lo[i] for i in range(ny)]", FAST_SAMPLE),
    ("fast sample: a stuck channel flagged one reading late", "modelgen/fast_sample.py",
     "        flagged.append(cs.logic_and(tested, rep + 1 >= windows[i]))",
     "        flagged.append(cs.logic_and(tested, rep + 1 > windows[i]))", FAST_SAMPLE),
    ("fast sample: P's Cholesky check on xi's block alone", "modelgen/fast_sample.py",
     "                                         _cholesky_pivots_ok(P_next, ne, PIVOT_MARGIN),",
     "                                         _cholesky_pivots_ok(P_next, NX, PIVOT_MARGIN),",
     FAST_SAMPLE),
    ("fast sample: Phi's e columns at zero force", "modelgen/fast_sample.py",
     "                s[\"use_e_columns\"] > 0, e_cols[r, c] * ins[\"effort\"][c],",
     "                s[\"use_e_columns\"] > 0, e_cols[r, c] * 0,", FAST),
    ("fast sample: the forces not divided by the legs' effectiveness",
     "modelgen/fast_sample.py", "    forces = F / k\n", "    forces = F\n", FAST),
    ("fast sample: Psi's d block left out of the mean step", "modelgen/fast_sample.py",
     "            A[r, NX + c] = psi[r, NQ + c]", "            A[r, NX + c] = 0", FAST),
    ("fast sample: the clean samples' accepted readings not counted",
     "runtime_py/reference/fast.py", "        self._clean_accepted += 1 ",
     "        self._clean_accepted += 0 ", FAST),
    ("fast sample: the NIS history not kept in clean samples", "runtime_py/reference/fast.py",
     "            self._restart_surprised_effectiveness(nis, self.P)\n",
     "            pass\n", ["tests/test_fast_sample.py", "-k", "noisier"]),
    ("fast sample: the stuck test's repeats not carried over", "runtime_py/reference/fast.py",
     "        health.repeats[:] = stuck_next[2 * NY:]\n", "        pass\n", FAST),
    ("fast sample: the controllers of one process share the calls' buffers",
     "runtime_py/reference/fast.py",
     "        pred, upd, law = self._fast = tuple(fns[n].clone() for n in",
     "        pred, upd, law = self._fast = tuple(fns[n] for n in",
     ["tests/test_fast_sample.py", "-k", "two_controllers"]),
    ("fast sample: taken with readings delayed", "runtime_py/reference/fast.py",
     "                    and self.horizon == 0 and self.ages == (0, 0)",
     "                    and self.horizon == 0", FAST),
    # imports at their module's top; inside a function only by a listed rule (issue 24)
    ("imports: a standard-library module imported inside a function",
     "runtime_py/sim/scenarios.py",
     'strictly increasing times), else None: a 10^6-row file in seconds."""\n',
     'strictly increasing times), else None: a 10^6-row file in seconds."""\n'
     "    import warnings\n", IMPORTS_IN_FUNCTIONS),
    ("Python fast path: all_finite trusts an overflowing sum of squares",
     "runtime_py/reference/fast_parts.py",
     "    return math.isfinite(v.dot(v)) or bool(ALL(np.isfinite(v)))",
     "    return math.isfinite(v.dot(v))", FAST),
    ("Python fast path: the sparse update's g not zeroed for an unused channel",
     "modelgen/ekf_kernels.py", "    g_used = cs.if_else(accept, g, cs.DM.zeros(n))",
     "    g_used = g", FAST_MODEL),
    ("Python fast path: the sparse downdate's upper triangle not mirrored",
     "modelgen/ekf_kernels.py",
     "    P_next = cs.tril2symm(cs.tril(Pm) - cs.tril(cs.mtimes(g, g.T)))",
     "    P_next = Pm - cs.tril(cs.mtimes(g, g.T))", FAST_MODEL),
    ("Python fast path: drift_parity's kept variance with the wrong sign",
     "modelgen/ekf_kernels.py", "        var = cs.if_else(kept[i] > 0, r[i] - ww, r[i] + ww)",
     "        var = cs.if_else(kept[i] > 0, r[i] + ww, r[i] + ww)", FAST_MODEL),
    ("Python fast path: drift_parity never well posed", "modelgen/ekf_kernels.py",
     "        posed = cs.logic_and(posed, d > 1e-6 * lam[j, j])",
     "        posed = cs.logic_and(posed, d > 1e6 * lam[j, j])", FAST_MODEL),
]


def copy_repo(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for f in filter(None, files):
        src = REPO / f
        if src.is_file():
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f)


def run_one(name, path, old, new, tests) -> tuple[str, float]:
    with tempfile.TemporaryDirectory(prefix="mutant-") as tmp:
        root = Path(tmp)
        copy_repo(root)
        target = root / path
        text = target.read_text()
        if text.count(old) != 1:
            return f"not applied ({text.count(old)} matches)", 0.0
        target.write_text(text.replace(old, new))
        py = [sys.executable]
        t0 = time.perf_counter()
        if path.startswith("modelgen/"):
            gen = subprocess.run(py + ["-m", "modelgen", "generate"], cwd=root,
                                 capture_output=True, text=True)
            if gen.returncode != 0:
                return "killed (generation fails)", time.perf_counter() - t0
        proc = subprocess.run(py + ["-m", "pytest", "-q", "-x", "-p", "no:cacheprovider"] + tests,
                              cwd=root, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if proc.returncode == 0:
            return "SURVIVED", dt
        if proc.returncode == 5:
            return "no test selected", dt
        failed = [ln.split("::")[-1] for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
        return "killed by " + (failed[0] if failed else "an error"), dt


def main(argv: list[str]) -> int:
    chosen = [m for m in MUTANTS if not argv or m[0] in argv]
    print(f"{'mutant':48s} result")
    survived = 0
    for name, path, old, new, tests in chosen:
        result, dt = run_one(name, path, old, new, tests)
        survived += result in ("SURVIVED",) or result.startswith("not applied")
        print(f"{name:48s} {result}  ({dt:.0f} s)", flush=True)
    print(f"{len(chosen) - survived} of {len(chosen)} mutants killed")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
