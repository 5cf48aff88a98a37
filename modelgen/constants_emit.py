"""The constants headers' contents: ``stewart_params.h`` and ``stewart_board_config.h``.

:func:`params_header` gives the context of ``templates/stewart_params.h.j2``:
one platform's dimensions, limits, LQR gains, EKF matrices and their schedules
over the height (:mod:`modelgen.control_design`), the sensor noise, the leg
drive's constants and the measurement Jacobian's pattern, every double as a
lossless C literal; :func:`board_header` the context of
``templates/stewart_board_config.h.j2`` (the ``[board]`` section: pin map,
calibration, PWM registers, IMU, E-stop, rates and budgets).
:func:`modelgen.codegen.render` renders both beside the generated functions.
"""
from __future__ import annotations

import numpy as np

from . import board as bm
from . import drive
from .control_design import lqr_gain, paper_ekf_tuning, physical_ekf_tuning
from .model import EFF, NB, NE, NEF, NY, Model
from .param_rules import LATENCY_BUFFER_SAMPLES
from .params import Params
from .physics import NLEG, NQ, NX, PREFIX
from .plant import N_PLANT_PARAMETERS


class GenerationError(RuntimeError):
    """The generator could not produce or place its output."""


def _fmt(x: float) -> str:
    """Lossless C literal of a double (repr is the shortest round-trip form)."""
    x = float(x)
    if not np.isfinite(x):
        raise GenerationError(f"non-finite constant {x!r}")
    s = repr(x)
    return s if any(c in s for c in ".en") else s + ".0"


def _array(name: str, a: np.ndarray, doc: str) -> dict:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    rows, cols = a.shape
    lines = [", ".join(_fmt(v) for v in a[:, j]) + "," for j in range(cols)]
    return dict(name=name, doc=doc, rows=rows, cols=cols, size=rows * cols, lines=lines)



def _identity_blocks(m: np.ndarray, what: str) -> np.ndarray:
    """The scalars c_IJ of a matrix made of 6 x 6 blocks c_IJ I (rows and
    columns multiples of 6), or GenerationError naming the matrix."""
    rows, cols = m.shape[0] // NQ, m.shape[1] // NQ
    c = m[::NQ, ::NQ].copy()
    if not np.array_equal(np.kron(c, np.eye(NQ)), m):
        raise GenerationError(f"{what} is not made of multiples of the 6 x 6 identity: the C "
                              "controller's structured mean prediction does not apply")
    return c.reshape(rows, cols)


def _ekf_structure(tuning, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Check the structure the C controller's prediction relies on and return
    the block scalars of A (3 x 3) and B (3 x 1): every scheduled Phi is
    [[F, G], [0, I]] (d a random walk) and every Q block diagonal in (xi, d)."""
    for phi, q in zip(tuning.transitions, tuning.process_noises):
        if not (np.array_equal(phi[NX:, :NX], np.zeros((NE - NX, NX)))
                and np.array_equal(phi[NX:, NX:], np.eye(NE - NX))):
            raise GenerationError(f"{mode} EKF: Phi's disturbance rows are not [0, I]")
        if np.any(phi[:NX, EFF:] != 0):
            raise GenerationError(f"{mode} EKF: Phi moves xi with the gyro bias, or its leg "
                                  "effectiveness columns are not left to the runtimes (0)")
        if np.any(q[:NX, NX:] != 0) or np.any(q[NX:, :NX] != 0):
            raise GenerationError(f"{mode} EKF: Q couples xi and d")
    # e and the gyro bias (rows and columns 18 on) do not move in the mean step
    a, b, n3 = tuning.mean_transition, tuning.input_matrix, 3 * NQ
    if not (np.array_equal(a[n3:], np.eye(NE)[n3:]) and np.array_equal(a[:n3, n3:], 0 * a[:n3, n3:])
            and not b[n3:].any()):
        raise GenerationError(f"{mode} EKF: the mean step moves the gyro bias")
    return (_identity_blocks(a[:n3, :n3], f"{mode} EKF mean transition A"),
            _identity_blocks(b[:n3], f"{mode} EKF input matrix B"))


def _int_array(name: str, values, doc: str) -> dict:
    values = [int(v) for v in values]
    return dict(name=name, doc=doc, size=len(values), line=", ".join(map(str, values)))


def _drive_context(p: Params) -> dict:
    """The leg drive's constants of stewart_params.h."""
    d = p.drive
    return dict(model=drive.DRIVE_MODELS.index(d.model), model_name=d.model,
                plant_substeps=d.plant_substeps, gear_ratio=_fmt(d.gear_ratio),
                no_load_speed=_fmt(drive.no_load_speed(d)),
                governor_speed=_fmt(d.governor_speed),
                stall_force=_fmt(drive.steady_force(d, 1.0, 1e-9)),
                reflected_inertia=_fmt(d.reflected_inertia),
                pot_gain=_fmt(d.pot_gain), pot_offset=_fmt(d.pot_offset),
                pot_noise_std=_fmt(d.pot_noise_std), adc_bits=d.adc_bits,
                adc_min=_fmt(d.adc_min), adc_max=_fmt(d.adc_max),
                leg_servo_gain=_fmt(d.leg_servo_gain),
                servo_prediction_share=_fmt(d.leg_servo_prediction_share),
                disturbance_variance=_fmt(d.disturbance_rate_std ** 2 * p.sample_time),
                supply_voltage=_fmt(d.supply_voltage), force_constant=_fmt(d.force_constant),
                circuit_resistance=_fmt(d.motor_resistance + d.bridge_resistance),
                bridge_drop=_fmt(d.bridge_drop), bridge_smoothing=_fmt(d.bridge_smoothing_voltage))


def board_header(p: Params) -> dict:
    """The context of stewart_board_config.h: the ``[board]`` section, resolved."""
    b = p.board
    pwm = b.pwm_setting
    if pwm is None:        # validated parameters always have one
        raise GenerationError(f"board.pwm_frequency = {b.pwm_frequency}: not achievable")

    def ints(values):
        return ", ".join(str(int(v)) for v in values)

    def doubles(values):
        return ", ".join(_fmt(v) for v in values)

    def names(values):
        return ", ".join(f'"{v}"' for v in values)
    pins = {role: b.pins(role) for role in ("pwm", "in1", "in2", "pot")}
    legs = dict(
        pwm_connector=ints(q.connector_index for q in pins["pwm"]),
        pwm_channel=ints(q.index for q in pins["pwm"]),
        pwm_bit=ints(bm.sysselect_bit(q) for q in pins["pwm"]),
        in1_connector=ints(q.connector_index for q in pins["in1"]),
        in1_dio=ints(q.index for q in pins["in1"]),
        in2_connector=ints(q.connector_index for q in pins["in2"]),
        in2_dio=ints(q.index for q in pins["in2"]),
        pot_connector=ints(q.connector_index for q in pins["pot"]),
        pot_channel=ints(q.index for q in pins["pot"]),
        pot_gain=doubles(b.pot_gain), pot_offset=doubles(b.pot_offset),
        pot_min=doubles(bm.AI_RANGE[q.connector][0] for q in pins["pot"]),
        pot_max=doubles(bm.AI_RANGE[q.connector][1] for q in pins["pot"]),
        pwm_name=names(b.pwm), in1_name=names(b.in1), in2_name=names(b.in2),
        pot_name=names(b.pot))
    estop = bm.PINS.get(b.estop_pin) if b.estop_pin else None
    return dict(
        loop_rate=_fmt(b.loop_rate), loop_period_ns=b.loop_period_ns, rt_priority=b.rt_priority,
        deadline_miss_budget=b.deadline_miss_budget, deadline_miss_window=b.deadline_miss_window,
        saturation_budget_s=_fmt(b.saturation_budget_s),
        saturation_budget_periods=b.saturation_budget_periods,
        reinit_budget_s=_fmt(b.reinit_budget_s), reinit_budget_periods=b.reinit_budget_periods,
        leg_margin=_fmt(b.leg_margin),
        leg_min=_fmt(p.min_length + b.leg_margin), leg_max=_fmt(p.max_length - b.leg_margin),
        link_timeout_periods=b.link_timeout_periods,
        pwm=dict(requested=_fmt(pwm.requested_hz), achieved=_fmt(pwm.achieved_hz),
                 divider=pwm.divider, clock_select=pwm.clock_select,
                 counter_max=pwm.counter_max, steps=pwm.steps,
                 resolution=_fmt(pwm.resolution), resolution_pct=f"{100 * pwm.resolution:.4g}",
                 bits=f"{pwm.bits:.2f}"),
        imu=dict(source=bm.IMU_SOURCES.index(b.imu_source), source_name=b.imu_source,
                 bus="AB".index(b.imu_bus), bus_name=b.imu_bus,
                 address=f"0x{b.imu_i2c_address:02x}", speed=b.imu_i2c_speed,
                 counter=bm.I2C_COUNTERS[b.imu_i2c_speed], baud=b.imu_uart_baud,
                 timeout=b.imu_timeout_periods),
        estop=dict(present=int(estop is not None),
                   connector=estop.connector_index if estop else 0,
                   dio=estop.index if estop else 0,
                   active_high=int(b.estop_active == "high"), name=b.estop_pin),
        legs=legs)


def params_header(params: Params, model: Model, controller_functions, work: dict) -> dict:
    """The context of stewart_params.h: the arrays (platform, LQR, EKF, limits,
    the leg calibration's offsets if any), the scalar constants, the
    controller's functions (``controller_functions``) and their work sizes
    (``work``: :func:`modelgen.codegen.controller_work_sizes`)."""
    p = params
    k = lqr_gain(params)
    phys = physical_ekf_tuning(params, model)
    paper = paper_ekf_tuning(params)
    blocks = _ekf_structure(phys, "default") + _ekf_structure(paper, "paper")
    row_start, jac_col = model.measurement_jacobian_pattern
    arrays = (_platform_arrays(p, model, k) + _ekf_prediction_arrays(phys, paper)
              + _noise_block_and_limit_arrays(p, phys, paper, blocks))
    # [calibration]: emitted only when a leg reads an offset, so that the
    # uncalibrated parameters generate the same bytes as before the table
    # existed; the runtimes subtract it from the leg readings before fusion
    leg_offset = bool(np.any(p.leg_length_offset != 0.0))
    if leg_offset:
        arrays.append(_array("STEWART_LEG_LENGTH_OFFSET", p.leg_length_offset.reshape(-1, 1),
                             "[calibration] what leg encoder i reads beyond the true length, m "
                             "(subtracted from y[i] before fusion)"))
    return dict(nq=NQ, nx=NX, ny=NY, nleg=NLEG,
                leg_offset=leg_offset,
                sample_time=_fmt(p.sample_time), plant_substeps=p.plant_substeps,
                plant_parameters=N_PLANT_PARAMETERS,
                gravity=_fmt(p.gravity), min_length=_fmt(p.min_length),
                max_length=_fmt(p.max_length), min_force=_fmt(p.min_force),
                max_force=_fmt(p.max_force), fk_max_iterations=p.fk_max_iterations,
                fk_tolerance=_fmt(p.fk_tolerance), leg_length_std=_fmt(p.leg_length_std),
                euler_angle_std=_fmt(p.euler_angle_std), body_rate_std=_fmt(p.body_rate_std),
                ne=NE, nef=NEF, nb=NB, n_schedule=phys.heights.size,
                gate_sigma=_fmt(phys.gate_sigma),
                reinit_samples=max(1, int(round(p.reinit_after_s / p.sample_time))),
                legs_latency=int(round(p.legs_latency / p.sample_time)),
                imu_latency=int(round(p.imu_latency / p.sample_time)),
                fusion_horizon=int(round(p.latency_limit / p.sample_time)),
                latency_buffer=LATENCY_BUFFER_SAMPLES,
                arrays=arrays, controller_functions=[PREFIX + n for n in controller_functions],
                jac_nnz=int(row_start[-1]),
                int_arrays=[_int_array("STEWART_MEAS_JAC_ROW_START", row_start,
                                       "non-zeros of row i of dy/dxi: [start[i], start[i + 1])"),
                            _int_array("STEWART_MEAS_JAC_COL", jac_col,
                                       "column of each non-zero of dy/dxi, row by row")],
                work=work, drive=_drive_context(p))


def _schedule(mats) -> np.ndarray:
    """Matrices, one per scheduled height, as the columns of one array (each
    column-major)."""
    return np.stack([m.reshape(-1, order="F") for m in mats], axis=1)


def _platform_arrays(p: Params, model: Model, k: np.ndarray) -> list[dict]:
    """The joints, the home pose and its holding forces, the LQR gains and weights."""
    return [
        _array("STEWART_BASE_JOINTS", p.base_joints.T, "base joints b_i in {B}, column i = leg i, m"),
        _array("STEWART_PLATFORM_JOINTS", p.platform_joints.T,
               "platform joints p_i in {P}, column i = leg i, m"),
        _array("STEWART_HOME_POSE", p.home_pose.reshape(-1, 1), "home pose q"),
        _array("STEWART_HOME_HOLDING_FORCES",
               np.array(model.fl_forces(p.home_pose, np.zeros(NQ), np.zeros(NQ))),
               "leg forces that hold the platform at rest at the home pose, N"),
        _array("STEWART_LQR_GAIN", k,
               "LQR gain K of the double integrator, u = qdd_des - K (xi - xi_des)"),
        _array("STEWART_LQR_PAPER_GAIN", lqr_gain(p, paper=True),
               "LQR gain K with the paper's weights"),
        _array("STEWART_LQR_STATE_WEIGHT", p.state_weight, "LQR state weight N"),
        _array("STEWART_LQR_INPUT_WEIGHT", p.input_weight, "LQR input weight O"),
    ]


def _ekf_prediction_arrays(phys, paper) -> list[dict]:
    """The EKF's prediction: the default filter's mean and covariance steps
    and their schedules over the height, the driven legs' maps, the paper's."""
    return [
        _array("STEWART_EKF_A", phys.mean_transition,
               "EKF mean prediction A of x = (q, qd, d), zero-order hold "
               "[[I, dt I, dt^2/2 I], [0, I, dt I], [0, 0, I]] (the default filter "
               "steps with STEWART_EKF_MEAN_STEP_SCHEDULE; A, B are its limit at A_c = 0)"),
        _array("STEWART_EKF_B", phys.input_matrix,
               "EKF mean prediction B (default: zero-order hold [[dt^2/2 I], [dt I], [0]])"),
        _array("STEWART_EKF_PHI", phys.transition,
               "EKF covariance prediction Phi = expm(A_c dt), A_c at the home height"),
        _array("STEWART_EKF_SCHEDULE_HEIGHTS", phys.heights.reshape(-1, 1),
               "heights z (m) of the scheduled covariance prediction, level pose"),
        _array("STEWART_EKF_PHI_SCHEDULE", _schedule(phys.transitions),
               "Phi = expm(A_c(z) dt) at each scheduled height, column k = Phi_k column-major"),
        _array("STEWART_EKF_Q_SCHEDULE", _schedule(phys.process_noises),
               "process noise Q(z) at each scheduled height, column k = Q_k column-major"),
        _array("STEWART_EKF_MEAN_STEP_SCHEDULE", _schedule(phys.mean_steps),
               "mean prediction x-[:12] = x[:12] + Psi(z) (qd, a + d), Psi = the integral "
               "of expm(s A_c(z)) over the sample (12 x 12), column k = Psi_k column-major"),
        _array("STEWART_EKF_FORCE_INPUT_SCHEDULE", _schedule(phys.force_inputs),
               "Phi's d columns times M^-1 J^T (12 x 6) at each scheduled height: xi's "
               "response over a sample to a constant unit force on each leg; Phi's e "
               "columns are it times diag(F_cmd), column k = height k column-major"),
        _array("STEWART_EKF_DRIVEN_FORCE_INPUT_SCHEDULE", _schedule(phys.driven_force_inputs),
               "driven (P16) legs: Phi's d columns times M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1 "
               "(12 x 6) at each scheduled height: xi's response over a sample to a constant "
               "unit motor force on each leg, the rotor's reflected inertia m_r moving with "
               "the platform; Phi's e columns are it times the duty's motor force per unit "
               "e, column k = height k column-major"),
        _array("STEWART_DRIVEN_ACCELERATION_SCHEDULE", _schedule(phys.driven_accelerations),
               "driven (P16) legs: M^-1 J^T (k0 I + m_r J M^-1 J^T)^-1 (6 x 6) at each "
               "scheduled height, the platform's acceleration per unit motor force on each "
               "leg (for the duties' force beyond the law's: the servo's), column k = "
               "height k column-major"),
        _array("STEWART_EKF_PAPER_A", paper.mean_transition,
               "paper's EKF prediction A_d = [[I, dt I], [0, I]] (d: constant, unused)"),
        _array("STEWART_EKF_PAPER_B", paper.input_matrix,
               "paper's EKF prediction B_d = [[0], [dt I], [0]]"),
    ]


def _noise_block_and_limit_arrays(p: Params, phys, paper, blocks) -> list[dict]:
    """Both tunings' Q, R and P0, the mean steps' block scalars (``blocks``:
    A's and B's of the default filter, then the paper's) and the reference limits."""
    a_blocks, b_blocks, pa_blocks, pb_blocks = blocks
    return [
        _array("STEWART_EKF_PROCESS_NOISE", phys.process_noise,
               "EKF process noise Q, physically derived (default tuning), home height"),
        _array("STEWART_EKF_MEASUREMENT_NOISE", phys.measurement_noise,
               "EKF measurement noise R, from the sensor noise (default tuning)"),
        _array("STEWART_EKF_INITIAL_COVARIANCE", phys.initial_covariance,
               "EKF initial covariance P0 (default tuning)"),
        _array("STEWART_EKF_PAPER_PROCESS_NOISE", paper.process_noise,
               "EKF process noise, the paper's tuning (d block 0)"),
        _array("STEWART_EKF_PAPER_MEASUREMENT_NOISE", paper.measurement_noise,
               "EKF measurement noise, the paper's tuning"),
        _array("STEWART_EKF_PAPER_INITIAL_COVARIANCE", paper.initial_covariance,
               "EKF initial covariance, the paper's tuning (d block 0)"),
        _array("STEWART_EKF_A_BLOCKS", a_blocks,
               "STEWART_EKF_A as 6 x 6 blocks c_IJ I of (q, qd, d): the c_IJ"),
        _array("STEWART_EKF_B_BLOCKS", b_blocks, "STEWART_EKF_B as blocks c_I I: the c_I"),
        _array("STEWART_EKF_PAPER_A_BLOCKS", pa_blocks, "STEWART_EKF_PAPER_A's block scalars"),
        _array("STEWART_EKF_PAPER_B_BLOCKS", pb_blocks, "STEWART_EKF_PAPER_B's block scalars"),
        _array("STEWART_MAX_REFERENCE_RATE", p.max_reference_rate.reshape(-1, 1),
               "references with |qd_des| above this are refused, m/s and rad/s"),
        _array("STEWART_MAX_REFERENCE_ACCELERATION", p.max_reference_acceleration.reshape(-1, 1),
               "references with |qdd_des| above this are refused, m/s^2 and rad/s^2"),
    ]
