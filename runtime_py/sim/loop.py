"""Closed-loop simulation: plant, sensors, EKF and feedback-linearizing LQR (paper Fig. 8).

Every model-based computation is a generated function, called through a
backend: :class:`CompiledBackend` (the C of ``generated/``, the default) or
:class:`CasadiBackend` (the same functions in CasADi's virtual machine, for
comparison). Per sample: the plant's noise-free measurement (true leg
lengths and IMU signals), sensor noise and faults, one step of the
controller (the Python runtime's, :mod:`runtime_py.reference.controller`, on the
generated ``ekf_step`` and ``fl_lqr_control``; or the C runtime's), and the
plant step (the generated ``plant_step``, another platform's, or MuJoCo).

Modes: the default uses the acceleration feed-forward u = qdd_des - K (xi_hat -
xi_des), the physically derived EKF tuning, and predicts with the acceleration
that the saturated forces give; ``paper=True`` drops the feed-forward, uses the
paper's EKF tuning numbers and predicts with the virtual input u, as in the paper.

Two options serve the reproduction of the paper's figures: ``noise_scale``
multiplies every sensor standard deviation (0: noise-free), and
``velocity_reference="zero"`` replaces qd_des by 0 in the law and in the
result's reference (so the metrics measure against it too), the reading of
the paper's dancing figure e_t ~ 0.13.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.params import Params

from runtime_py.sim import c_loop
from runtime_py.contracts import potentiometer_length
from runtime_py.reference.ekf import loop_constants
from runtime_py.sim.plants import DrivenPlant, GeneratedPlant, ParametricPlant
from runtime_py.sim.scenarios import Reference

VELOCITY_REFERENCES = ("paper", "zero")
LOOP_FUNCTIONS = ("measurement", "ekf_step", "fl_lqr_control", "plant_step", "fk_newton",
                  "leg_lengths", "leg_jacobian", "plant_step_driven", "duty_for_force",
                  "leg_accel_bias", "forward_dynamics", "measurement_and_jacobian")
#: the legs of the plant: "ideal" force sources (the paper's model) or the
#: P16 + L298N drive of modelgen.drive, commanded by duty
ACTUATORS = ("ideal", "p16")
#: how the controller turns forces into duties on P16 legs (controller.DRIVE_STAGES)
DRIVE_LAWS = ("static", "feedforward", "governed", "servo")
#: where the loop runs: this module's Python loop, or one C call (runtime_py.sim.c_loop)
LOOPS = ("python", "c")


class SimulationError(RuntimeError):
    """The run cannot go on (a leg left its limits, forward kinematics failed).

    ``result`` holds the :class:`SimResult` of the samples before the stop (or
    None if the run stopped at its first sample), so that it can be inspected.
    """

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class CompiledBackend:
    """The generated C functions (``modelgen.compiled.CompiledModel``)."""

    name = "compiled C"

    def __init__(self, compiled=None):
        if compiled is None:
            from runtime_py.native.compiled import CompiledModel
            compiled = CompiledModel()
        self.model = compiled
        self.functions = {n: compiled.functions[n] for n in LOOP_FUNCTIONS}
        self.generated = compiled.generated
        self.constants = compiled.constants
        self.params_sha256 = compiled.params_sha256


class _CasadiFunction:
    """A CasADi Function with the buffer interface of ``CompiledFunction``."""

    def __init__(self, f):
        self.f = f
        self.shapes_in = [(f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
        self.shapes_out = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        self.in_buf = [np.zeros(r * c) for r, c in self.shapes_in]
        self.out_buf = [np.zeros(r * c) for r, c in self.shapes_out]

    def bind_input(self, i, array):
        self.in_buf[i] = array

    def call(self):
        args = [b.reshape(s, order="F") for b, s in zip(self.in_buf, self.shapes_in)]
        outs = self.f.call(args)
        for buf, o in zip(self.out_buf, outs):
            buf[:] = np.asarray(o).reshape(-1, order="F")


class CasadiBackend:
    """The same functions evaluated by CasADi's virtual machine (no C)."""

    name = "CasADi virtual machine"

    def __init__(self, model, generated=None):
        """``model``: the CasADi model; ``generated``: the folder whose constants
        (gains, EKF matrices, limits) the loop uses (default: the default one)."""
        from modelgen import paths
        from runtime_py.native.compiled import read_constants, read_manifest

        self.model = model
        self.functions = {n: _CasadiFunction(getattr(model, n)) for n in LOOP_FUNCTIONS}
        self.generated = Path(generated) if generated is not None else paths.default_generated()
        self.constants = read_constants(self.generated)
        self.params_sha256 = read_manifest(self.generated)["params_sha256"]


@dataclass
class SimOptions:
    """What the loop includes. The defaults are the real closed loop."""

    paper: bool = False          # paper mode: no feed-forward, paper EKF tuning
    seed: int = 0
    use_ekf: bool = True         # False: feed back the true state (wiring checks)
    sensor_noise: bool = True
    saturate: bool = True
    progress: bool = False
    feedforward: bool | None = None   # None: on unless paper
    #: evaluate M, h, J of the feedback linearization at the true state while u
    #: still comes from the estimate: a simulation-only idealization (docs/guides/simulation.md)
    fl_at_true_state: bool = False
    #: "python": the EKF and control law of this module (generated ekf_step and
    #: fl_lqr_control); "c": the C runtime's controller (runtime_c/) through ctypes
    controller: str = "python"
    #: every sensor standard deviation times this (>= 0; 0 = noise-free, as
    #: ``sensor_noise=False``); the EKF tuning is not changed
    noise_scale: float = 1.0
    #: "paper": the scenario's qd_des; "zero": qd_des = 0 in the law and in the metric
    velocity_reference: str = "paper"
    #: the plant's legs (ACTUATORS); with "p16" the controller's forces become
    #: duties through ``drive`` (DRIVE_LAWS) and the leg lengths come from the
    #: potentiometers through the 12-bit ADC
    actuators: str = "ideal"
    drive: str = "servo"
    #: "python": the loop of this module; "c": the whole run in one C call
    #: (runtime_py.sim.c_loop, libstewart_sim), with the C controller
    loop: str = "python"

    @property
    def effective_noise_scale(self) -> float:
        """The factor applied to the sensor standard deviations (0 if noise is off)."""
        return float(self.noise_scale) if self.sensor_noise else 0.0


def validate_options(opt: SimOptions) -> None:
    """Raise ValueError naming the first option that is out of its range."""
    if opt.controller not in ("python", "c"):
        raise ValueError(f"controller must be 'python' or 'c', not {opt.controller!r}")
    scale = opt.noise_scale
    if isinstance(scale, bool) or not isinstance(scale, (int, float, np.floating, np.integer)) \
            or not math.isfinite(scale) or scale < 0:
        raise ValueError(f"noise_scale must be a finite number >= 0, not {scale!r}")
    if opt.velocity_reference not in VELOCITY_REFERENCES:
        raise ValueError(f"velocity_reference must be one of {', '.join(VELOCITY_REFERENCES)}, "
                         f"not {opt.velocity_reference!r}")
    if opt.actuators not in ACTUATORS:
        raise ValueError(f"actuators must be one of {', '.join(ACTUATORS)}, not {opt.actuators!r}")
    if opt.drive not in DRIVE_LAWS:
        raise ValueError(f"drive must be one of {', '.join(DRIVE_LAWS)}, not {opt.drive!r}")
    if opt.loop not in LOOPS:
        raise ValueError(f"loop must be one of {', '.join(LOOPS)}, not {opt.loop!r}")
    if opt.loop == "c" and opt.controller != "c":
        raise ValueError("the C loop runs the C controller: loop='c' needs controller='c'")
    if opt.controller == "c":
        unsupported = [name for name, on in (("use_ekf=False", not opt.use_ekf),
                                             ("saturate=False", not opt.saturate),
                                             ("fl_at_true_state", opt.fl_at_true_state)) if on]
        if unsupported:
            raise ValueError("the C controller always estimates, saturates and linearizes at "
                             "its estimate: not available with " + ", ".join(unsupported))


def law_reference(reference: Reference, velocity_reference: str) -> Reference:
    """The reference the law tracks: ``reference`` itself ("paper"), or a copy
    with qd_des (N, 6) set to 0 ("zero"; q_des and qdd_des unchanged)."""
    if velocity_reference == "paper":
        return reference
    return dataclasses.replace(reference, qd_des=np.zeros_like(reference.qd_des))


@dataclass
class SimResult:
    """Time series, one row per sample k (t_k = k dt): ``t`` (N,), true state
    ``xi`` (N, 12), estimate ``xi_hat`` (N, 12), measurement ``y`` (N, 12),
    reference ``q_des``, ``qd_des``, ``qdd_des`` (N, 6), applied forces ``F``
    (N, 6) as the controller commanded them, the controller's status code per
    sample ``status`` (N,) (the C runtime's codes; 0 from the Python runtime),
    and the loop's wall time. ``reference`` is the one the law tracked
    (qd_des = 0 with ``velocity_reference="zero"``); ``plant`` names the truth."""

    reference: Reference
    options: SimOptions
    t: np.ndarray
    xi: np.ndarray
    xi_hat: np.ndarray
    y: np.ndarray
    F: np.ndarray
    sim_wall_s: float
    backend: str
    tuning: str
    fk_iterations: int | None
    status: np.ndarray | None = None
    plant: str = "generated model"
    #: the fault specs of the run's ``faults`` schedule, as given
    faults: tuple[str, ...] = ()
    #: the parameter hash of the plant's generated code ("" if it has none)
    plant_params_sha256: str = ""
    #: (N, 6) the duties the controller commanded (P16 legs), None with ideal legs
    duty: np.ndarray | None = None
    #: (N,) uint32 every condition of each sample (bit ``1 << code``; the
    #: controller's ``conditions``): ``status`` is its most severe
    conditions: np.ndarray | None = None

    @property
    def q_des(self):
        return self.reference.q_des

    @property
    def qd_des(self):
        return self.reference.qd_des

    @property
    def qdd_des(self):
        return self.reference.qdd_des


class _Progress:
    """A one-line progress bar on stderr, shown once a run passes two seconds."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled = total, enabled
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.shown = False

    def update(self, k: int):
        now = time.perf_counter()
        if not self.enabled or now - self.t0 < 2.0 or now - self.last < 0.2:
            return
        self.last, self.shown = now, True
        frac = (k + 1) / self.total
        bar = "#" * int(30 * frac)
        eta = (now - self.t0) * (1 - frac) / max(frac, 1e-9)
        sys.stderr.write(f"\r  [{bar:<30s}] {100 * frac:5.1f}%  {eta:5.1f} s left")
        sys.stderr.flush()

    def close(self):
        if self.shown:
            sys.stderr.write("\r" + " " * 60 + "\r")
            sys.stderr.flush()


def sensor_std(params: Params, scale: float = 1.0) -> np.ndarray:
    """(12,) standard deviations of y = (leg lengths m, Euler angles rad, body
    rates rad/s), times ``scale``."""
    return scale * np.array([params.leg_length_std] * 6 + [params.euler_angle_std] * 3
                            + [params.body_rate_std] * 3)


def sensor_noise(rng: np.random.Generator, n: int, params: Params, scale: float) -> np.ndarray:
    """(n, 12) additive sensor noise. The standard normals are drawn whatever
    the scale, so one seed gives the same realization, scaled, at every scale
    (and the draws after it do not depend on the scale)."""
    return rng.standard_normal((n, 12)) * sensor_std(params, scale)


def potentiometer_legs(s_true: np.ndarray, z: np.ndarray, constants: dict, scale: float) -> np.ndarray:
    """Leg lengths (6,) m as the board reads them: wiper voltage offset + gain s,
    plus noise z (6,) standard normals times STEWART_POT_NOISE_STD times ``scale``,
    through the ADC (STEWART_ADC_BITS over [STEWART_ADC_MIN, STEWART_ADC_MAX],
    clipped at its ends) and back to metres with the same calibration: the
    contract's sensor model (:func:`runtime_py.contracts.potentiometer_length`,
    the C runtimes' ``stewart_potentiometer_length``)."""
    c = constants
    return potentiometer_length(s_true, z * c["STEWART_POT_NOISE_STD"] * scale,
                                c["STEWART_POT_GAIN"], c["STEWART_POT_OFFSET"],
                                c["STEWART_ADC_MIN"], c["STEWART_ADC_MAX"], int(c["STEWART_ADC_BITS"]))


class _PythonLoop:
    """The Python runtime's controller (:mod:`runtime_py.reference.controller`) in the loop."""

    def __init__(self, backend, opt: SimOptions, reference: Reference, feedforward: bool):
        from runtime_py.reference.controller import PythonController
        self.ctrl = PythonController(backend, paper=opt.paper, feedforward=feedforward,
                                     saturate=opt.saturate, true_state=not opt.use_ekf,
                                     fl_at_true_state=opt.fl_at_true_state,
                                     drive=opt.drive if opt.actuators == "p16" else None)
        self._ref = reference
        self.name = self.ctrl.tuning.name if opt.use_ekf else "none (true state)"

    @property
    def fk_iterations(self):
        return self.ctrl.fk_iterations

    def step(self, k: int, y: np.ndarray, xi_true: np.ndarray, t: float):
        r = self._ref
        return self.ctrl.step(y, r.q_des[k], r.qd_des[k], r.qdd_des[k], xi_true)

    def estimate(self) -> np.ndarray:
        return self.ctrl.estimate()

    def duty(self) -> np.ndarray:
        return self.ctrl.duty


class _CControllerLoop:
    """The C runtime's controller in the loop (its own FK start on the first call);
    on P16 legs with its drive stage, whose duties drive the plant."""

    def __init__(self, backend, opt: SimOptions, reference: Reference, feedforward: bool,
                 params: Params):
        from runtime_py.native.c_build import build
        from runtime_py.native.c_controller import CController
        self.ctrl = CController("paper" if opt.paper else "default",
                                build(generated=backend.generated,
                                      targets=["stewart_controller"]) / "libstewart_controller.so",
                                feedforward=feedforward, expected_sha256=params.sha256,
                                drive=opt.drive if opt.actuators == "p16" else None)
        self._ref = reference
        self.fk_iterations = None
        self.name = loop_constants(backend.constants, opt.paper)[0].name

    def step(self, k: int, y: np.ndarray, xi_true: np.ndarray, t: float):
        """Its status is recorded, not raised: the forces are finite whatever it is."""
        r = self._ref
        return self.ctrl.step(y, r.q_des[k], r.qd_des[k], r.qdd_des[k])

    def estimate(self) -> np.ndarray:
        return self.ctrl.estimate()

    def duty(self) -> np.ndarray:
        return self.ctrl.duties


def simulate(reference: Reference, params: Params, backend=None,
             options: SimOptions | None = None, plant=None,
             faults=None, probe=None) -> SimResult:
    """Run the closed loop over the reference's samples; see the module docstring.

    ``backend`` holds the controller's generated functions and constants;
    ``plant`` the truth (default: :class:`GeneratedPlant` of the backend, the
    controller's own model). ``params`` give the sensors' noise. ``faults``,
    if given (e.g. ``faults.FaultSchedule``), has ``sensors(k, y, y_true)``
    and ``actuators(k, u)``, which change the measurement y (12,) the
    controller gets (``y_true`` (12,) is its noise-free value) and what the
    plant gets at sample k (u: the forces F (6,) N, or on P16 legs the duties
    (6,)), in place; the result records the commanded F (and duties), before
    ``actuators``. ``probe``, if given, is called as
    ``probe(k, controller)`` after the controller's step at sample k, with the
    runtime's controller object (``PythonController`` or ``CController``), to
    read what the result does not record (its covariance, its innovations).
    """
    opt = options or SimOptions()
    validate_options(opt)
    reference = law_reference(reference, opt.velocity_reference)
    backend = backend or CompiledBackend()
    from runtime_py.native.compiled import check_provenance
    check_provenance(backend.params_sha256, params,
                     f"the generated code in {backend.generated.name}/")
    feedforward = (not opt.paper) if opt.feedforward is None else opt.feedforward
    n = reference.t.size
    dt = params.sample_time
    if n > 1 and abs(reference.t[1] - reference.t[0] - dt) > 1e-9:
        raise ValueError(f"reference sampled at {reference.t[1] - reference.t[0]} s, "
                         f"the parameters' sample time is {dt} s")
    rng = np.random.default_rng(opt.seed)
    noise = sensor_noise(rng, n, params, opt.effective_noise_scale)
    force_noise = (rng.standard_normal((n, 6)) * params.actuator_force_noise_std
                   if params.actuator_force_noise_std > 0 else None)
    quantum = params.leg_length_quantum
    if opt.loop == "c":
        if isinstance(backend, CasadiBackend):
            raise ValueError("the C loop runs the compiled generated code, not CasADi's "
                             "virtual machine")
        return _simulate_in_c(reference, params, backend, opt, noise, force_noise, feedforward,
                              plant, faults)

    driven = opt.actuators == "p16"
    if plant is None:
        plant = (DrivenPlant if driven else GeneratedPlant)(backend, reference.xi0)
    rec_duty = np.zeros((n, 6)) if driven else None
    controller = (_CControllerLoop(backend, opt, reference, feedforward, params)
                  if opt.controller == "c" else _PythonLoop(backend, opt, reference, feedforward))
    y = np.zeros(12)
    F_applied = np.zeros(6)
    rec_xi = np.empty((n, 12))
    rec_xi_hat = np.empty((n, 12))
    rec_y = np.empty((n, 12))
    rec_F = np.empty((n, 6))
    rec_status = np.zeros(n, dtype=np.int32)
    rec_conditions = np.zeros(n, dtype=np.uint32)
    smin, smax = plant.min_length, plant.max_length
    progress = _Progress(n, opt.progress)
    t0 = time.perf_counter()
    done = 0      # samples recorded
    last_ages = (0, 0)     # the simulated readings are current unless a delay fault says
    controller.ctrl.set_measurement_ages(*last_ages)

    def result(rows: int) -> SimResult:
        ref = reference if rows == n else reference.head(rows)
        return SimResult(ref, opt, ref.t, rec_xi[:rows], rec_xi_hat[:rows], rec_y[:rows],
                         rec_F[:rows], time.perf_counter() - t0,
                         backend.name + (", C controller" if opt.controller == "c" else ""),
                         controller.name, controller.fk_iterations, rec_status[:rows],
                         plant.name, tuple(getattr(faults, "specs", ())),
                         getattr(plant, "params_sha256", ""),
                         None if rec_duty is None else rec_duty[:rows], rec_conditions[:rows])
    try:
        for k in range(n):
            xi = plant.state
            y_true = plant.measure()
            s = y_true[:6]
            if s.min() < smin or s.max() > smax:
                i = int(np.argmax(np.maximum(smin - s, s - smax)))
                raise SimulationError(
                    f"leg {i + 1} is {s[i]:.5f} m long at t = {reference.t[k]:.2f} s, outside "
                    f"its limits [{smin}, {smax}] m: the run stops")
            np.add(y_true, noise[k], out=y)
            if driven:      # the legs' potentiometers, through the ADC
                # noise holds standard normals times the leg sigma times the scale
                y[:6] = potentiometer_legs(s, noise[k, :6] / params.leg_length_std,
                                           backend.constants, 1.0)
            elif quantum > 0:
                y[:6] = np.round(y[:6] / quantum) * quantum
            if faults is not None:
                faults.sensors(k, y, y_true)
            ages = faults.ages(k) if hasattr(faults, "ages") else (0, 0)
            if ages != last_ages:          # the readings' true age (delay faults)
                controller.ctrl.set_measurement_ages(*ages)
                last_ages = ages
            status, F = controller.step(k, y, xi, reference.t[k])
            if probe is not None:
                probe(k, controller.ctrl)
            if force_noise is None:
                F_applied[:] = F
            else:
                np.add(F, force_noise[k], out=F_applied)
            if faults is not None:
                faults.actuators(k, F_applied)
            rec_status[k] = status
            rec_conditions[k] = controller.ctrl.conditions
            rec_xi[k] = xi
            rec_xi_hat[k] = controller.estimate()
            rec_y[k] = y
            rec_F[k] = F
            done = k + 1
            if driven:      # the actuator faults act on the duty's effect (faults.py)
                rec_duty[k] = controller.duty()
                duty_applied = rec_duty[k].copy()
                if faults is not None:
                    faults.actuators(k, duty_applied)
                plant.step(duty_applied)
            else:
                plant.step(F_applied)
            if not np.all(np.isfinite(plant.state)):
                raise SimulationError(f"the plant state became non-finite at "
                                      f"t = {reference.t[k]:.2f} s")
            progress.update(k)
    except SimulationError as exc:
        progress.close()
        exc.result = result(done) if done > 0 else None
        raise
    progress.close()
    return result(n)


def _simulate_in_c(reference: Reference, params: Params, backend, opt: SimOptions,
                   noise: np.ndarray, force_noise: np.ndarray | None, feedforward: bool,
                   plant, faults) -> SimResult:
    """The run with ``loop="c"``, in one C call (:func:`runtime_py.sim.c_loop.run`;
    the arguments as :func:`simulate` has them, ``noise`` (N, 12) and
    ``force_noise`` (N, 6) or None drawn as the Python loop draws them): its
    records as a ``SimResult``, or ``SimulationError`` with the result up to
    the stop."""
    if plant is not None and not isinstance(plant, ParametricPlant):
        raise ValueError(f"the C loop runs the generated plant or a sim.ParametricPlant, "
                         f"not {getattr(plant, 'name', type(plant).__name__)}")
    driven = opt.actuators == "p16"
    if plant is not None and plant.driven != driven:
        raise ValueError(f"the parametric plant is for {'P16' if plant.driven else 'ideal'} "
                         f"legs, the run for {opt.actuators}")
    run = c_loop.run(reference, params, backend, opt, noise, force_noise, feedforward, plant,
                     faults)
    result = _c_loop_result(run, reference, opt, backend, plant, faults)
    if run.stop == c_loop.STOP_LEG_LIMIT:
        k, i = run.stop_sample, run.stop_leg
        raise SimulationError(
            f"leg {i + 1} is {run.stop_length:.5f} m long at t = {reference.t[k]:.2f} s, "
            f"outside its limits [{run.leg_limits[0]}, {run.leg_limits[1]}] m: the run stops",
            result if run.samples > 0 else None)
    if run.stop == c_loop.STOP_NONFINITE:
        raise SimulationError(f"the plant state became non-finite at "
                              f"t = {reference.t[run.stop_sample]:.2f} s", result)
    return result


def _c_loop_result(run, reference: Reference, opt: SimOptions, backend, plant,
                   faults) -> SimResult:
    """The ``SimResult`` of the C loop's records (``c_loop.CLoopRun``): its first
    ``run.samples`` rows."""
    rows, a = run.samples, run.records
    ref = reference if rows == reference.t.size else reference.head(rows)
    name = plant.name if plant is not None else (
        "generated model, P16 legs" if opt.actuators == "p16" else "generated model")
    return SimResult(ref, opt, ref.t, a["xi"][:rows], a["xi_hat"][:rows], a["y"][:rows],
                     a["F"][:rows], run.wall_s, backend.name + ", C controller, C loop",
                     loop_constants(backend.constants, opt.paper)[0].name, None,
                     a["status"][:rows], name, tuple(getattr(faults, "specs", ())),
                     plant.params_sha256 if plant is not None else backend.params_sha256,
                     None if a["duty"] is None else a["duty"][:rows],
                     a["conditions"][:rows])
