"""The PID baseline.

Tuning method (one parameter set for all conditions, as the paper's comparison requires): the
SIMC rules (Skogestad 2003) applied to the linear model identified at the middle telegraph
speeds. The model ``dx/dt = B x + C u`` is a first-order process with gain K = −C/B (r/min per
mg) and time constant τ = −1/B; the effective dead time θ is one and a half firings at that
speed (the injection lands 60° after the control step and burns over the next 120°). SIMC:
``K_p = τ / (K (τ_c + θ))``, ``T_i = min(τ, 4 (τ_c + θ))`` with the closed-loop time constant
τ_c = 2θ, SIMC's robust choice. No derivative action: the speed ripple and tooth noise make it
a noise amplifier for no gain here (SIMC adds D only for second-order dominant processes).
:func:`simc_gains` does the computation; the identification step stores the result in the
design file.

Beside it, two PIDs tuned over closed loops by ``dieselgov tune`` (``hil/tuning/tune.py``) on the
same loop and limiter: one gain set for all conditions (``PID-T``, :class:`PidController` on the
design's ``pid_tuned``) and a gain-scheduled PID (``PID-GS``, :class:`ScheduledPidController`),
one gain set per reference speed interpolated in the reference, as industrial governors do.
"""

from __future__ import annotations

from .base import Controller, Measurement
from .design import LinearModel, PidGains, interpolate_gains, step_time_s


def simc_gains(model: LinearModel, *, tau_c_factor: float = 2.0, tf_s: float = 0.02) -> PidGains:
    """PI gains by the SIMC rules for the first-order model at ``model.speed_rpm``.

    Parameters
    ----------
    model : LinearModel
        The identified first-order model (B, C of eq 36) at its reference speed.
    tau_c_factor : float
        The closed-loop time constant in units of the dead time (1.5 control steps).
    tf_s : float
        The derivative filter's time constant, s (no derivative: the SIMC PI has none).

    Returns
    -------
    PidGains
        K_p (mg per r/min), T_i (s), T_d = 0, T_f.
    """
    gain = -model.c / model.b
    tau = -1.0 / model.b
    theta = 1.5 * step_time_s(model.speed_rpm)
    tau_c = tau_c_factor * theta
    kp = tau / (gain * (tau_c + theta))
    ti = min(tau, 4.0 * (tau_c + theta))
    return PidGains(kp=kp, ti_s=ti, td_s=0.0, tf_s=tf_s)


class PidController(Controller):
    """Discrete PID on the speed error with back-calculation anti-windup.

    ``u = K_p e + I + D``; ``I += K_p h/T_i e``; the derivative acts on the measurement through a
    first-order filter ``T_f``. When the limiter cuts the output, the integrator is set back to
    what the limited output leaves for it (no wind-up), so recovery from a limit is immediate.

    Parameters
    ----------
    gains : PidGains
        K_p, T_i, T_d, T_f.
    name : str
        The controller's name in reports.
    """

    name = "PID"

    def __init__(self, gains: PidGains, *, name: str = "PID"):
        self.g = gains
        self.name = name
        self.integral = 0.0
        self.deriv = 0.0
        self.x_prev: float | None = None

    def start(self, x_rpm: float, u_mg: float) -> None:
        """Enter closed loop at speed ``x_rpm`` with ``u_mg`` the fuel applied so far.

        Parameters
        ----------
        x_rpm : float
            The measured speed at closed-loop entry, r/min.
        u_mg : float
            The fuel applied so far, mg (bumpless entry).
        """
        self.integral = u_mg  # bumpless: the integrator takes over the fuel applied so far
        self.deriv = 0.0
        self.x_prev = x_rpm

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
        g = self.g
        e, slope = self._shape(float(m.x_ref_rpm[0]) - m.x_rpm)
        h = m.h_s
        if g.td_s > 0.0 and self.x_prev is not None:
            alpha = h / (g.tf_s + h)
            self.deriv += alpha * (-g.kp * g.td_s * slope * (m.x_rpm - self.x_prev) / h - self.deriv)
        self.x_prev = m.x_rpm
        integral = self.integral + g.kp * h / g.ti_s * e
        u = g.kp * e + integral + self.deriv
        # back-calculation: the integrator keeps only what the limited output allows
        if u > m.u_lmt_mg:
            integral -= u - m.u_lmt_mg
        elif u < 0.0:
            integral -= u
        self.integral = integral
        return u

    def _shape(self, e_rpm: float) -> tuple[float, float]:
        """The error the P, I and D actions act on, and its slope d e_shaped / d e there.

        The plain PID's: ``e`` itself, slope 1 (:class:`controllers.pid_window.WindowPidController`
        shapes it; the slope scales the derivative on the measurement, which is ``d e / dt`` with
        the reference held).

        Parameters
        ----------
        e_rpm : float
            The speed error x_r(k+1) - x(k), r/min.

        Returns
        -------
        e_shaped : float
            r/min.
        slope : float
            1.
        """
        return e_rpm, 1.0

    def telemetry(self) -> dict[str, float]:
        """Internal signals worth logging (observer states, active model, ...).

        Returns
        -------
        dict of str to float
            Signal name (with its unit) -> value.
        """
        return {"integral_mg": self.integral}


class ScheduledPidController(PidController):
    """The PID with its gains scheduled on the reference speed (``PID-GS``).

    Each of K_p, T_i, T_d, T_f is interpolated linearly in the reference x_r(k+1) (the setpoint the
    error is taken against, ``x_ref_rpm[0]``) between the gain sets at the design's reference
    speeds ``speeds_rpm``, and held at the end sets outside them. The integrator accumulates
    ``K_p h/T_i e`` in mg, so a change of gains moves no fuel by itself (bumpless scheduling).

    Parameters
    ----------
    speeds_rpm : sequence of float
        The design's reference speeds, ascending.
    gains : tuple of PidGains
        One gain set per reference speed.
    name : str
        The controller's name in reports.

    Raises
    ------
    ValueError
        Not one gain set per reference speed.
    """

    def __init__(self, speeds_rpm, gains: tuple[PidGains, ...], *, name: str = "PID-GS"):
        if len(speeds_rpm) != len(gains) or not gains:
            raise ValueError(f"{len(gains)} gain sets for {len(speeds_rpm)} reference speeds")
        super().__init__(gains[0], name=name)
        self.speeds_rpm = tuple(float(s) for s in speeds_rpm)
        self.schedule = tuple(gains)

    def gains_at(self, ref_rpm: float) -> PidGains:
        """The gains at reference ``ref_rpm``, interpolated between the schedule's speeds.

        Parameters
        ----------
        ref_rpm : float
            The reference speed, r/min.

        Returns
        -------
        PidGains
            K_p, T_i, T_d, T_f interpolated linearly, held at the end sets outside.
        """
        return interpolate_gains(self.speeds_rpm, self.schedule, ref_rpm)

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
        self.g = self.gains_at(float(m.x_ref_rpm[0]))
        return super().step(m)

    def telemetry(self) -> dict[str, float]:
        """Internal signals worth logging (observer states, active model, ...).

        Returns
        -------
        dict of str to float
            Signal name (with its unit) -> value.
        """
        return {"integral_mg": self.integral, "kp": self.g.kp, "ti_s": self.g.ti_s}
