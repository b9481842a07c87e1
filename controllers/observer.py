"""The discrete disturbance observer of the paper: fhan (eq 24), the nonlinear DO (eq 25) and
the linear DO (eq 42).

Both observers estimate ``x`` (speed, r/min) and the lumped disturbance ``D`` (r/min/s) of a
first-order model ``dx/dt = f(x, u) + D``; they differ only in ``f``: ``A0 x² + B0 x + g0 u``
(eq 20) or ``B x + C u`` (eq 36).
"""

from __future__ import annotations

import math
from typing import Callable

from .config import ObserverGains


def fhan(x1: float, x2: float, r0: float, h0: float) -> float:
    """The discrete time-optimal control law of eq (24), ``fhan(x1, x2, r0, h0)``.

    Parameters
    ----------
    x1, x2 : float
        the error and the scaled error rate (the observer passes e1 and c·e2).
    r0 : float
        gain: the largest "acceleration" the law commands, > 0.
    h0 : float
        filter factor, > 0 (the observer passes k_h·h(k)).

    Returns
    -------
    float
        The law's output, within +/- r0.
    """
    d = r0 * h0
    d0 = h0 * d
    y = x1 + h0 * x2
    if abs(y) > d0:
        a0 = math.sqrt(d * d + 8.0 * r0 * abs(y))
        a = x2 + 0.5 * (a0 - d) * math.copysign(1.0, y)
    else:
        a = x2 + y / h0
    if abs(a) > d:
        return -r0 * math.copysign(1.0, a)
    return -r0 * a / d


class DisturbanceObserver:
    """Discrete disturbance observer, eqs (22), (25) and (42).

    Use per control step k: :meth:`correct` with the measured speed x(k) (gives the estimate
    ẑ2(k) and its increment), then, once u(k) is known, :meth:`predict` with u(k) and h(k).

    Parameters
    ----------
    gains : ObserverGains
        lambda, r0, c, k_h.
    model : callable
        ``model(x, u) -> dx/dt`` without the disturbance (r/min/s).
    """

    def __init__(self, gains: ObserverGains, model: Callable[[float, float], float]):
        self.gains = gains
        self.model = model
        self.started = False
        self.z1 = self.z2 = self.z2_prev = 0.0
        self.e1 = self.e1_prev = 0.0
        self.h_prev = 0.0

    def start(self, x: float) -> None:
        """Start at speed ``x``: ẑ1 = x, ẑ2 = 0 (paper §IV-A, the observer starts at 300 r/min).

        Parameters
        ----------
        x : float
            The measured speed, r/min.
        """
        self.started = True
        self.z1, self.z2, self.z2_prev = float(x), 0.0, 0.0
        self.e1 = self.e1_prev = 0.0
        self.h_prev = 0.0

    def correct(self, x: float) -> tuple[float, float]:
        """Take the measured x(k).

        Parameters
        ----------
        x : float
            The measured speed x(k), r/min.

        Returns
        -------
        tuple of (float, float)
            (ẑ2(k), ẑ2(k) − ẑ2(k−1)), r/min/s.
        """
        self.e1_prev, self.e1 = self.e1, self.z1 - x
        return self.z2, self.z2 - self.z2_prev

    def predict(self, x: float, u: float, h: float) -> None:
        """Advance to k+1 with the applied u(k) and the step h(k) (eq 25 / 42).

        Parameters
        ----------
        x : float
            The speed the model is evaluated at, r/min.
        u : float
            The fuel that drives the model over the step, mg.
        h : float
            The step h(k), s.
        """
        g = self.gains
        e1 = self.e1
        e2 = (e1 - self.e1_prev) / self.h_prev if self.h_prev > 0.0 else 0.0  # e2 from e1 differences
        v = -g.lambda_ * e2 + fhan(e1, g.c * e2, g.r0, g.k_h * h)
        self.z2_prev = self.z2
        self.z1 = self.z1 + h * (self.model(x, u) + self.z2)
        self.z2 = self.z2 + h * v
        self.h_prev = h

    def rebase(self, delta_rate: float) -> None:
        """Shift the disturbance estimate without a step in the predicted rate.

        Used when the model under the observer is switched.

        Parameters
        ----------
        delta_rate : float
            The old model's rate minus the new one's, r/min/s.
        """
        self.z2 += delta_rate
        self.z2_prev += delta_rate
