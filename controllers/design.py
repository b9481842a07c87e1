"""The controller design: identified models, the DOLMMPC gain tables and the design file.

The design file (JSON) holds everything the controllers and the later code generator need:
the design parameters, the nonlinear model (A0, B0, g0), the linear model (B, C) at each
reference speed with its fit quality, the PID gains, and for each reference speed the
prediction matrices S_x, S_u, S_d of eq (44) and the folded gain row of eq (47).

Optional (written by ``dieselgov tune``, absent from an identified file): ``pid_tuned``, one PID
gain set tuned over closed loops; ``pid_schedule``, one gain set per reference speed (the
gain-scheduled PID); ``pid_tuning``, how they were tuned; ``pid_window_schedule`` and
``pid_window``, the PID with a gain window (PID-W, :mod:`controllers.pid_window`): its gain set per
reference speed and its window. A file without them reads as before and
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
from .models import (GainTable, LinearModel, NonlinearModel, gain_matrix, gain_table,  # noqa: F401
                     prediction_matrices, step_speed_rpm, step_time_s)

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
OPTIONAL_KEYS = ("pid_tuned", "pid_schedule", "pid_tuning", "pid_window_schedule", "pid_window")
PID_KEYS = ("kp", "ti_s", "td_s", "tf_s")
WINDOW_KEYS = ("window_rpm", "gain_ratio")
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
class PidWindow:
    """The gain window of PID-W (:mod:`controllers.pid_window`): the error's shaping.

    ``e_w = e`` for ``|e| <= window_rpm``, else ``sign(e) (window_rpm + gain_ratio (|e| - window_rpm))``.

    Parameters
    ----------
    window_rpm : float
        w, the window's half-width, r/min (> 0).
    gain_ratio : float
        g, the slope outside the window against 1 inside (>= 1; 1: PID-GS exactly).
    """

    window_rpm: float
    gain_ratio: float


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
    pid_window_schedule : tuple of PidGains, optional
        PID-W's gain set per reference speed, in the order of ``params.speeds_rpm``.
    pid_window : PidWindow, optional
        PID-W's window of record (the gains file's); without it PID-W takes ``[pid_window]`` of
        ``design.toml`` (:meth:`window`).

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
    pid_window_schedule: tuple[PidGains, ...] | None = None  # one gain set per reference speed (PID-W)
    pid_window: PidWindow | None = None  # PID-W's window of record (else design.toml's [pid_window])

    def __post_init__(self) -> None:
        speeds = tuple(m.speed_rpm for m in self.linear)
        if speeds != self.params.speeds_rpm:
            raise DesignError(f"linear models at {speeds} do not match reference.speeds_rpm {self.params.speeds_rpm}")
        if self.pid_schedule is not None and len(self.pid_schedule) != len(speeds):
            raise DesignError(f"pid_schedule has {len(self.pid_schedule)} gain sets for {len(speeds)} reference speeds")
        if self.pid_window_schedule is not None and len(self.pid_window_schedule) != len(speeds):
            raise DesignError(f"pid_window_schedule has {len(self.pid_window_schedule)} gain sets for {len(speeds)} "
                              "reference speeds")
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
        if self.pid_window_schedule is not None:
            doc["pid_window_schedule"] = [{"speed_rpm": m.speed_rpm, **vars(g)}
                                          for m, g in zip(self.linear, self.pid_window_schedule)]
        if self.pid_window is not None:
            doc["pid_window"] = vars(self.pid_window).copy()
        return doc

    def window(self) -> PidWindow:
        """PID-W's window: the design's of record (``pid_window``), else ``[pid_window]`` of the parameters.

        Returns
        -------
        PidWindow
        """
        if self.pid_window is not None:
            return self.pid_window
        return PidWindow(self.params.pid_window_rpm, self.params.pid_gain_ratio)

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
    firmware's PID-GS runs (dg_law_pid.c interpolates K_p and K_i).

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
