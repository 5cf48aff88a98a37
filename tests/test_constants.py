"""One data path for the constants: every runtime reads the gains, EKF
matrices and limits from the generated stewart_params.h, as the C runtime does."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from modelgen.control_design import lqr_gain, physical_ekf_tuning
from runtime_py.native.compiled import CompiledModel, GeneratedError, read_constants
from runtime_py.sim.scenarios import step
from runtime_py.reference.ekf import loop_constants
from runtime_py.sim.backends import CompiledBackend
from runtime_py.sim.loop import simulate
from runtime_py.sim.options import SimOptions

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_the_header_holds_the_generators_numbers_losslessly(params, model):
    c = read_constants(REPO / "generated")
    assert np.array_equal(c["STEWART_LQR_GAIN"], lqr_gain(params))
    assert np.array_equal(c["STEWART_LQR_PAPER_GAIN"], lqr_gain(params, paper=True))
    tuning = physical_ekf_tuning(params, model)
    assert np.array_equal(c["STEWART_EKF_PHI"], tuning.transition)
    assert np.array_equal(c["STEWART_EKF_PROCESS_NOISE"], tuning.process_noise)
    assert np.array_equal(c["STEWART_EKF_INITIAL_COVARIANCE"], tuning.initial_covariance)
    assert c["STEWART_MAX_FORCE"] == params.max_force and c["STEWART_SAMPLE_TIME"] == 0.01
    assert c["STEWART_HOME_POSE"].shape == (6,) and c["STEWART_LQR_GAIN"].shape == (6, 12)


def _tampered(tmp_path: Path, name: str, factor: float) -> Path:
    gen = tmp_path / "gen"
    shutil.copytree(REPO / "generated", gen)
    header = gen / "stewart_params.h"
    text = header.read_text()
    m = re.search(rf"static const double {name}\[\d+\] = \{{([^}}]*)\}};", text)
    values = [float(v) * factor for v in m.group(1).replace("\n", " ").split(",") if v.strip()]
    body = "\n" + "".join(f"  {v!r},\n" for v in values)
    header.write_text(text[:m.start(1)] + body + text[m.end(1):])
    return gen


@pytest.mark.slow
def test_the_python_loop_uses_the_generated_gain(tmp_path, params):
    """A gain changed in the header (and only there) changes the Python loop."""
    gen = _tampered(tmp_path, "STEWART_LQR_GAIN", 0.5)
    cm = CompiledModel(gen, REPO / "build" / "host")
    _, K = loop_constants(cm.constants, paper=False)
    np.testing.assert_array_equal(K, 0.5 * lqr_gain(params))
    ref = step()
    short = type(ref)(ref.name, ref.t[:300], ref.q_des[:300], ref.qd_des[:300],
                      ref.qdd_des[:300], ref.xi0)
    base = simulate(short, params, CompiledBackend(CompiledModel(REPO / "generated",
                                                                 REPO / "build" / "host")),
                    SimOptions(seed=0))
    soft = simulate(short, params, CompiledBackend(cm), SimOptions(seed=0))
    # half the gain: the z step from 0.32 to 0.40 m is slower, by millimetres
    assert abs(soft.xi[150, 2] - 0.4) > abs(base.xi[150, 2] - 0.4) + 3e-3


def test_a_header_without_the_constants_is_refused(tmp_path):
    gen = tmp_path / "gen"
    shutil.copytree(REPO / "generated", gen)
    (gen / "stewart_params.h").write_text("/* empty */\n")
    with pytest.raises(GeneratedError, match="STEWART_LQR_GAIN"):
        read_constants(gen)


def test_simulate_refuses_code_generated_from_other_parameters(params):
    from runtime_py.native.compiled import ProvenanceError

    backend = CompiledBackend(CompiledModel(REPO / "generated", REPO / "build" / "host"))
    heavier = params.replace(platform_mass=params.platform_mass + 0.1)
    ref = step()
    with pytest.raises(ProvenanceError, match="not from default_params.toml \\(modified\\)"):
        simulate(ref, heavier, backend, SimOptions())
