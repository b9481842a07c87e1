"""DOLMMPC's predictive options (design file ``[mpc_options]``): what a predictive law has and a PID has not.

* (a) :class:`HarmonicPredictor` — the disturbance predicted over the horizon: a small Kalman
  estimator of the one-step disturbance (the measured speed rate minus the linear model's) as a mean,
  optionally a slope (a ramp), and an oscillation at a frequency estimated online from the oscillation
  estimate's zero crossings; its free response gives the disturbance increments ΔD(k+1 .. k+p−1),
  which enter the prediction through the Toeplitz matrix of S_d (:func:`disturbance_toeplitz`).
* (b) :func:`box_qp` — the m moves with their fuel held within [0, u_lmt] inside the optimisation:
  in the cumulative moves v = [u(k) − u(k−1) .. u(k+m−1) − u(k−1)] the constraints are a box, and the
  3^m active sets (each variable free, at its lower or at its upper bound) are enumerated; the feasible
  candidate of least cost is the exact optimum (the Hessian is positive definite).
* (c) :class:`WeightBlend` — γ_u blended between a transient and a steady value by the (peak-held)
  speed error, so that steady running does not turn tooth noise into fuel. While (a) predicts a wave
  the share is at least ``wave_share`` (a sea is no steady running, and the prediction acts through
  the row: at γ_u steady it is damped away).
* (d) the observer gain from identified noise: :mod:`controllers.kalman`.

With every switch 0 DOLMMPC runs the folded gain row as before, bit for bit (it does not enter
this module's code at all).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_discrete_are


@dataclass(frozen=True)
class MpcOptions:
    """The ``[mpc_options]`` of a design (:mod:`controllers.config`), read into one object.

    Parameters
    ----------
    oscillator, ramp, constrained, scheduled, kalman : bool
        The switches (a) oscillator, (a) ramp, (b), (c), (d).
    wave_period_min_s, wave_period_max_s : float
        The wave periods the frequency estimate accepts, s.
    q_ratio : float
        The harmonic estimator's process / measurement noise variance ratio.
    gamma_u_transient, gamma_u_steady : float
        γ_u at a large and at zero speed error.
    blend_error_rpm : float
        The held speed error at which the transient weight is in full, r/min.
    blend_hold_s : float
        The decay time of the held error, s.
    wave_share : float
        With (a) and (c): the least transient share while a wave is predicted.
    kalman_q_d : float
        The disturbance increment's variance per firing, (r/min/s)².
    kalman_r_x : float
        The speed measurement noise variance, (r/min)².
    """

    oscillator: bool
    ramp: bool
    constrained: bool
    scheduled: bool
    kalman: bool
    wave_period_min_s: float
    wave_period_max_s: float
    q_ratio: float
    gamma_u_transient: float
    gamma_u_steady: float
    blend_error_rpm: float
    blend_hold_s: float
    wave_share: float
    kalman_q_d: float
    kalman_r_x: float

    @classmethod
    def of(cls, params) -> "MpcOptions":
        """The options of ``params``.

        Parameters
        ----------
        params : controllers.config.DesignParams
            The design parameters (their ``[mpc_options]``).

        Returns
        -------
        MpcOptions
        """
        p = params
        return cls(bool(p.disturbance_oscillator), bool(p.disturbance_ramp), bool(p.constrained_moves),
                   bool(p.scheduled_weights), bool(p.kalman_observer), p.wave_period_min_s, p.wave_period_max_s,
                   p.oscillator_q_ratio, p.gamma_u_transient, p.gamma_u_steady, p.blend_error_rpm, p.blend_hold_s,
                   p.wave_share, p.kalman_q_d, p.kalman_r_x)

    @property
    def any_move_option(self) -> bool:
        """Whether an option changes the move computation (a, b or c; d changes only the observer)."""
        return self.oscillator or self.ramp or self.constrained or self.scheduled


# --------------------------------------------------------------------- (a) the disturbance --
def disturbance_toeplitz(s_d: np.ndarray) -> np.ndarray:
    """The matrix T_d that maps disturbance increments over the horizon to the predicted speeds.

    With ΔD(k+j) entering the speed rate from step k+j on, x(k+i+1) gains Σ_{j<=i} S_d[i−j] ΔD(k+j):
    T_d[i, j] = S_d[i − j] for i >= j, else 0. Its first column is S_d itself (the constant
    disturbance of eq 44).

    Parameters
    ----------
    s_d : ndarray, shape (p,)
        S_d of eq (44), s.

    Returns
    -------
    ndarray, shape (p, p)
        T_d, s (multiplies increments in r/min/s, gives r/min).
    """
    p = s_d.size
    t = np.zeros((p, p))
    for j in range(p):
        t[j:, j] = s_d[: p - j]
    return t


PERIOD_BINS = 16  # the wave periods the estimator designs for: log-spaced over [min, max]


def period_grid_s(options: MpcOptions) -> np.ndarray:
    """The :data:`PERIOD_BINS` wave periods, log-spaced from ``wave_period_min_s`` to ``wave_period_max_s``, s."""
    return np.geomspace(options.wave_period_min_s, options.wave_period_max_s, PERIOD_BINS)


def period_bin(options: MpcOptions, period_s: float) -> int:
    """The grid's period nearest to ``period_s`` (in log), as its index 0 .. PERIOD_BINS − 1."""
    lo, hi = math.log(options.wave_period_min_s), math.log(options.wave_period_max_s)
    pos = (math.log(period_s) - lo) / (hi - lo) * (PERIOD_BINS - 1)
    return int(min(max(math.floor(pos + 0.5), 0), PERIOD_BINS - 1))


@dataclass(frozen=True)
class HarmonicDesign:
    """The harmonic estimator at one table's step h and one grid period: its transition and gain.

    Parameters
    ----------
    cos_theta, sin_theta : float
        The oscillation's turn per step, θ = 2π h / T.
    gain : ndarray, shape (n,)
        The steady-state Kalman gain on [mean, (slope,) c, s].
    """

    cos_theta: float
    sin_theta: float
    gain: np.ndarray


@lru_cache(maxsize=1024)
def harmonic_design(h_s: float, period_s: float, q_ratio: float, ramp: bool) -> HarmonicDesign:
    """The estimator's design at step ``h_s`` and period ``period_s`` (see :class:`HarmonicPredictor`;
    cached: a Riccati equation per table and period, the same for every controller of a design; the
    gain is read, never written)."""
    theta = 2.0 * math.pi * h_s / period_s
    n = 4 if ramp else 3
    f = np.eye(n)
    if ramp:
        f[0, 1] = h_s
    c, s = math.cos(theta), math.sin(theta)
    f[-2:, -2:] = [[c, -s], [s, c]]
    hm = np.zeros((1, n))
    hm[0, 0] = hm[0, -2] = 1.0
    q = q_ratio * np.eye(n)
    if ramp:
        q[1, 1] *= h_s * h_s  # the slope's process noise per step in its own units
    pm = solve_discrete_are(f.T, hm.T, q, np.eye(1))
    gain = (pm @ hm.T / (hm @ pm @ hm.T + 1.0)[0, 0])[:, 0]
    gain.setflags(write=False)  # shared by the cache
    return HarmonicDesign(c, s, gain)


class HarmonicPredictor:
    """The one-step disturbance as mean (+ slope) + an oscillation at the estimated wave frequency.

    State ξ = [mean, (slope,) c, s]: the mean (r/min/s), its slope (r/min/s per s, with ``ramp``), and
    the oscillation's in-phase and quadrature parts, which turn by θ = 2π h / T per step (h the active
    table's step, T the period). A steady-state Kalman gain (:func:`harmonic_design`: measurement
    variance 1, process variance ``q_ratio`` on each state, :func:`scipy.linalg.solve_discrete_are`)
    corrects it with the one-step disturbance d(k); the designs are made per table and per period of a
    fixed grid (:func:`period_grid_s`), so the firmware holds them as a table. The period is read from
    the intervals between upward zero crossings of c (hysteresis: a quarter of c's mean magnitude):
    a wave is two intervals in a row within a quarter of each other and within
    [``wave_period_min_s``, ``wave_period_max_s``] (a load step or a telegraph move makes one crossing
    pair, not a train), the period their mean, then the running mean with each new interval, rounded to
    the grid (:func:`period_bin`). Without a wave the oscillation is estimated (at the grid's middle
    period) but not predicted. :meth:`hold` forgets the wave (the law calls it while the reference moves).

    Parameters
    ----------
    options : MpcOptions
        Which parts (``oscillator``, ``ramp``) and the period range and ``q_ratio``.
    table_h_s : sequence of float
        The step h of each DOLMMPC table, s.
    """

    def __init__(self, options: MpcOptions, table_h_s):
        self.opt = options
        self.n_mean = 2 if options.ramp else 1
        self.grid_s = period_grid_s(options)
        self.designs = [[harmonic_design(h, float(t), options.q_ratio, options.ramp) for t in self.grid_s]
                        for h in table_h_s]
        self.table_h_s = tuple(table_h_s)
        self.reset()

    def reset(self) -> None:
        """Forget the estimate (closed-loop entry)."""
        self.xi = np.zeros(self.n_mean + 2)
        self.started = False
        self.t_s = 0.0
        self.mag = 0.0
        self.period_s = float(self.grid_s[PERIOD_BINS // 2])
        self.bin = PERIOD_BINS // 2
        self.hold()

    def hold(self) -> None:
        """Forget the wave's period and crossings.

        The law calls it while the reference moves: a telegraph move's disturbance is the propeller's
        new load, and moves at regular intervals are no sea.
        """
        self.period_valid = False
        self.last_up_s: float | None = None
        self.last_interval_s: float | None = None
        self.armed = False

    def update(self, d_rpm_s: float, h_s: float, table: int) -> None:
        """Take the one-step disturbance d(k) measured over the step just finished.

        Parameters
        ----------
        d_rpm_s : float
            (x(k) − x(k−1)) / h − the model's rate, r/min/s.
        h_s : float
            The measured step, s (the crossing intervals' clock).
        table : int
            The active table (whose step and designs apply).
        """
        if not self.started:
            self.xi[0] = d_rpm_s
            self.started = True
            return
        des = self.designs[table][self.bin]
        xi = self.xi
        if self.opt.ramp:
            xi[0] += self.table_h_s[table] * xi[1]
        c, s = xi[-2], xi[-1]
        xi[-2], xi[-1] = des.cos_theta * c - des.sin_theta * s, des.sin_theta * c + des.cos_theta * s
        self.xi = xi + des.gain * (d_rpm_s - xi[0] - xi[-2])
        self.t_s += h_s
        if self.opt.oscillator:
            self._track_period()

    def _track_period(self) -> None:
        c = self.xi[-2]
        self.mag += 0.01 * (abs(c) - self.mag)
        thr = 0.25 * self.mag
        if c < -thr:
            self.armed = True
        elif c > thr and self.armed:
            self.armed = False
            if self.last_up_s is not None:
                interval = self.t_s - self.last_up_s
                if self.opt.wave_period_min_s <= interval <= self.opt.wave_period_max_s:
                    prev = self.last_interval_s
                    self.last_interval_s = interval
                    if prev is not None and abs(interval - prev) <= 0.25 * prev:
                        self.period_s = 0.5 * ((prev if not self.period_valid else self.period_s) + interval)
                        self.period_valid = True
                        self.bin = period_bin(self.opt, self.period_s)
                    else:
                        self.period_valid = False
                else:
                    self.last_interval_s = None
                    self.period_valid = False
            self.last_up_s = self.t_s

    def increments(self, p: int, table: int) -> np.ndarray:
        """The predicted disturbance increments [0, ΔD(k+1) .. ΔD(k+p−1)], r/min/s.

        The first is 0: the increment at k is the observer's (the law's ΔD̂ term). The ramp adds the
        slope times h to each later one; a wave adds the oscillation's free response's differences.

        Parameters
        ----------
        p : int
            The prediction horizon.
        table : int
            The active table.

        Returns
        -------
        ndarray, shape (p,)
        """
        out = np.zeros(p)
        if not self.started:
            return out
        if self.opt.ramp:
            out[1:] += self.xi[1] * self.table_h_s[table]
        if self.opt.oscillator and self.period_valid:
            des = self.designs[table][self.bin]
            theta = math.atan2(des.sin_theta, des.cos_theta)
            c, s = self.xi[-2], self.xi[-1]
            j = np.arange(p)
            r = c * np.cos(j * theta) - s * np.sin(j * theta)
            out[1:] += np.diff(r)
        return out


# ------------------------------------------------------------------ (b) the constrained QP --
def box_qp(hess: np.ndarray, grad: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The exact minimiser of ½ vᵀ H v − gᵀ v subject to lo <= v <= hi, by active-set enumeration.

    Every assignment of each variable to free, lower bound or upper bound (3^n of them) is tried:
    the free variables solve their reduced system, a candidate counts if they lie within their
    bounds, and the candidate of least cost is returned. The optimum's own active set is one of the
    assignments and gives a feasible candidate, and no feasible point costs less than the optimum,
    so the result is exact (H positive definite: unique). n is at most 4 here (81 sets).

    Parameters
    ----------
    hess : ndarray, shape (n, n)
        H, symmetric positive definite.
    grad : ndarray, shape (n,)
        g.
    lo, hi : ndarray, shape (n,)
        The bounds, lo <= hi.

    Returns
    -------
    ndarray, shape (n,)
        v*.
    """
    n = grad.size
    best, best_cost = None, math.inf
    for sets in itertools.product((0, 1, 2), repeat=n):
        v = np.where(np.array(sets) == 1, lo, hi).astype(float)
        free = np.array([s == 0 for s in sets])
        if free.any():
            fixed = ~free
            rhs = grad[free] - hess[np.ix_(free, fixed)] @ v[fixed]
            v[free] = np.linalg.solve(hess[np.ix_(free, free)], rhs)
            if np.any(v[free] < lo[free] - 1e-12) or np.any(v[free] > hi[free] + 1e-12):
                continue
        cost = 0.5 * v @ hess @ v - grad @ v
        if cost < best_cost:
            best, best_cost = v, cost
    return np.minimum(np.maximum(best, lo), hi)


def difference_matrix(m: int) -> np.ndarray:
    """D with ΔU = D v for the cumulative moves v = L ΔU (L lower triangular of ones).

    Parameters
    ----------
    m : int
        The control horizon.

    Returns
    -------
    ndarray, shape (m, m)
        D: ones on the diagonal, −1 below it.
    """
    return np.eye(m) - np.eye(m, k=-1)


# ------------------------------------------------------------------- (c) scheduled weights --
class WeightBlend:
    """The transient share w in [0, 1] of γ_u (option c).

    w = min(1, s / blend_error_rpm), s the speed error
    held at its peak and released linearly by ``blend_error_rpm`` per ``blend_hold_s`` (fast attack,
    slow release, so a recovery stays transient; linear, so the firmware needs no exponential). The error is the larger of |x_r(k+1) − x| and |x_r(k+p) − x| (the
    reference preview makes a telegraph move transient before the speed lags).

    Parameters
    ----------
    options : MpcOptions
        ``blend_error_rpm`` and ``blend_hold_s``.
    """

    def __init__(self, options: MpcOptions):
        self.opt = options
        self.held_rpm = 0.0

    def reset(self) -> None:
        """Start at steady running."""
        self.held_rpm = 0.0

    def share(self, x_ref_rpm: np.ndarray, x_rpm: float, h_s: float) -> float:
        """The transient share of this step.

        Parameters
        ----------
        x_ref_rpm : ndarray, shape (p,)
            The reference over the horizon, r/min.
        x_rpm : float
            The measured speed, r/min.
        h_s : float
            The step, s.

        Returns
        -------
        float
            w in [0, 1].
        """
        e = max(abs(float(x_ref_rpm[0]) - x_rpm), abs(float(x_ref_rpm[-1]) - x_rpm))
        hold = self.opt.blend_hold_s
        release = self.opt.blend_error_rpm * h_s / hold if hold > 0.0 else math.inf
        self.held_rpm = max(e, self.held_rpm - release, 0.0)
        return min(1.0, self.held_rpm / self.opt.blend_error_rpm)


@dataclass(frozen=True)
class OptionTable:
    """What the options need per reference speed beside the folded row: the matrices of the QP and the
    two rows of the scheduled weights.

    Parameters
    ----------
    t_d : ndarray, shape (p, p)
        :func:`disturbance_toeplitz` of S_d.
    k_transient, k_steady : ndarray, shape (p,)
        The first row of K (eq 47) at γ_u transient and steady.
    hess_y : ndarray, shape (m, m)
        γ_y² S_uᵀ S_u (the QP's Hessian without the move weight).
    g_y : ndarray, shape (m, p)
        γ_y² S_uᵀ (the QP's gradient is g_y E_p).
    """

    t_d: np.ndarray
    k_transient: np.ndarray
    k_steady: np.ndarray
    hess_y: np.ndarray
    g_y: np.ndarray


def option_table(table, params, options: MpcOptions) -> OptionTable:
    """The :class:`OptionTable` of one DOLMMPC gain table.

    Parameters
    ----------
    table : controllers.models.GainTable
        The table (its S_u, S_d).
    params : controllers.config.DesignParams
        The design parameters (γ_y).
    options : MpcOptions
        The two γ_u of the scheduled weights.

    Returns
    -------
    OptionTable
    """
    from .models import gain_matrix

    gy2 = params.gamma_y**2
    return OptionTable(disturbance_toeplitz(table.s_d),
                       gain_matrix(table.s_u, params.gamma_y, options.gamma_u_transient)[0],
                       gain_matrix(table.s_u, params.gamma_y, options.gamma_u_steady)[0],
                       gy2 * table.s_u.T @ table.s_u, gy2 * table.s_u.T)
