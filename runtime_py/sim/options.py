"""What a closed-loop run includes (:class:`SimOptions`, checked by
:func:`validate_options`) and what it records (:class:`SimResult`), and the
error that stops it (:class:`SimulationError`)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from runtime_py.sim.scenarios import Reference


VELOCITY_REFERENCES = ("paper", "zero")


#: the legs of the plant: "ideal" force sources (the paper's model) or the
#: P16 + L298N drive of modelgen.drive, commanded by duty
ACTUATORS = ("ideal", "p16")


#: how the controller turns forces into duties on P16 legs (controller.DRIVE_STAGES)
DRIVE_LAWS = ("static", "feedforward", "governed", "servo")


#: the controller in the loop: the Python runtime's (its fast path,
#: runtime_py.reference.fast), the same algorithm in its readable reference
#: implementation (runtime_py.reference.controller: the benchmark's and the
#: equivalence test's), or the C runtime's
CONTROLLERS = ("python", "python-reference", "c")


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
    #: "python": the EKF and control law of the Python runtime (generated ekf_step
    #: and fl_lqr_control; "python-reference" the same in its reference
    #: implementation, CONTROLLERS); "c": the C runtime's controller (runtime_c/) through ctypes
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
    if opt.controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, "
                         f"not {opt.controller!r}")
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
