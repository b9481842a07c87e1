"""The predictive law's models and matrices: the identified nonlinear (eq 18) and linear (eq 36) models,
the step time h(k), the prediction matrices S_x, S_u, S_d of eq (44), the unconstrained gain of eq (47)
and the folded gain row a DOLMMPC table holds (:class:`GainTable`). :mod:`controllers.design` holds them
in the design and its file; its names are importable from there too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import DesignParams

@dataclass(frozen=True)
class NonlinearModel:
    """The nonlinear speed model dx/dt = A0 x² + B0 x + g0 u (+ D) of eq (18), one for all speeds.

    x is the engine speed in r/min, u the fuel per injection in mg, rates are in r/min/s. The
    disturbance D is not part of the model: the nonlinear observer (eq 25) estimates it online. The
    controllers step the model by Euler over the control interval h(k), eq (20).

    Parameters
    ----------
    a0 : float
        A0, the quadratic speed coefficient, r/min/s per (r/min)² (i.e. 1/(r/min·s)).
    b0 : float
        B0, the linear speed coefficient, 1/s.
    g0 : float
        g0, the fuel gain, r/min/s per mg.
    """

    a0: float
    b0: float
    g0: float

    def rate(self, x: float, u: float) -> float:
        """The model's speed rate A0 x² + B0 x + g0 u, without the disturbance.

        Parameters
        ----------
        x : float
            The speed, r/min.
        u : float
            The fuel per injection, mg.

        Returns
        -------
        float
            dx/dt, r/min/s.
        """
        return (self.a0 * x + self.b0) * x + self.g0 * u


@dataclass(frozen=True)
class LinearModel:
    """The linear speed model dx/dt = B x + C u (+ D_L) at one reference speed, eq (36).

    DOLMMPC's prediction (39)/(44) and the linear observer (eq 42) use it at the reference speed it
    was identified at (DOLMPC interpolates B and C between the speeds); the disturbance D_L is left
    to the observer.

    Parameters
    ----------
    speed_rpm : float
        The reference speed the model was identified at, r/min.
    b : float
        B, the speed coefficient, 1/s (negative: a stable engine on its load).
    c : float
        C, the fuel gain, r/min/s per mg (positive).
    """

    speed_rpm: float
    b: float
    c: float

    def rate(self, x: float, u: float) -> float:
        """The model's speed rate B x + C u, without the disturbance.

        Parameters
        ----------
        x : float
            The speed, r/min.
        u : float
            The fuel per injection, mg.

        Returns
        -------
        float
            dx/dt, r/min/s.
        """
        return self.b * x + self.c * u


def step_time_s(speed_rpm: float, interval_deg: float = 120.0) -> float:
    """The control step h at constant speed: the time the crank takes to turn ``interval_deg``.

    ``interval_deg`` is ``timing.control_interval_deg`` of design.toml: 120°, one firing of a
    six-cylinder four-stroke engine. With 1 r/min = 6°/s, h = interval_deg / (6 x), i.e.
    h x = 20 r/min·s for 120° (13.3 ms at 1500 r/min, the paper's "about 13 ms"). This is the one
    statement of it: every other use calls this or its inverse :func:`step_speed_rpm`.

    Parameters
    ----------
    speed_rpm : float
        The (mean) speed over the interval, r/min, > 0.
    interval_deg : float
        The crank angle of one control interval, degrees.

    Returns
    -------
    float
        h, s.
    """
    return (interval_deg / 6.0) / speed_rpm


def step_speed_rpm(h_s: float, interval_deg: float = 120.0) -> float:
    """The mean speed over a control interval of ``interval_deg`` that took ``h_s``: the inverse
    of :func:`step_time_s` (x = 20 / h for 120°)."""
    return (interval_deg / 6.0) / h_s


def prediction_matrices(
    b: float, c: float, h: float, p: int, m: int, delay: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The prediction matrices of eq (44) for the incremental linear model (39) at a fixed step h.

    The prediction over the horizon is
    ``X_p = I x(k) + S_x Δx(k) + S_u ΔU + S_d ΔD̂ + s_prev Δu(k−1)``, X_p = [x(k+1) .. x(k+p)]
    and ΔU = [Δu(k) .. Δu(k+m−1)]. With a = B h + 1: S_x[i] = Σ_{j=1..i+1} a^j,
    S_d[i] = h Σ_{j=0..i} a^j and, for ``delay`` = 0 (the paper's eq 44), S_u[i, l] = D_{i−l+1}
    (0 above the diagonal), D_j = Σ_{i=1..j} a^(i−1) C h, and s_prev = 0. For ``delay`` = 1 the
    move Δu(k+l) first shows in x(k+l+2), so S_u is the same matrix moved down one row, and the
    last applied move Δu(k−1) acts through s_prev = [D_1 .. D_p].

    Parameters
    ----------
    b : float
        B of the linear model (36), 1/s.
    c : float
        C of the linear model (36), r/min/s per mg.
    h : float
        The control step h, s (:func:`step_time_s` of the model's speed).
    p : int
        The prediction horizon, steps.
    m : int
        The control horizon, moves (m <= p).
    delay : {0, 1}
        The steps by which the fuel enters late (``mpc.input_delay_steps``).

    Returns
    -------
    s_x : ndarray, shape (p,)
        S_x, dimensionless (multiplies Δx(k), r/min).
    s_u : ndarray, shape (p, m)
        S_u, r/min per mg (multiplies ΔU, mg).
    s_d : ndarray, shape (p,)
        S_d, s (multiplies ΔD̂, r/min/s).
    s_prev : ndarray, shape (p,)
        s_prev, r/min per mg (multiplies Δu(k−1), mg); zeros for ``delay`` = 0.

    Raises
    ------
    ValueError
        ``delay`` is not 0 or 1.
    """
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r}: 0 or 1 steps are supported")
    a = b * h + 1.0
    powers = a ** np.arange(p + 1)  # a^0 .. a^p
    s_x = np.cumsum(powers[1:])
    s_d = h * np.cumsum(powers[:-1])
    d = np.cumsum(powers[:-1]) * c * h  # D_1 .. D_p
    s_u = np.zeros((p, m))
    for col in range(m):
        s_u[col + delay :, col] = d[: p - col - delay]
    s_prev = d.copy() if delay else np.zeros(p)
    return s_x, s_u, s_d, s_prev


def gain_matrix(s_u: np.ndarray, gamma_y: float, gamma_u: float) -> np.ndarray:
    """The unconstrained MPC gain K of eq (47), ΔU = K E_p, for uniform weights.

    K = (S_uᵀ Γ_yᵀ Γ_y S_u + Γ_uᵀ Γ_u)⁻¹ S_uᵀ Γ_yᵀ Γ_y with Γ_y = γ_y I_p and Γ_u = γ_u I_m, the
    minimiser of the cost (45) without constraints (the limiter clips the result afterwards). It is
    found by one m×m solve, not an inverse. E_p (eq 48) is the predicted error over the horizon,
    r/min; ΔU the fuel moves, mg.

    Parameters
    ----------
    s_u : ndarray, shape (p, m)
        S_u of eq (44), r/min per mg (:func:`prediction_matrices`).
    gamma_y : float
        γ_y, the weight of the speed error (``mpc.gamma_y``).
    gamma_u : float
        γ_u, the weight of the fuel increment (``mpc.gamma_u``).

    Returns
    -------
    ndarray, shape (m, p)
        K, mg per r/min; its first row gives the move applied, Δu(k).
    """
    p, m = s_u.shape
    gy2 = gamma_y**2
    hess = gy2 * s_u.T @ s_u + gamma_u**2 * np.eye(m)
    return np.linalg.solve(hess, gy2 * s_u.T)


@dataclass(frozen=True)
class GainTable:
    """One reference speed's DOLMMPC table: the S matrices and the folded first-move row.

    Δu(k) = k·(X_R − I x(k) − S_x Δx(k) − S_d ΔD̂(k) − s_prev Δu(k−1))
          = k·X_R − k_x x − k_dx Δx − k_dd ΔD̂ − k_du Δu(k−1),

    eq (47)–(48) with only the first move kept (receding horizon). Computed offline per reference
    speed (Fig. 6, :func:`gain_table`), so a step is one dot product of length p and a few products.

    Parameters
    ----------
    speed_rpm : float
        The reference speed of the table's model, r/min.
    h_s : float
        The fixed step h at that speed, s (:func:`step_time_s`).
    b : float
        B of the model, 1/s.
    c : float
        C of the model, r/min/s per mg.
    s_x : ndarray, shape (p,)
        S_x of eq (44), dimensionless.
    s_u : ndarray, shape (p, m)
        S_u of eq (44), r/min per mg.
    s_d : ndarray, shape (p,)
        S_d of eq (44), s.
    s_prev : ndarray, shape (p,)
        The effect of the last applied move Δu(k−1), r/min per mg (zeros without input delay).
    k : ndarray, shape (p,)
        The first row of K of eq (47), mg per r/min.
    """

    speed_rpm: float
    h_s: float
    b: float
    c: float
    s_x: np.ndarray
    s_u: np.ndarray
    s_d: np.ndarray
    s_prev: np.ndarray
    k: np.ndarray  # (p,) first row of K

    @property
    def k_x(self) -> float:
        """k·I = Σ k_i, the gain on the measured speed x(k), mg per r/min."""
        return float(self.k.sum())

    @property
    def k_dx(self) -> float:
        """k·S_x, the gain on the speed increment Δx(k), mg per r/min."""
        return float(self.k @ self.s_x)

    @property
    def k_dd(self) -> float:
        """k·S_d, the gain on the observed disturbance increment ΔD̂(k), mg per r/min/s."""
        return float(self.k @ self.s_d)

    @property
    def k_du(self) -> float:
        """k·s_prev, the gain on the last applied move Δu(k−1), mg per mg (0 without input delay)."""
        return float(self.k @ self.s_prev)

    def first_move(self, x_ref: np.ndarray, x: float, dx: float, dd: float, du_prev: float = 0.0) -> float:
        """The fuel move Δu(k) by the folded row: k·X_R − k_x x − k_dx Δx − k_dd ΔD̂ − k_du Δu(k−1).

        Parameters
        ----------
        x_ref : ndarray, shape (p,)
            The reference over the horizon X_R = [x_r(k+1) .. x_r(k+p)], r/min.
        x : float
            The measured speed x(k), r/min.
        dx : float
            The speed increment Δx(k) = x(k) − x(k−1), r/min.
        dd : float
            The disturbance increment the prediction uses, r/min/s (DOLMMPC passes η Δẑ2, the
            observer's increment times ``mpc.feedback_gain``).
        du_prev : float
            The last applied move Δu(k−1) = u_act(k−1) − u_act(k−2), mg (acts only with input delay).

        Returns
        -------
        float
            Δu(k), mg, before the limiter (the controller adds it to u_act(k−1)).
        """
        return float(self.k @ x_ref) - self.k_x * x - self.k_dx * dx - self.k_dd * dd - self.k_du * du_prev


def gain_table(model: LinearModel, params: DesignParams) -> GainTable:
    """The DOLMMPC table of one linear model: eq (44)'s matrices at the model's speed and K's first row.

    The step h is that of one control interval at the model's reference speed (h varies with the
    speed; DOLMMPC fixes it per table, which is the paper's "multi-parameter fixed prediction
    model"). The horizons, the input delay and the weights γ_y, γ_u come from ``params``.

    Parameters
    ----------
    model : LinearModel
        The model (B, C of eq 36) at its reference speed.
    params : DesignParams
        The design parameters (``mpc.*`` and ``timing.control_interval_deg``).

    Returns
    -------
    GainTable
        The table, as :meth:`Design.model_tables` computes it and the design file stores it.
    """
    h = step_time_s(model.speed_rpm, params.control_interval_deg)
    p, m = params.prediction_horizon, params.control_horizon
    s_x, s_u, s_d, s_prev = prediction_matrices(model.b, model.c, h, p, m, params.input_delay_steps)
    k = gain_matrix(s_u, params.gamma_y, params.gamma_u)[0]
    return GainTable(model.speed_rpm, h, model.b, model.c, s_x, s_u, s_d, s_prev, k)
