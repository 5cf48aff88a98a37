"""The true platforms a closed loop runs against, and their sensors.

:class:`GeneratedPlant` is the generated ``plant_step`` of a compiled model
(the controller's own, or another parameter file's for a model mismatch),
:class:`DrivenPlant` the same on P16 legs, :class:`ParametricPlant` the
platform of physical parameters given as a vector (nothing generated or
compiled per variant).

A plant of another parameter file (:func:`mismatched_plant`) has its code in
a folder of its own, ``<build root>/plants/<sha12>/generated`` (sha12: the
first 12 hex digits of the sha256 of the file's bytes), generated once and
reused while it is current (byte for byte what the generator makes of the
file), regenerated atomically otherwise (``modelgen.codegen.write``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from modelgen import paths
from modelgen import plant as mp
from modelgen.params import Params

from runtime_py.native.compiled import CompiledModel


def plant_folder(plant_params: Params) -> Path:
    """The generated folder of a plant's parameters (it may not exist yet)."""
    return paths.build_root() / "plants" / plant_params.sha256[:12] / "generated"


def ensure_generated(plant_params: Params) -> Path:
    """The plant's generated folder, (re)generated only if missing or stale."""
    from modelgen.codegen import check, generate

    folder = plant_folder(plant_params)
    if not (folder.is_dir() and check(plant_params, folder).ok):
        generate(plant_params, folder)
    return folder


def plant_name(source: str, plant_params: Params) -> str:
    """How the metrics name the plant: its file as given and its hash."""
    return f"generated from {source} (sha256 {plant_params.sha256[:12]}...)"


def mismatched_plant(plant_params: Params, source: str, xi0: np.ndarray,
                     controller_params: Params, driven: bool = False):
    """A :class:`GeneratedPlant` of ``plant_params`` starting at ``xi0`` (12,)
    (``driven``: a :class:`DrivenPlant`, on the plant's own P16 legs); its leg
    limits are its own. ValueError if its sample time is not the controller's
    (its step would advance by another dt)."""
    if plant_params.sample_time != controller_params.sample_time:
        raise ValueError(f"{source}: simulation.sample_time = {plant_params.sample_time} s, "
                         f"the controller's is {controller_params.sample_time} s: they must agree")
    compiled = CompiledModel(ensure_generated(plant_params), paths.build_root() / "host")
    return (DrivenPlant if driven else GeneratedPlant)(compiled, xi0,
                                                       name=plant_name(source, plant_params))


class GeneratedPlant:
    """The true platform and its ideal sensors: the generated ``plant_step`` (RK4)
    and ``measurement`` of a compiled model (by default the controller's own;
    give another one, generated from other parameters, for a model mismatch).

    ``state`` (12,) is the true xi; ``measure()`` returns the noise-free y
    (12,), a view reused by the next call; ``step(F)`` advances one sample
    under constant leg forces F (6,), N. ``min_length``, ``max_length`` (m)
    are the legs' end stops.
    """

    def __init__(self, compiled, xi0: np.ndarray, name: str = "generated model"):
        fns = compiled.functions
        self.name = name
        self.params_sha256 = compiled.params_sha256
        self._meas, self._step = fns["measurement"], fns["plant_step"]
        self.state = np.array(xi0, dtype=float)
        self._F = np.zeros(6)
        self._meas.bind_input(0, self.state)
        self._step.bind_input(0, self.state)
        self._step.bind_input(1, self._F)
        self._next = self._step.out_buf[0]
        self.min_length = compiled.constants["STEWART_MIN_LEG_LENGTH"]
        self.max_length = compiled.constants["STEWART_MAX_LEG_LENGTH"]

    def measure(self) -> np.ndarray:
        self._meas.call()
        return self._meas.out_buf[0]

    def step(self, forces: np.ndarray) -> None:
        self._F[:] = forces
        self._step.call()
        self.state[:] = self._next


class DrivenPlant(GeneratedPlant):
    """The platform on P16 legs (the generated ``plant_step_driven``): ``step(duty)``
    advances one sample under constant duties (6,) in [-1, 1]."""

    def __init__(self, compiled, xi0: np.ndarray, name: str = "generated model, P16 legs"):
        super().__init__(compiled, xi0, name)
        self._step = compiled.functions["plant_step_driven"]
        self._duty = np.zeros(6)
        self._step.bind_input(0, self.state)
        self._step.bind_input(1, self._duty)
        self._next = self._step.out_buf[0]

    def step(self, duty: np.ndarray) -> None:
        self._duty[:] = duty
        self._step.call()
        self.state[:] = self._next


class ParametricPlant:
    """The platform of the physical parameters theta (``modelgen.plant``: the
    generated ``plant_step_param``, ``plant_step_driven_param`` and
    ``measurement_param``): a plant perturbed without generating or compiling
    anything, the same in the Python loop and in the C loop (``loop="c"``).

    ``theta`` (N_PLANT_PARAMETERS,) as ``modelgen.plant.plant_parameters``
    gives it; ``driven``: on P16 legs (``step(duty)``), else ``step(F)``.
    The leg limits ``min_length``, ``max_length`` are theta's. The interface of
    :class:`GeneratedPlant`."""

    def __init__(self, compiled, theta: np.ndarray, xi0: np.ndarray,
                 name: str = "parametric model", driven: bool = False,
                 params_sha256: str = ""):
        self.theta = np.array(theta, dtype=float)
        if self.theta.shape != (mp.N_PLANT_PARAMETERS,) or not np.all(np.isfinite(self.theta)):
            raise ValueError(f"theta must be {mp.N_PLANT_PARAMETERS} finite numbers "
                             "(modelgen.plant.plant_parameters)")
        self.name, self.driven, self.params_sha256 = name, driven, params_sha256
        fns = compiled.functions
        self._meas = fns["measurement_param"]
        self._step = fns["plant_step_driven_param" if driven else "plant_step_param"]
        self.state = np.array(xi0, dtype=float)
        self._u = np.zeros(6)
        self._meas.bind_input(0, self.state)
        self._meas.bind_input(1, self.theta)
        self._step.bind_input(0, self.state)
        self._step.bind_input(1, self._u)
        self._step.bind_input(2, self.theta)
        self._next = self._step.out_buf[0]
        self.min_length = float(self.theta[mp.index("legs.min_length")])
        self.max_length = float(self.theta[mp.index("legs.max_length")])

    @classmethod
    def from_params(cls, compiled, plant_params: Params, xi0: np.ndarray, generated_from: Params,
                    source: str | None = None, driven: bool = False) -> "ParametricPlant":
        """The platform of another parameter file; ValueError naming what else
        than the physical parameters differs from ``generated_from`` (the
        parameters ``compiled`` was generated from)."""
        problems = mp.parametric_problems(plant_params, generated_from)
        if problems:
            raise ValueError("; ".join(problems))
        name = plant_name(source or plant_params.source_name, plant_params) + ", parametric"
        return cls(compiled, mp.plant_parameters(plant_params), xi0, name, driven,
                   plant_params.sha256)

    def measure(self) -> np.ndarray:
        self._meas.call()
        return self._meas.out_buf[0]

    def step(self, u: np.ndarray) -> None:
        self._u[:] = u
        self._step.call()
        self.state[:] = self._next
