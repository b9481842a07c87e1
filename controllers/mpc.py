"""The paper's model-predictive speed controllers with disturbance-observer feedback.

* :class:`DONMPC` — incremental nonlinear prediction (eqs 31–33) with the nonlinear DO (25),
  cost (34) and constraints (35), solved every step by SciPy's SLSQP, warm-started.
* :class:`DOLMPC` — incremental linear prediction (43) with B, C scheduled on speed and the
  matrices rebuilt every step from h(k); explicit solution (47) (an m×m solve), then clipped.
* :class:`DOLMMPC` — the same law with S_u, S_x, S_d computed offline per reference speed
  (Fig. 6), tables switched at the midpoints, folded into one gain row each; with the predictive
  options of the design file's ``[mpc_options]`` (:mod:`controllers.predictive`,
  :mod:`controllers.kalman`) when a switch is on, the folded row as before when all are off.

All three share :class:`_ObserverMPC`: per step, advance the observer with the fuel actually
applied and the measured step, correct it with the measured speed, then compute the move.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .base import Controller, Measurement
from .design import Design, gain_matrix, prediction_matrices
from .kalman import KalmanObserver, kalman_gain
from .observer import DisturbanceObserver
from .predictive import HarmonicPredictor, MpcOptions, WeightBlend, box_qp, difference_matrix, option_table


class _ObserverMPC(Controller):
    def __init__(self, design: Design, observer: DisturbanceObserver):
        self.design = design
        self.p = design.params.prediction_horizon
        self.m = design.params.control_horizon
        self.delay = design.params.input_delay_steps
        self.eta = design.params.feedback_gain
        self.observer = observer
        self.x_prev = 0.0
        self.u_hist = [0.0, 0.0]  # applied fuel u_act(k-2), u_act(k-3) as seen at step k
        self.last_du = 0.0

    def start(self, x_rpm: float, u_mg: float) -> None:
        self.observer.start(x_rpm)
        self.x_prev = x_rpm
        self.u_hist = [u_mg, u_mg]
        self._first = True

    def model_input(self, u_prev: float) -> float:
        """The fuel that drives the model over the step just finished: u(k-1-delay)."""
        return u_prev if self.delay == 0 else self.u_hist[0]

    def step(self, m: Measurement) -> float:
        obs = self.observer
        if not self._first:
            obs.predict(self.x_prev, self.model_input(m.u_prev_mg), m.h_s)
        self._first = False
        _, dd = obs.correct(m.x_rpm)
        dx = m.x_rpm - self.x_prev
        du_prev = m.u_prev_mg - self.u_hist[0]
        du = self._move(m, dx, self.eta * dd, du_prev)
        self.x_prev = m.x_rpm
        self.u_hist = [m.u_prev_mg, self.u_hist[0]]
        self.last_du = du
        return m.u_prev_mg + du

    def _move(self, m: Measurement, dx: float, dd: float, du_prev: float) -> float:
        raise NotImplementedError

    def telemetry(self) -> dict[str, float]:
        return {"z1_rpm": self.observer.z1, "z2_rpm_s": self.observer.z2, "du_mg": self.last_du}


class DOLMMPC(_ObserverMPC):
    """Linear multi-model MPC with the linear DO: offline tables, switched at midpoints.

    Parameters
    ----------
    design : Design
        The identified design (models, weights, observer gains, horizons).
    """

    name = "DOLMMPC"

    def __init__(self, design: Design):
        self.tables = design.gain_tables()
        self.active = 0
        lin = design.linear
        self.options = MpcOptions.of(design.params)
        if self.options.kalman:  # option (d): the observer's gain from the identified noise
            gains = [kalman_gain(t.h_s, self.options.kalman_q_d, self.options.kalman_r_x) for t in self.tables]
            observer = KalmanObserver(gains, self._rate, lambda: self.active)
        else:
            observer = DisturbanceObserver(design.params.observer_linear, self._rate)
        super().__init__(design, observer)
        self._lin = lin
        # options (a)-(c): their per-table matrices, the disturbance predictor, the weight blend
        self._ext = None
        if self.options.any_move_option:
            self._ext = tuple(option_table(t, design.params, self.options) for t in self.tables)
            self._predictor = HarmonicPredictor(self.options, [t.h_s for t in self.tables])
            self._blend = WeightBlend(self.options)
            self._share = 0.0

    def _rate(self, x: float, u: float) -> float:
        return self._lin[self.active].rate(x, u)

    def start(self, x_rpm: float, u_mg: float) -> None:
        """Enter closed loop at speed ``x_rpm`` with ``u_mg`` the fuel applied so far.

        Parameters
        ----------
        x_rpm : float
            The measured speed at closed-loop entry, r/min.
        u_mg : float
            The fuel applied so far, mg (bumpless entry).
        """
        self.active = self.design.model_index(x_rpm)
        if self._ext is not None:
            self._predictor.reset()
            self._blend.reset()
        super().start(x_rpm, u_mg)

    def step(self, m: Measurement) -> float:
        """The fuel command u(k): the observer's step (and option a's estimator), then the move.

        Parameters
        ----------
        m : Measurement
            The inputs at control step k.

        Returns
        -------
        float
            The fuel command before the limiter, mg.
        """
        if self._ext is not None and not self._first:
            # (a): the one-step disturbance over the step just finished, the model of the active table
            d = (m.x_rpm - self.x_prev) / m.h_s - self._rate(self.x_prev, self.model_input(m.u_prev_mg))
            self._predictor.update(d, m.h_s, self.active)
            if m.x_ref_rpm[-1] != m.x_ref_rpm[0]:
                self._predictor.hold()
        return super().step(m)

    def _move(self, m: Measurement, dx: float, dd: float, du_prev: float) -> float:
        idx = self.design.model_index(m.x_rpm)
        if idx != self.active:
            # bumpless switch: the observer's total rate estimate is kept across the models
            old, new = self._lin[self.active], self._lin[idx]
            u = self.model_input(m.u_prev_mg)
            self.observer.rebase(old.rate(m.x_rpm, u) - new.rate(m.x_rpm, u))
            self.active = idx
        if self._ext is None:
            return self.tables[idx].first_move(m.x_ref_rpm, m.x_rpm, dx, dd, du_prev)
        return self._option_move(self.tables[idx], self._ext[idx], m, dx, dd, du_prev)

    def _option_move(self, t, ext, m: Measurement, dx: float, dd: float, du_prev: float) -> float:
        """The first move with options (a)-(c): the predicted error E_p with the disturbance's predicted
        increments, then the blended row's move or the box QP's (module :mod:`controllers.predictive`)."""
        opt = self.options
        e_p = m.x_ref_rpm - m.x_rpm - t.s_x * dx - t.s_d * dd - t.s_prev * du_prev
        if opt.oscillator or opt.ramp:
            e_p = e_p - ext.t_d @ self._predictor.increments(self.p, self.active)
        w = self._blend.share(m.x_ref_rpm, m.x_rpm, m.h_s) if opt.scheduled else None
        if w is not None and opt.oscillator and self._predictor.period_valid:
            w = max(w, opt.wave_share)  # a sea is no steady running: the prediction needs the row's authority
        self._share = 0.0 if w is None else w
        if not opt.constrained:
            k = t.k if w is None else (1.0 - w) * ext.k_steady + w * ext.k_transient
            return float(k @ e_p)
        gu2 = self.design.params.gamma_u**2 if w is None else (
            (1.0 - w) * opt.gamma_u_steady**2 + w * opt.gamma_u_transient**2)
        # in the cumulative moves v = L dU the fuel bounds 0 <= u(k-1) + v <= u_lmt are a box
        dmat = difference_matrix(self.m)
        hess = dmat.T @ (ext.hess_y + gu2 * np.eye(self.m)) @ dmat
        grad = dmat.T @ (ext.g_y @ e_p)
        u0 = m.u_prev_mg
        lo, hi = np.full(self.m, -u0), np.full(self.m, max(m.u_lmt_mg - u0, -u0))
        return float(box_qp(hess, grad, lo, hi)[0])

    def telemetry(self) -> dict[str, float]:
        """Internal signals worth logging (observer states, active model, ...).

        Returns
        -------
        dict of str to float
            Signal name (with its unit) -> value.
        """
        out = {**super().telemetry(), "model": float(self.active)}
        if self._ext is not None:
            out["transient_share"] = self._share
            out["wave_period_s"] = self._predictor.period_s if self._predictor.period_valid else float("nan")
        return out


class DOLMPC(_ObserverMPC):
    """Linear MPC with the linear DO, matrices rebuilt every step from h(k) and the scheduled B, C.

    Parameters
    ----------
    design : Design
        The identified design (models, weights, observer gains, horizons).
    """

    name = "DOLMPC"

    def __init__(self, design: Design):
        self._bc = design.interpolated_linear(design.params.speeds_rpm[0])
        super().__init__(design, DisturbanceObserver(design.params.observer_linear, self._rate))

    def _rate(self, x: float, u: float) -> float:
        b, c = self._bc
        return b * x + c * u

    def start(self, x_rpm: float, u_mg: float) -> None:
        """Enter closed loop at speed ``x_rpm`` with ``u_mg`` the fuel applied so far.

        Parameters
        ----------
        x_rpm : float
            The measured speed at closed-loop entry, r/min.
        u_mg : float
            The fuel applied so far, mg (bumpless entry).
        """
        self._bc = self.design.interpolated_linear(x_rpm)
        super().start(x_rpm, u_mg)

    def _move(self, m: Measurement, dx: float, dd: float, du_prev: float) -> float:
        b_new, c_new = self.design.interpolated_linear(m.x_rpm)
        b_old, c_old = self._bc
        self.observer.rebase((b_old - b_new) * m.x_rpm + (c_old - c_new) * self.model_input(m.u_prev_mg))
        self._bc = (b_new, c_new)
        prm = self.design.params
        s_x, s_u, s_d, s_prev = prediction_matrices(b_new, c_new, m.h_s, self.p, self.m, self.delay)
        k = gain_matrix(s_u, prm.gamma_y, prm.gamma_u)[0]
        e_p = m.x_ref_rpm - m.x_rpm - s_x * dx - s_d * dd - s_prev * du_prev
        return float(k @ e_p)


class DONMPC(_ObserverMPC):
    """Nonlinear MPC with the nonlinear DO; SLSQP on (34) subject to (35), warm-started.

    Parameters
    ----------
    design : Design
        The identified design (models, weights, observer gains, horizons).
    """

    name = "DONMPC"

    def __init__(self, design: Design):
        self.model = design.nonlinear
        super().__init__(design, DisturbanceObserver(design.params.observer_nonlinear, self.model.rate))
        self._warm = np.zeros(self.m)
        self.solver_iterations = 0

    def start(self, x_rpm: float, u_mg: float) -> None:
        """Enter closed loop at speed ``x_rpm`` with ``u_mg`` the fuel applied so far.

        Parameters
        ----------
        x_rpm : float
            The measured speed at closed-loop entry, r/min.
        u_mg : float
            The fuel applied so far, mg (bumpless entry).
        """
        super().start(x_rpm, u_mg)
        self._warm = np.zeros(self.m)

    def predict(self, x: float, x_prev: float, h: float, dd: float, du: np.ndarray, du_prev: float = 0.0) -> np.ndarray:
        """Predicted x(k+1..k+p) of eq (33) for the moves ``du``.

        With the input delay the first step is driven by the last applied move ``du_prev``.

        Parameters
        ----------
        x, x_prev : float
            The speeds x(k) and x(k-1), r/min.
        h : float
            The step h(k), s.
        dd : float
            The disturbance increment (eta times the observer's), r/min/s.
        du : ndarray
            The moves (m,), mg, held after m.
        du_prev : float
            The last applied move, mg.

        Returns
        -------
        ndarray
            The predicted speeds (p,), r/min.
        """
        nl = self.model
        a0h, bh1, gh = nl.a0 * h, nl.b0 * h + 1.0, nl.g0 * h
        out = np.empty(self.p)
        xc, xp = x, x_prev
        dx = x - x_prev
        d, m = self.delay, self.m
        for j in range(self.p):
            jj = j - d
            inc = du_prev if jj < 0 else (du[jj] if jj < m else 0.0)
            dxn = a0h * (xc * xc - xp * xp) + bh1 * dx + gh * inc
            if j == 0:
                dxn += h * dd
            xp, xc, dx = xc, xc + dxn, dxn
            out[j] = xc
        return out

    def _move(self, m: Measurement, dx: float, dd: float, du_prev: float) -> float:
        prm = self.design.params
        gy2, gu2 = prm.gamma_y**2, prm.gamma_u**2
        x, x_prev, h = m.x_rpm, self.x_prev, m.h_s
        ref = m.x_ref_rpm
        u0 = m.u_prev_mg

        def cost(du: np.ndarray) -> float:
            err = self.predict(x, x_prev, h, dd, du, du_prev) - ref
            return float(gy2 * err @ err + gu2 * du @ du)
        lower_tri = np.tril(np.ones((self.m, self.m)))
        cons = [  # (35): 0 <= u_act(k-1) + S_lmt ΔU <= u_lmt
            {"type": "ineq", "fun": lambda du: u0 + lower_tri @ du, "jac": lambda du: lower_tri},
            {"type": "ineq", "fun": lambda du: m.u_lmt_mg - u0 - lower_tri @ du, "jac": lambda du: -lower_tri},
        ]
        warm = np.concatenate((self._warm[1:], [0.0]))
        res = minimize(cost, warm, method="SLSQP", constraints=cons, options={"maxiter": 50, "ftol": 1e-9})
        self.solver_iterations = int(res.nit)
        self._warm = res.x
        # (35) for the move applied, exactly: SLSQP meets its constraints only to its tolerance (a few
        # 1e-6 mg past u_lmt seen), and the controller's answer lies within the limits it was given
        return float(min(max(res.x[0], -u0), m.u_lmt_mg - u0))
