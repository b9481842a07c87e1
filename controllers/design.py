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
    """dx/dt = A0 x² + B0 x + g0 u (+ D), eq (18); x in r/min, u in mg, rates in r/min/s."""

    a0: float
    b0: float
    g0: float

    def rate(self, x: float, u: float) -> float:
        return (self.a0 * x + self.b0) * x + self.g0 * u


@dataclass(frozen=True)
class LinearModel:
    """dx/dt = B x + C u (+ D_L) at one reference speed, eq (36)."""

    speed_rpm: float
    b: float
    c: float

    def rate(self, x: float, u: float) -> float:
        return self.b * x + self.c * u


def step_time_s(speed_rpm: float, interval_deg: float = 120.0) -> float:
    """h at constant speed: the time of one control interval of crank, ``interval_deg``
    (``timing.control_interval_deg`` of design.toml: 120°, one firing of six cylinders, four
    strokes). The one statement of it: 20 r/min·s for 120° (every other use calls this or
    :func:`step_speed_rpm`)."""
    return (interval_deg / 6.0) / speed_rpm


def step_speed_rpm(h_s: float, interval_deg: float = 120.0) -> float:
    """The mean speed over a control interval of ``interval_deg`` that took ``h_s``: the inverse
    of :func:`step_time_s` (x = 20 / h for 120°)."""
    return (interval_deg / 6.0) / h_s


def prediction_matrices(
    b: float, c: float, h: float, p: int, m: int, delay: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """S_x (p,), S_u (p, m), S_d (p,) and s_prev (p,) of eq (44) for the incremental linear
    model (39), with the fuel entering ``delay`` (0 or 1) steps late.

    ``X_p = I x(k) + S_x Δx(k) + S_u ΔU + S_d ΔD̂ + s_prev Δu(k−1)``; with a = B h + 1:
    S_x[i] = Σ_{j=1..i+1} a^j, S_d[i] = h Σ_{j=0..i} a^j and, for ``delay`` = 0 (the paper's
    eq 44), S_u[i, l] = D_{i-l+1} (0 above the diagonal), D_j = Σ_{i=1..j} a^(i-1) C h, and
    s_prev = 0. For ``delay`` = 1 the move Δu(k+l) first shows in x(k+l+2), so S_u is the same
    matrix moved down one row, and the last applied move Δu(k−1) acts through s_prev = D.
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
    """K of eq (47): ΔU = K E_p, K = (S_uᵀ Γ_y² S_u + Γ_u²)⁻¹ S_uᵀ Γ_y² (uniform weights)."""
    p, m = s_u.shape
    gy2 = gamma_y**2
    hess = gy2 * s_u.T @ s_u + gamma_u**2 * np.eye(m)
    return np.linalg.solve(hess, gy2 * s_u.T)


@dataclass(frozen=True)
class GainTable:
    """One reference speed's DOLMMPC table: the S matrices and the folded first-move row.

    Δu(k) = k·(X_R − I x(k) − S_x Δx(k) − S_d ΔD̂(k) − s_prev Δu(k−1))
          = k·X_R − k_x x − k_dx Δx − k_dd ΔD̂ − k_du Δu(k−1).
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
        return float(self.k.sum())

    @property
    def k_dx(self) -> float:
        return float(self.k @ self.s_x)

    @property
    def k_dd(self) -> float:
        return float(self.k @ self.s_d)

    @property
    def k_du(self) -> float:
        return float(self.k @ self.s_prev)

    def first_move(self, x_ref: np.ndarray, x: float, dx: float, dd: float, du_prev: float = 0.0) -> float:
        """Δu(k) by the folded row."""
        return float(self.k @ x_ref) - self.k_x * x - self.k_dx * dx - self.k_dd * dd - self.k_du * du_prev


def gain_table(model: LinearModel, params: DesignParams) -> GainTable:
    h = step_time_s(model.speed_rpm, params.control_interval_deg)
    p, m = params.prediction_horizon, params.control_horizon
    s_x, s_u, s_d, s_prev = prediction_matrices(model.b, model.c, h, p, m, params.input_delay_steps)
    k = gain_matrix(s_u, params.gamma_y, params.gamma_u)[0]
    return GainTable(model.speed_rpm, h, model.b, model.c, s_x, s_u, s_d, s_prev, k)


@dataclass(frozen=True)
class PidGains:
    kp: float  # mg per r/min
    ti_s: float
    td_s: float
    tf_s: float


@dataclass(frozen=True)
class PidTuning:
    """How ``pid_tuned`` and ``pid_schedule`` were found (``hil/tuning/tune.py``): the weight w of
    the fuel activity in the objective (r/min s per mg/firing), the plant seed, the tuning set and
    the objective Σ (IAE + w · fuel activity) of the SIMC gains, the tuned set and the schedule."""

    fuel_weight: float
    seed: int
    scenarios: tuple[str, ...]
    objective_simc: float
    objective_tuned: float
    objective_schedule: float


@dataclass(frozen=True)
class Design:
    """An identified controller design, optionally with tuned PID gains (``dieselgov tune``)."""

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
        """Index of the reference-speed model in force at ``speed_rpm``."""
        return bisect.bisect_right(self.switch_points_rpm, speed_rpm)

    def gain_tables(self) -> tuple[GainTable, ...]:
        """The DOLMMPC tables: those of the design file this design was read from (the contract
        codegen quantises; :func:`controllers.design_file.design_from_json` checked them against the models), else the
        ones computed from the models. A copy made with ``dataclasses.replace`` is a new design
        (other models or parameters, maybe): it computes its own."""
        read = self.__dict__.get("_file_tables")
        return read if read is not None else self.model_tables()

    def model_tables(self) -> tuple[GainTable, ...]:
        """The tables computed from the linear models and the design parameters."""
        return tuple(gain_table(m, self.params) for m in self.linear)

    def interpolated_linear(self, speed_rpm: float) -> tuple[float, float]:
        """B and C interpolated linearly in speed between reference speeds (held outside)."""
        s = self.params.speeds_rpm
        b = float(np.interp(speed_rpm, s, [m.b for m in self.linear]))
        c = float(np.interp(speed_rpm, s, [m.c for m in self.linear]))
        return b, c

    # ------------------------------------------------------------------ the design file --
    def to_json_dict(self) -> dict[str, Any]:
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
        """The gain-scheduled PID's gains at ``speed_rpm``: each gain interpolated linearly in speed
        between the reference speeds (exact at them, held outside)."""
        if self.pid_schedule is None:
            raise DesignError("this design has no pid_schedule: make one with `dieselgov tune`")
        return interpolate_gains(self.params.speeds_rpm, self.pid_schedule, speed_rpm)

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), indent=2, sort_keys=True) + "\n"

    def digest(self) -> str:
        return hashlib.sha256(self.to_json().encode()).hexdigest()


def interpolate_gains(speeds_rpm, gains: tuple[PidGains, ...], speed_rpm: float) -> PidGains:
    """K_p, the integral gain K_i = K_p / T_i, T_d and T_f each interpolated linearly in ``speed_rpm``
    between the gain sets ``gains`` at ``speeds_rpm`` (increasing), held at the end sets outside the
    range: the law the firmware's PID-GS runs (dg_pid.h interpolates K_p and K_i)."""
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
