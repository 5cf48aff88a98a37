"""Linear designs on the feedback-linearized platform: LQR gain and EKF matrices.

Under exact feedback linearization the platform is the double integrator
qdd = u (eq. 16): A = [[0, I6], [0, 0]], B = [[0], [I6]] (12 x 12, 12 x 6).
"""
from __future__ import annotations

import control
import numpy as np

from .params import Params


def double_integrator(nq: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Continuous double integrator (A (2nq, 2nq), B (2nq, nq))."""
    a = np.zeros((2 * nq, 2 * nq))
    a[:nq, nq:] = np.eye(nq)
    b = np.zeros((2 * nq, nq))
    b[nq:, :] = np.eye(nq)
    return a, b


def lqr_gain(params: Params) -> np.ndarray:
    """Continuous LQR gain K (6, 12) of the double integrator with N, O (eq. 19).

    ``method="scipy"`` so that the presence of slycot cannot change the result.
    """
    a, b = double_integrator()
    k, _, _ = control.lqr(a, b, params.state_weight, params.input_weight, method="scipy")
    return np.asarray(k, dtype=float)


def ekf_prediction_matrices(params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Forward-Euler discretization of the double integrator (eq. 21).

    Returns A_d (12, 12) = [[I, dt I], [0, I]] and B_d (12, 6) = [[0], [dt I]].
    """
    dt = params.sample_time
    ad = np.eye(12)
    ad[:6, 6:] = dt * np.eye(6)
    bd = np.zeros((12, 6))
    bd[6:, :] = dt * np.eye(6)
    return ad, bd
