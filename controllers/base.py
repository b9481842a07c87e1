"""What every speed controller sees and returns, once per firing.

The loop (``hil.study.runs``) owns timing, start mode, limits and logging; a controller only
computes its step (python-can's ``recv``/``_recv_internal`` split, ``../shared/STYLE.md``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """The controller's inputs at control step k.

    Attributes
    ----------
    t_s : float
        time of the step.
    x_rpm : float
        measured speed x(k): mean over the last 120° of crank, from the tooth timer.
    h_s : float
        measured time of the last 120°, h(k).
    u_prev_mg : float
        fuel actually applied at step k−1 (after the limiter), u_act(k−1).
    u_lmt_mg : float
        the fuel limit in force now, u_lmt(t) (smoke limiter and u_max).
    x_ref_rpm : ndarray
        reference speed over the prediction horizon, x_r(k+1) .. x_r(k+p).
    ref_rpm, target_rpm, ramp_rpm_per_s : float
        what the projection came from: the present ramped reference, the telegraph target and
        the ramp rate (for a controller that projects itself, as the firmware does).
    boost_pa : float
        intake manifold pressure (the smoke limiter's input).
    """

    t_s: float
    x_rpm: float
    h_s: float
    u_prev_mg: float
    u_lmt_mg: float
    x_ref_rpm: np.ndarray
    ref_rpm: float = float("nan")
    target_rpm: float = float("nan")
    ramp_rpm_per_s: float = float("nan")
    boost_pa: float = float("nan")


class Controller(ABC):
    """A speed controller: :meth:`start` once at closed-loop entry, then :meth:`step` per firing."""

    name: str = "controller"

    @abstractmethod
    def start(self, x_rpm: float, u_mg: float) -> None:
        """Enter closed loop at speed ``x_rpm`` with ``u_mg`` the fuel applied so far.

        Parameters
        ----------
        x_rpm : float
            The measured speed at closed-loop entry, r/min.
        u_mg : float
            The fuel applied so far, mg (bumpless entry).
        """

    @abstractmethod
    def step(self, m: Measurement) -> float:
        """The fuel command u(k) in mg (the loop limits it to [0, u_lmt]).

        Parameters
        ----------
        m : Measurement
            The inputs at control step k.

        Returns
        -------
        float
            The fuel command before the limiter, mg.
        """

    def telemetry(self) -> dict[str, float]:
        """Internal signals worth logging (observer states, active model, ...).

        Returns
        -------
        dict of str to float
            Signal name (with its unit) -> value.
        """
        return {}
