"""The backends of the loop: the generated functions and constants it calls, compiled
(:class:`CompiledBackend`, the C of ``generated/``) or in CasADi's virtual machine
(:class:`CasadiBackend`, for comparison)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from modelgen import paths
from runtime_py.native.compiled import read_constants, read_manifest, CompiledModel


LOOP_FUNCTIONS = ("measurement", "ekf_step", "ekf_step_sparse", "fl_lqr_control", "plant_step",
                  "fk_newton", "leg_lengths", "leg_jacobian", "plant_step_driven", "duty_for_force",
                  "leg_accel_bias", "forward_dynamics", "measurement_and_jacobian", "drift_parity",
                  "fast_predict", "fast_update", "fast_law")


class CompiledBackend:
    """The generated C functions (``modelgen.compiled.CompiledModel``)."""

    name = "compiled C"

    def __init__(self, compiled=None):
        if compiled is None:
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

    def clone(self):
        return _CasadiFunction(self.f)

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

        self.model = model
        self.functions = {n: _CasadiFunction(getattr(model, n)) for n in LOOP_FUNCTIONS}
        self.generated = Path(generated) if generated is not None else paths.default_generated()
        self.constants = read_constants(self.generated)
        self.params_sha256 = read_manifest(self.generated)["params_sha256"]
