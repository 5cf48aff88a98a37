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

import time

import numpy as np

from modelgen.params import Params

from runtime_py.native.compiled import check_provenance
from runtime_py.reference.ekf import loop_constants
from runtime_py.sim import c_loop
from runtime_py.sim.backends import CasadiBackend, CompiledBackend
from runtime_py.sim.options import (
    SimOptions, SimResult, SimulationError, law_reference, validate_options,
)
from runtime_py.sim.plants import DrivenPlant, GeneratedPlant, ParametricPlant
from runtime_py.sim.progress import Progress
from runtime_py.sim.scenarios import Reference
from runtime_py.sim.sensors import potentiometer_legs, sensor_noise


class _PythonLoop:
    """The Python runtime's controller in the loop: :mod:`runtime_py.reference.fast`'s
    ``FastController``, or with ``controller="python-reference"`` the reference
    implementation it equals (:mod:`runtime_py.reference.controller`)."""

    def __init__(self, backend, opt: SimOptions, reference: Reference, feedforward: bool):
        # the fast path by default; "python-reference": the readable reference
        # implementation (the benchmark's and the equivalence test's)
        if opt.controller == "python-reference":
            from runtime_py.reference.controller import PythonController as controller
        else:
            from runtime_py.reference.fast import FastController as controller
        self.ctrl = controller(backend, paper=opt.paper, feedforward=feedforward,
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
    if opt.loop == "c":
        if isinstance(backend, CasadiBackend):
            raise ValueError("the C loop runs the compiled generated code, not CasADi's "
                             "virtual machine")
        return _simulate_in_c(reference, params, backend, opt, noise, force_noise, feedforward,
                              plant, faults)
    return _PythonRun(reference, params, backend, opt, feedforward, plant, faults, probe,
                      noise, force_noise).run()


class _PythonRun:
    """One run of the Python loop (``simulate`` with ``loop="python"``): the
    plant, the controller and the records, sample by sample."""

    def __init__(self, reference: Reference, params: Params, backend, opt: SimOptions,
                 feedforward: bool, plant, faults, probe, noise: np.ndarray,
                 force_noise: np.ndarray | None):
        n = reference.t.size
        self.reference, self.params, self.backend, self.opt = reference, params, backend, opt
        self.faults, self.probe, self.noise, self.force_noise = faults, probe, noise, force_noise
        self.driven = opt.actuators == "p16"
        if plant is None:
            plant = (DrivenPlant if self.driven else GeneratedPlant)(backend, reference.xi0)
        self.plant = plant
        self.controller = (_CControllerLoop(backend, opt, reference, feedforward, params)
                           if opt.controller == "c"
                           else _PythonLoop(backend, opt, reference, feedforward))
        self.y = np.zeros(12)
        self.F_applied = np.zeros(6)
        self.rec_duty = np.zeros((n, 6)) if self.driven else None
        self.rec_xi = np.empty((n, 12))
        self.rec_xi_hat = np.empty((n, 12))
        self.rec_y = np.empty((n, 12))
        self.rec_F = np.empty((n, 6))
        self.rec_status = np.zeros(n, dtype=np.int32)
        self.rec_conditions = np.zeros(n, dtype=np.uint32)
        self.last_ages = (0, 0)   # the simulated readings are current unless a delay fault says
        self.controller.ctrl.set_measurement_ages(*self.last_ages)
        self.t0 = time.perf_counter()

    def run(self) -> SimResult:
        n = self.reference.t.size
        progress = Progress(n, self.opt.progress)
        done = 0      # samples recorded
        try:
            for k in range(n):
                self.sample(k)
                done = k + 1
                self.advance(k)
                progress.update(k)
        except SimulationError as exc:
            progress.close()
            exc.result = self.result(done) if done > 0 else None
            raise
        progress.close()
        return self.result(n)

    def measure(self, k: int, y_true: np.ndarray) -> np.ndarray:
        """The readings y (12,) the controller gets at sample k: noise, the
        potentiometers (P16 legs) or the encoders' quantum, the sensor faults."""
        s, y, noise, params, faults = y_true[:6], self.y, self.noise, self.params, self.faults
        np.add(y_true, noise[k], out=y)
        if self.driven:      # the legs' potentiometers, through the ADC
            # noise holds standard normals times the leg sigma times the scale
            y[:6] = potentiometer_legs(s, noise[k, :6] / params.leg_length_std,
                                       self.backend.constants, 1.0)
        elif params.leg_length_quantum > 0:
            quantum = params.leg_length_quantum
            y[:6] = np.round(y[:6] / quantum) * quantum
        if faults is not None:
            faults.sensors(k, y, y_true)
        return y

    def sample(self, k: int) -> None:
        """Sample k up to the plant's input: the readings, the controller's
        step (with the readings' true age), the records."""
        plant, controller, faults, reference = self.plant, self.controller, self.faults, self.reference
        xi = plant.state
        y_true = plant.measure()
        s = y_true[:6]
        smin, smax = plant.min_length, plant.max_length
        if s.min() < smin or s.max() > smax:
            i = int(np.argmax(np.maximum(smin - s, s - smax)))
            raise SimulationError(
                f"leg {i + 1} is {s[i]:.5f} m long at t = {reference.t[k]:.2f} s, outside "
                f"its limits [{smin}, {smax}] m: the run stops")
        y = self.measure(k, y_true)
        ages = faults.ages(k) if hasattr(faults, "ages") else (0, 0)
        if ages != self.last_ages:          # the readings' true age (delay faults)
            controller.ctrl.set_measurement_ages(*ages)
            self.last_ages = ages
        status, F = controller.step(k, y, xi, reference.t[k])
        if self.probe is not None:
            self.probe(k, controller.ctrl)
        if self.force_noise is None:
            self.F_applied[:] = F
        else:
            np.add(F, self.force_noise[k], out=self.F_applied)
        if faults is not None:
            faults.actuators(k, self.F_applied)
        self.rec_status[k] = status
        self.rec_conditions[k] = controller.ctrl.conditions
        self.rec_xi[k] = xi
        self.rec_xi_hat[k] = controller.estimate()
        self.rec_y[k] = y
        self.rec_F[k] = F

    def advance(self, k: int) -> None:
        """The plant's step over sample k, under the forces (or the duties)."""
        plant = self.plant
        if self.driven:      # the actuator faults act on the duty's effect (faults.py)
            self.rec_duty[k] = self.controller.duty()
            duty_applied = self.rec_duty[k].copy()
            if self.faults is not None:
                self.faults.actuators(k, duty_applied)
            plant.step(duty_applied)
        else:
            plant.step(self.F_applied)
        if not np.isfinite(plant.state).all():
            raise SimulationError(f"the plant state became non-finite at "
                                  f"t = {self.reference.t[k]:.2f} s")

    def result(self, rows: int) -> SimResult:
        reference, opt, controller = self.reference, self.opt, self.controller
        ref = reference if rows == reference.t.size else reference.head(rows)
        return SimResult(ref, opt, ref.t, self.rec_xi[:rows], self.rec_xi_hat[:rows],
                         self.rec_y[:rows], self.rec_F[:rows], time.perf_counter() - self.t0,
                         self.backend.name + (", C controller" if opt.controller == "c" else ""),
                         controller.name, controller.fk_iterations, self.rec_status[:rows],
                         self.plant.name, tuple(getattr(self.faults, "specs", ())),
                         getattr(self.plant, "params_sha256", ""),
                         None if self.rec_duty is None else self.rec_duty[:rows],
                         self.rec_conditions[:rows])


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
