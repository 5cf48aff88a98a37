"""The sensors of the loop: the noise of the twelve readings (:func:`sensor_noise`)
and, on P16 legs, the potentiometers through the ADC (:func:`potentiometer_legs`)."""
from __future__ import annotations

import numpy as np

from modelgen.params import Params

from runtime_py.contracts import potentiometer_length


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
