"""The PID with a gain window (``PID-W``): PID-GS on a shaped speed error.

Commercial engine governors give their PID a speed-error window: inside it the gains are the
tuned ones, outside it the error is amplified by a gain ratio, so that a large transient (a load
step, a telegraph move) is met hard while steady running, where the error is tooth noise and sea
ripple, stays gentle. With e = x_r − x (r/min), the window's half-width w > 0 and the gain ratio
g >= 1::

    e_w = e                                   if |e| <= w
    e_w = sign(e) (w + g (|e| − w))           otherwise

(continuous at |e| = w; g = 1 is PID-GS exactly). The P, I and D actions all act on e_w: the
proportional and integral terms on e_w itself, the derivative (on the measurement, as PID-GS's)
scaled by the slope d e_w / d e (1 inside, g outside), the derivative of e_w with the reference
held. The gains are PID-GS's rule: K_p, K_i = K_p / T_i, T_d, T_f interpolated in the reference
between the schedule's sets (:func:`controllers.design.interpolate_gains`).

The window is computed as ``e + sign(e) (g − 1)(|e| − w)`` outside it, the same number in exact
arithmetic, so that g = 1 adds an exact zero and PID-W is PID-GS bit for bit. The firmware's law is
``firmware/src/dg_law_pid_w.c``.
"""

from __future__ import annotations

import math

from .design import PidGains, PidWindow
from .pid import ScheduledPidController


def window_error(e_rpm: float, window_rpm: float, gain_ratio: float) -> float:
    """The shaped error e_w of the gain window.

    Parameters
    ----------
    e_rpm : float
        The speed error e, r/min.
    window_rpm : float
        w, the window's half-width, r/min (> 0).
    gain_ratio : float
        g, the slope outside the window (>= 1).

    Returns
    -------
    float
        e_w, r/min: e inside, sign(e) (w + g (|e| − w)) outside.
    """
    excess = abs(e_rpm) - window_rpm
    if excess <= 0.0:
        return e_rpm
    return e_rpm + math.copysign((gain_ratio - 1.0) * excess, e_rpm)


def window_slope(e_rpm: float, window_rpm: float, gain_ratio: float) -> float:
    """d e_w / d e at ``e_rpm``: 1 inside the window (its edge included), g outside.

    Parameters
    ----------
    e_rpm : float
        The speed error e, r/min.
    window_rpm : float
        w, r/min.
    gain_ratio : float
        g.

    Returns
    -------
    float
    """
    return 1.0 if abs(e_rpm) <= window_rpm else gain_ratio


class WindowPidController(ScheduledPidController):
    """PID-GS acting on the windowed error e_w (:func:`window_error`).

    Parameters
    ----------
    speeds_rpm : sequence of float
        The design's reference speeds, ascending.
    gains : tuple of PidGains
        One gain set per reference speed.
    window : PidWindow
        w and g.
    name : str
        The controller's name in reports.

    Raises
    ------
    ValueError
        Not one gain set per reference speed, w <= 0 or g < 1 (or not finite).
    """

    def __init__(self, speeds_rpm, gains: tuple[PidGains, ...], window: PidWindow, *, name: str = "PID-W"):
        w, g = window.window_rpm, window.gain_ratio
        if not (math.isfinite(w) and w > 0.0 and math.isfinite(g) and g >= 1.0):
            raise ValueError(f"PID-W window_rpm = {w!r}, gain_ratio = {g!r}: need window_rpm > 0 and gain_ratio >= 1")
        super().__init__(speeds_rpm, gains, name=name)
        self.window = window

    def _shape(self, e_rpm: float) -> tuple[float, float]:
        """The windowed error and its slope (:func:`window_error`, :func:`window_slope`).

        Parameters
        ----------
        e_rpm : float
            The speed error, r/min.

        Returns
        -------
        e_shaped : float
            e_w, r/min.
        slope : float
            d e_w / d e.
        """
        w = self.window
        return (window_error(e_rpm, w.window_rpm, w.gain_ratio), window_slope(e_rpm, w.window_rpm, w.gain_ratio))


def pid_window(design) -> WindowPidController:
    """PID-W of a design: its ``pid_window_schedule`` and its window (:meth:`Design.window`).

    Parameters
    ----------
    design : Design
        An identified design with ``pid_window_schedule`` (``dieselgov identify`` attaches
        ``controllers/pid_gains.toml``'s).

    Returns
    -------
    WindowPidController

    Raises
    ------
    DesignError
        The design has no ``pid_window_schedule``.
    """
    from .config import DesignError

    if design.pid_window_schedule is None:
        raise DesignError("the design has no pid_window_schedule: identify with the tuned gains (`dieselgov identify`, "
                          "its default --gains controllers/pid_gains.toml, which has [[pid_window_schedule]]) or tune "
                          "PID-W and pass its design with --design")
    return WindowPidController(design.params.speeds_rpm, design.pid_window_schedule, design.window(), name="PID-W")
