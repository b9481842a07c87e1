"""The controller design: identified models, the DOLMMPC gain tables and the design file.

The design file (JSON) holds everything the controllers and the later code generator need:
the design parameters, the nonlinear model (A0, B0, g0), the linear model (B, C) at each
reference speed with its fit quality, the PID gains, and for each reference speed the
prediction matrices S_x, S_u, S_d of eq (44) and the folded gain row of eq (47).

Optional (written by ``dieselgov tune``, absent from an identified file): ``pid_tuned``, one PID
gain set tuned over closed loops; ``pid_schedule``, one gain set per reference speed (the
gain-scheduled PID); ``pid_tuning``, how they were tuned. A file without them reads as before and
writes byte for byte as before.

The gain tables in the file are the contract: a design read from a file hands out the file's
tables (codegen quantises those numbers), and the reader refuses a file whose tables no longer
match the ones computed from its models and parameters (to ``TABLE_RTOL``). Every value of the
file is checked on reading (:func:`controllers.design_file.check_document`), and an error names its JSON path
(``linear[1].B``), what is wrong and the allowed range.
"""

from __future__ import annotations

import bisect
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import DesignError, DesignParams
from .identify import Fit

FORMAT = "dieselgov-design/1"

# A gain table in the file must equal the one computed from its model and the design parameters
# to within TABLE_RTOL of the largest magnitude in each array (or of the scalar). That is six
# orders of magnitude above what another LAPACK's rounding gives, and half an LSB of Q30 (the
# finest format a gain gets) for gains below 1: an accepted table moves a quantised entry by at
# most one LSB, and any edit meant to change the governor is refused.
TABLE_RTOL = 1e-9

# the keys of a design file, of one gain table and of one fit, in the order they are checked
DOCUMENT_KEYS = ("format", "params", "nonlinear", "linear", "pid", "switch_points_rpm", "gain_tables", "fits",
                 "engine")
TABLE_KEYS = ("speed_rpm", "h_s", "B", "C", "S_x", "S_u", "S_d", "s_prev", "k", "k_x", "k_dx", "k_dd", "k_du")
# the optional keys (``dieselgov tune``), in the order they are checked
OPTIONAL_KEYS = ("pid_tuned", "pid_schedule", "pid_tuning")
PID_KEYS = ("kp", "ti_s", "td_s", "tf_s")
TUNING_KEYS = ("fuel_weight", "seed", "scenarios", "objective_simc", "objective_tuned", "objective_schedule")
FIT_KEYS = ("names", "values", "std_errors", "r_squared", "rms_residual", "samples", "condition")
ENGINE_INT_KEYS = ("cylinders", "teeth", "missing_teeth")

# Engine facts the firmware needs beside the control design, copied from the engine
# parameters by the identification step (codegen does not read engine.toml itself).
ENGINE_KEYS = (
    "rated_speed_rpm", "cylinders", "firing_order", "fuel_max_mg", "injector_flow_mg_per_ms",
    "injector_dead_time_us", "pulse_max_us", "soi_nominal_deg", "teeth", "missing_teeth",
    "first_tooth_deg", "cam_edge_deg", "rated_fuel_mg",
)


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


@dataclass(frozen=True)
class PidGains:
    """One PID gain set, as :class:`controllers.pid.PidController` runs it.

    ``u = K_p e + (K_p h / T_i) Σ e + D`` on the speed error e = x_r − x, the derivative
    ``−K_p T_d dx/dt`` acting on the measured speed through a first-order filter of time constant
    T_f. The SIMC PI (:func:`controllers.pid.simc_gains`) has T_d = 0.

    Parameters
    ----------
    kp : float
        K_p, the proportional gain, mg per r/min.
    ti_s : float
        T_i, the integral time, s.
    td_s : float
        T_d, the derivative time, s (0: no derivative action).
    tf_s : float
        T_f, the derivative filter's time constant, s.
    """

    kp: float  # mg per r/min
    ti_s: float
    td_s: float
    tf_s: float


@dataclass(frozen=True)
class PidTuning:
    """How ``pid_tuned`` and ``pid_schedule`` were found (``hil/tuning/tune.py``).

    The tuner minimises J = Σ_scenarios (IAE + w · fuel activity) over closed loops, IAE in r/min s
    and the fuel activity the mean |u(k) − u(k−1)| in mg per firing.

    Parameters
    ----------
    fuel_weight : float
        w, the weight of the fuel activity, r/min s per (mg/firing).
    seed : int
        The plant's seed for every evaluation.
    scenarios : tuple of str
        The names of the tuning set's scenarios.
    objective_simc : float
        J of the SIMC gains (the design's ``pid``), r/min s.
    objective_tuned : float
        J of the single tuned set (``pid_tuned``), r/min s.
    objective_schedule : float
        J of the gain schedule (``pid_schedule``) on the whole tuning set, r/min s.
    """

    fuel_weight: float
    seed: int
    scenarios: tuple[str, ...]
    objective_simc: float
    objective_tuned: float
    objective_schedule: float


@dataclass(frozen=True)
class Design:
    """An identified controller design, optionally with tuned PID gains (``dieselgov tune``).

    Made by :func:`controllers.identification.identify`, read by
    :func:`controllers.design_file.design_from_json` and written by :meth:`to_json`.

    Parameters
    ----------
    params : DesignParams
        The design parameters (``design.toml``).
    nonlinear : NonlinearModel
        The nonlinear model (A0, B0, g0) of eq (18), for DONMPC and its observer.
    linear : tuple of LinearModel
        One linear model (B, C) of eq (36) per reference speed, in the order of
        ``params.speeds_rpm``.
    pid : PidGains
        The SIMC PI gains from the middle reference speed's model (the PID baseline).
    fits : dict of str to Fit
        The identification fits: ``"linear_<speed>"`` (e.g. ``"linear_1200"``) per reference speed
        and ``"nonlinear"``.
    engine : dict
        The engine facts the ECU needs beside the control design (the keys :data:`ENGINE_KEYS`).
    pid_tuned : PidGains, optional
        One gain set tuned over closed loops (PID-T).
    pid_schedule : tuple of PidGains, optional
        One gain set per reference speed (PID-GS), in the order of ``params.speeds_rpm``.
    pid_tuning : PidTuning, optional
        How ``pid_tuned`` and ``pid_schedule`` were tuned.

    Raises
    ------
    DesignError
        The linear models' speeds are not ``params.speeds_rpm``, ``pid_schedule`` has not one set
        per reference speed, or a linear model has B >= 0, C <= 0 or a non-finite B or C.
    """

    params: DesignParams
    nonlinear: NonlinearModel
    linear: tuple[LinearModel, ...]
    pid: PidGains
    fits: dict[str, Fit]
    engine: dict[str, Any] = field(default_factory=dict)  # the engine facts the ECU needs (see ENGINE_KEYS)
    pid_tuned: PidGains | None = None  # one gain set tuned over closed loops (PID-T)
    pid_schedule: tuple[PidGains, ...] | None = None  # one gain set per reference speed (PID-GS)
    pid_tuning: PidTuning | None = None

    def __post_init__(self) -> None:
        speeds = tuple(m.speed_rpm for m in self.linear)
        if speeds != self.params.speeds_rpm:
            raise DesignError(f"linear models at {speeds} do not match reference.speeds_rpm {self.params.speeds_rpm}")
        if self.pid_schedule is not None and len(self.pid_schedule) != len(speeds):
            raise DesignError(f"pid_schedule has {len(self.pid_schedule)} gain sets for {len(speeds)} reference speeds")
        for m in self.linear:
            if not (m.b < 0.0 and m.c > 0.0 and math.isfinite(m.b) and math.isfinite(m.c)):
                raise DesignError(
                    f"linear model at {m.speed_rpm:g} r/min has B = {m.b:g}, C = {m.c:g}: need B < 0 (a stable "
                    "engine on its load) and C > 0 (more fuel, more speed); identify with more excitation"
                )

    @property
    def switch_points_rpm(self) -> tuple[float, ...]:
        """Midpoints between adjacent reference speeds, where DOLMMPC switches tables (Fig. 6)."""
        s = self.params.speeds_rpm
        return tuple(0.5 * (a + b) for a, b in zip(s, s[1:]))

    def model_index(self, speed_rpm: float) -> int:
        """The index of the reference-speed model (and gain table) in force at ``speed_rpm``.

        DOLMMPC switches at the midpoints :attr:`switch_points_rpm`; a speed exactly at a midpoint
        takes the upper model.

        Parameters
        ----------
        speed_rpm : float
            The measured speed, r/min.

        Returns
        -------
        int
            An index into :attr:`linear` and :meth:`gain_tables`, 0 .. n−1.
        """
        return bisect.bisect_right(self.switch_points_rpm, speed_rpm)

    def gain_tables(self) -> tuple[GainTable, ...]:
        """The DOLMMPC tables, one per reference speed: the design file's, else computed.

        Those of the design file this design was read from (the contract codegen quantises;
        :func:`controllers.design_file.design_from_json` checked them against the models to
        :data:`TABLE_RTOL`), else the ones computed from the models (:meth:`model_tables`). A copy
        made with ``dataclasses.replace`` is a new design (other models or parameters, maybe): it
        computes its own.

        Returns
        -------
        tuple of GainTable
            In the order of ``params.speeds_rpm``.
        """
        read = self.__dict__.get("_file_tables")
        return read if read is not None else self.model_tables()

    def model_tables(self) -> tuple[GainTable, ...]:
        """The tables computed from the linear models and the design parameters (:func:`gain_table`).

        Returns
        -------
        tuple of GainTable
            One per linear model, in their order.
        """
        return tuple(gain_table(m, self.params) for m in self.linear)

    def interpolated_linear(self, speed_rpm: float) -> tuple[float, float]:
        """B and C interpolated linearly in speed between the reference speeds (held outside).

        DOLMPC's model scheduled on speed; exact at each reference speed.

        Parameters
        ----------
        speed_rpm : float
            The speed, r/min.

        Returns
        -------
        b : float
            B, 1/s.
        c : float
            C, r/min/s per mg.
        """
        s = self.params.speeds_rpm
        b = float(np.interp(speed_rpm, s, [m.b for m in self.linear]))
        c = float(np.interp(speed_rpm, s, [m.c for m in self.linear]))
        return b, c

    # ------------------------------------------------------------------ the design file --
    def to_json_dict(self) -> dict[str, Any]:
        """The design file's document (format :data:`FORMAT`) as plain JSON values.

        The keys :data:`DOCUMENT_KEYS`, each gain table with the keys :data:`TABLE_KEYS` (those of
        :meth:`gain_tables`, arrays as lists), and the optional keys (:data:`OPTIONAL_KEYS`) only
        when set, so an untuned design's file is byte for byte what it always was.

        Returns
        -------
        dict of str to Any
            The document, ready for ``json.dumps``.
        """
        tables = [
            {"speed_rpm": t.speed_rpm, "h_s": t.h_s, "B": t.b, "C": t.c, "S_x": t.s_x.tolist(),
             "S_u": t.s_u.tolist(), "S_d": t.s_d.tolist(), "s_prev": t.s_prev.tolist(), "k": t.k.tolist(),
             "k_x": t.k_x, "k_dx": t.k_dx, "k_dd": t.k_dd, "k_du": t.k_du}
            for t in self.gain_tables()
        ]
        doc = {
            "format": FORMAT,
            "params": self.params.to_dict(),
            "nonlinear": {"A0": self.nonlinear.a0, "B0": self.nonlinear.b0, "g0": self.nonlinear.g0},
            "linear": [{"speed_rpm": m.speed_rpm, "B": m.b, "C": m.c} for m in self.linear],
            "pid": vars(self.pid).copy(),
            "switch_points_rpm": list(self.switch_points_rpm),
            "gain_tables": tables,
            "fits": {k: v.to_dict() for k, v in self.fits.items()},
            "engine": self.engine,
        }
        # the optional keys only when present: an untuned design's file is what it always was
        if self.pid_tuned is not None:
            doc["pid_tuned"] = vars(self.pid_tuned).copy()
        if self.pid_schedule is not None:
            doc["pid_schedule"] = [{"speed_rpm": m.speed_rpm, **vars(g)} for m, g in zip(self.linear, self.pid_schedule)]
        if self.pid_tuning is not None:
            doc["pid_tuning"] = {**vars(self.pid_tuning), "scenarios": list(self.pid_tuning.scenarios)}
        return doc

    def scheduled_pid(self, speed_rpm: float) -> PidGains:
        """The gain-scheduled PID's gains at ``speed_rpm``, interpolated in speed (:func:`interpolate_gains`).

        Exact at the reference speeds, held at the end sets outside them.

        Parameters
        ----------
        speed_rpm : float
            The speed to schedule on, r/min.

        Returns
        -------
        PidGains
            The interpolated gain set.

        Raises
        ------
        DesignError
            The design has no ``pid_schedule`` (make one with ``dieselgov tune``).
        """
        if self.pid_schedule is None:
            raise DesignError("this design has no pid_schedule: make one with `dieselgov tune`")
        return interpolate_gains(self.params.speeds_rpm, self.pid_schedule, speed_rpm)

    def to_json(self) -> str:
        """The design file's text: :meth:`to_json_dict` with sorted keys, indented by 2, newline-terminated.

        Returns
        -------
        str
            The JSON text, the same bytes for the same design (what :meth:`digest` hashes).
        """
        return json.dumps(self.to_json_dict(), indent=2, sort_keys=True) + "\n"

    def digest(self) -> str:
        """The SHA-256 of the design file's text (:meth:`to_json`, UTF-8), which identifies the design.

        Returns
        -------
        str
            64 hexadecimal digits (the CLI prints the first 16).
        """
        return hashlib.sha256(self.to_json().encode()).hexdigest()


def interpolate_gains(speeds_rpm, gains: tuple[PidGains, ...], speed_rpm: float) -> PidGains:
    """The PID-GS gain set at ``speed_rpm``, interpolated between the sets at the reference speeds.

    K_p, the integral gain K_i = K_p / T_i, T_d and T_f are each interpolated linearly in
    ``speed_rpm`` between the neighbouring sets, and T_i is then K_p / K_i (so T_i itself is not
    linear in speed); outside the range the end set is returned as is. This is the law the
    firmware's PID-GS runs (dg_pid.h interpolates K_p and K_i).

    Parameters
    ----------
    speeds_rpm : sequence of float
        The reference speeds, increasing, r/min.
    gains : tuple of PidGains
        One gain set per reference speed, in the order of ``speeds_rpm``.
    speed_rpm : float
        The speed to schedule on, r/min.

    Returns
    -------
    PidGains
        The interpolated set; below the first or from the last reference speed on, that end's set
        itself.
    """
    s = speeds_rpm
    i = bisect.bisect_right(s, speed_rpm) - 1
    if i < 0:
        return gains[0]
    if i >= len(s) - 1:
        return gains[-1]
    w = (speed_rpm - s[i]) / (s[i + 1] - s[i])
    a, b = gains[i], gains[i + 1]
    kp = a.kp + w * (b.kp - a.kp)
    ki = a.kp / a.ti_s + w * (b.kp / b.ti_s - a.kp / a.ti_s)
    return PidGains(kp, kp / ki, a.td_s + w * (b.td_s - a.td_s), a.tf_s + w * (b.tf_s - a.tf_s))
