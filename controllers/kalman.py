"""Option (d) of DOLMMPC: the linear observer as a steady-state Kalman filter from identified noise.

The observer's model is the linear DO's (eq 42) without fhan: per step

    ẑ1(k+1) = ẑ1(k) + h (B x(k) + C u + ẑ2(k)),   ẑ2(k+1) = ẑ2(k)         (predict)
    ε = x(k+1) − ẑ1(k+1);   ẑ1 += L1 ε;   ẑ2 += L2 ε                        (correct)

with the disturbance D a random walk (increment variance q_d per firing) and the measured speed
carrying white noise of variance r_x. The gain L = [L1, L2] is the steady-state Kalman gain of
F = [[1, h], [0, 1]], H = [1, 0], Q = diag(0, q_d), R = r_x (:func:`kalman_gain`, by
:func:`scipy.linalg.solve_discrete_are`), one per reference speed at that speed's step h.

q_d and r_x come from data (:func:`identify_noise`): the one-step residual
w(k) = x(k+1) − x(k) − h (B x(k) + C u) is h D(k) + v(k+1) − v(k), so its difference
Δw(k) = h ΔD + v(k+1) − 2 v(k) + v(k−1) has the autocovariances γ0 = h² q_d + 6 r_x,
γ1 = −4 r_x, γ2 = r_x (0 beyond): a least-squares fit of (h² q_d, r_x) to γ0..γ2.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.linalg import solve_discrete_are


class NoiseError(ValueError):
    """Data that cannot determine the noise (too short, or variances not positive)."""


def kalman_gain(h_s: float, q_d: float, r_x: float) -> tuple[float, float]:
    """The steady-state Kalman gain [L1, L2] of the speed/disturbance model at step ``h_s``.

    Parameters
    ----------
    h_s : float
        The step, s.
    q_d : float
        The disturbance increment's variance per step, (r/min/s)².
    r_x : float
        The speed measurement's noise variance, (r/min)².

    Returns
    -------
    l1 : float
        The gain on the speed, dimensionless.
    l2 : float
        The gain on the disturbance, 1/s.
    """
    f = np.array([[1.0, h_s], [0.0, 1.0]])
    hm = np.array([[1.0, 0.0]])
    q = np.diag([0.0, q_d])
    p = solve_discrete_are(f.T, hm.T, q, np.array([[r_x]]))
    k = p @ hm.T / (hm @ p @ hm.T + r_x)[0, 0]
    return float(k[0, 0]), float(k[1, 0])


def identify_noise(segments: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """q_d and r_x from per-firing data of steady running (see the module's docstring).

    Each segment's Δw gives three autocovariances γ0 = h² q_d + 6 r_x, γ1 = −4 r_x, γ2 = r_x (h its
    mean step); one non-negative least-squares fit (:func:`scipy.optimize.nnls`) of (q_d, r_x) to all
    the segments' together, each equation scaled by the segment's γ0 so that every speed counts alike.

    Parameters
    ----------
    segments : sequence of (x_rpm, h_s, rate_rpm_s)
        Per segment (e.g. one reference speed), arrays of shape (n,): the measured speed x(k) (r/min),
        the step h(k) from x(k) to x(k+1) (s) and the model's rate B x(k) + C u over it (r/min/s); the
        last h and rate are unused.

    Returns
    -------
    q_d : float
        The disturbance increment variance per firing, (r/min/s)².
    r_x : float
        The measurement noise variance, (r/min)².

    Raises
    ------
    NoiseError
        No segment, one of fewer than 50 firings, or a fit that leaves a variance at zero.
    """
    from scipy.optimize import nnls

    if not segments:
        raise NoiseError("identify_noise needs at least one segment of steady running")
    rows, rhs = [], []
    for x_rpm, h_s, rate_rpm_s in segments:
        x, h, rate = (np.asarray(a, dtype=float) for a in (x_rpm, h_s, rate_rpm_s))
        if x.size < 50:
            raise NoiseError(f"identify_noise needs at least 50 firings of steady running per segment, got {x.size}")
        w = x[1:] - x[:-1] - h[:-1] * rate[:-1]
        dw = np.diff(w)
        dw = dw - dw.mean()
        gam = [float(dw[lag:] @ dw[: dw.size - lag]) / dw.size for lag in range(3)]
        h2 = float(np.mean(h[:-1]) ** 2)
        scale = 1.0 / max(gam[0], 1e-300)
        rows += [[h2 * scale, 6.0 * scale], [0.0, -4.0 * scale], [0.0, scale]]
        rhs += [g * scale for g in gam]
    (q, r), _ = nnls(np.array(rows), np.array(rhs))
    if not (q > 0.0 and r > 0.0):
        raise NoiseError(f"the data give q_d = {q:.3g}, r_x = {r:.3g}: not both positive; take longer steady "
                         "running with the load noise on")
    return float(q), float(r)


class KalmanObserver:
    """The linear observer with a steady-state Kalman gain.

    The interface of :class:`controllers.observer.DisturbanceObserver` (``start``, ``correct``,
    ``predict``, ``rebase``, ``z1``, ``z2``).

    Parameters
    ----------
    gains : sequence of (float, float)
        [L1, L2] per reference speed (:func:`kalman_gain`).
    model : callable
        ``model(x, u) -> dx/dt`` without the disturbance (r/min/s), of the active table.
    active : callable
        () -> the index of the active table (whose gain applies).
    """

    def __init__(self, gains: Sequence[tuple[float, float]], model: Callable[[float, float], float],
                 active: Callable[[], int]):
        self.gains = tuple(gains)
        self.model = model
        self.active = active
        self.started = False
        self.z1 = self.z2 = self.z2_prev = 0.0

    def start(self, x: float) -> None:
        """Start at speed ``x``: ẑ1 = x, ẑ2 = 0.

        Parameters
        ----------
        x : float
            The measured speed, r/min.
        """
        self.started = True
        self.z1, self.z2, self.z2_prev = float(x), 0.0, 0.0
        self._predicted = False

    def correct(self, x: float) -> tuple[float, float]:
        """Take the measured x(k): correct by the innovation (after a prediction).

        Parameters
        ----------
        x : float
            The measured speed x(k), r/min.

        Returns
        -------
        tuple of (float, float)
            (ẑ2(k), ẑ2(k) − ẑ2(k−1)), r/min/s.
        """
        if self._predicted:
            l1, l2 = self.gains[self.active()]
            eps = x - self.z1
            self.z1 += l1 * eps
            self.z2 += l2 * eps
        return self.z2, self.z2 - self.z2_prev

    def predict(self, x: float, u: float, h: float) -> None:
        """Advance to k+1 with the fuel ``u`` that drives the model over the step ``h``, the model at ``x``.

        Parameters
        ----------
        x : float
            The speed the model is evaluated at, r/min.
        u : float
            The fuel that drives the model over the step, mg.
        h : float
            The step h(k), s.
        """
        self.z2_prev = self.z2
        self.z1 = self.z1 + h * (self.model(x, u) + self.z2)
        self._predicted = True

    def rebase(self, delta_rate: float) -> None:
        """Shift the disturbance estimate without a step in the predicted rate (a model switch).

        Parameters
        ----------
        delta_rate : float
            The old model's rate minus the new one's, r/min/s.
        """
        self.z2 += delta_rate
        self.z2_prev += delta_rate
