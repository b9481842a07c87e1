"""The tuners' families: a family maps a parameter vector to a design (and back), with the bounds of
its search and its start, so that one global search (:mod:`hil.tuning.cmaes`) tunes any of them.

* ``PID-GS`` (:class:`PidGsFamily`): the gain-scheduled PI's whole schedule jointly, log K_p and log
  T_i at each reference speed of the design (600/900/1200/1500 r/min), T_d = 0 by default: the
  firmware's PID-GS is a PI (``codegen/validate.py`` refuses a schedule with T_d ≠ 0), so a
  derivative found in float could not be shipped; ``derivative=True`` adds T_d per speed (float
  studies only). The law run is the registry's ``PID-GS`` on ``design.pid_schedule``.
* ``PID-W`` (:class:`PidWindowFamily`): the PID with a gain window (issue 24, part B:
  ``controllers/pid_window.py``): PID-GS's parameters on ``design.pid_window_schedule``, plus the
  window's half-width (log w_rpm) and gain ratio g >= 1 (``design.pid_window``, a
  :class:`controllers.design.PidWindow`). It needs that law in the registry; without it
  :func:`family` refuses the name with a note of what is missing.

* ``DOLMMPC-P`` (:class:`PredictiveFamily`): the predictive governor of issue 24 (DOLMMPC with the
  wave oscillator and the scheduled weights on, ``controllers/design-predictive.toml``): log γ_u
  transient and steady, log blend_error_rpm, blend_hold_s, wave_share, log oscillator_q_ratio and
  log k_h of the linear observer, all in the design's parameters (the gain tables of both weights
  are made from them when the controller is built), so the new governor is tuned by the same
  search, on the same set and objective, as the PIDs it is compared with.

Every vector is in the family's own coordinates (logs where a parameter spans decades) within
:attr:`Family.lower` .. :attr:`Family.upper`; the search works on the unit cube over them
(:meth:`Family.to_unit`, :meth:`Family.from_unit`).

Bounds (mg per r/min, s, r/min): K_p 0.1–10 and T_i 0.02–2 s, a decade and more around the SIMC
PID (1.3 mg per r/min, 0.4 s) and today's schedule (1.0–2.1, 0.07–0.16 s); below K_p 0.1 the
governor cannot hold a load step in the band, above 10 the idle loop limit-cycles (the tuner's
fuel term rules it out long before). T_d 0–0.1 s (:data:`hil.tuning.tune.TD_BOUNDS`). The window
w 1–100 r/min (tooth noise is ~1 r/min, a load step's dip 30–60 r/min), g 1–8 (design.toml's range).
DOLMMPC-P (:data:`PREDICTIVE_RANGES`): γ_u 0.05–5 transient (the paper's 0.4 inside) and 0.5–100
steady, the blend's error 2–60 r/min and hold 0–2 s, the wave share 0–1, the estimator's q ratio
1e-5–0.1 (the design file's sweep), k_h 4–80 (the paper's 12, the MPC tuner's 27.8).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from controllers.design import Design, PidGains

from hil.tuning.tune import TD_BOUNDS, TuningError

KP_RANGE = (0.1, 10.0)  # mg per r/min
TI_RANGE = (0.02, 2.0)  # s
WINDOW_RANGE = (1.0, 100.0)  # r/min
GAIN_RATIO_RANGE = (1.0, 8.0)


class Family:
    """A tuned family: parameter names, bounds, the design <-> vector maps and the law it runs.

    Subclasses fill :meth:`to_design` and :meth:`from_design`; :attr:`names`, :attr:`lower` and
    :attr:`upper` (numpy arrays) are set by their ``__init__``.
    """

    name: str = ""
    law: str = ""  # the registry's law run for the family's designs
    names: tuple[str, ...] = ()
    lower: np.ndarray
    upper: np.ndarray

    @property
    def dimension(self) -> int:
        return len(self.names)

    def to_design(self, design: Design, x) -> Design:
        """``design`` with the family's parameters set from the vector ``x``."""
        raise NotImplementedError

    def from_design(self, design: Design) -> np.ndarray:
        """The vector of ``design``'s parameters of the family (clipped into the bounds)."""
        raise NotImplementedError

    def start(self, design: Design) -> np.ndarray:
        """Where the first restart starts: :meth:`from_design` of the design given."""
        return self.from_design(design)

    def check(self, x) -> np.ndarray:
        """``x`` as a vector of this family; TuningError if it has the wrong length or lies out of bounds."""
        v = np.asarray(x, dtype=float)
        if v.shape != (self.dimension,) or not np.all(np.isfinite(v)):
            raise TuningError(f"{self.name}: a parameter vector of {self.dimension} finite numbers "
                              f"({', '.join(self.names)}), got shape {v.shape}")
        bad = [n for n, vi, lo, hi in zip(self.names, v, self.lower, self.upper) if not lo - 1e-12 <= vi <= hi + 1e-12]
        if bad:
            raise TuningError(f"{self.name}: {', '.join(bad)} outside the family's bounds")
        return np.clip(v, self.lower, self.upper)

    def to_unit(self, x) -> np.ndarray:
        return (np.asarray(x, dtype=float) - self.lower) / (self.upper - self.lower)

    def from_unit(self, z) -> np.ndarray:
        return self.lower + np.clip(np.asarray(z, dtype=float), 0.0, 1.0) * (self.upper - self.lower)

    def describe(self, x) -> list[str]:
        """The parameters of ``x`` in engineering units, one line each."""
        raise NotImplementedError


def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(float(v), lo), hi)


class PidGsFamily(Family):
    """PID-GS's schedule: per reference speed log K_p, log T_i (and T_d with ``derivative``)."""

    name = "PID-GS"
    law = "PID-GS"
    field = "pid_schedule"

    def __init__(self, speeds_rpm, *, derivative: bool = False):
        self.speeds_rpm = tuple(float(s) for s in speeds_rpm)
        self.derivative = bool(derivative)
        names, lo, hi = [], [], []
        for s in self.speeds_rpm:
            names += [f"log_kp@{s:g}", f"log_ti_s@{s:g}"] + ([f"td_s@{s:g}"] if derivative else [])
            lo += [math.log(KP_RANGE[0]), math.log(TI_RANGE[0])] + ([TD_BOUNDS[0]] if derivative else [])
            hi += [math.log(KP_RANGE[1]), math.log(TI_RANGE[1])] + ([TD_BOUNDS[1]] if derivative else [])
        self.names, self.lower, self.upper = tuple(names), np.array(lo), np.array(hi)
        self._per = 3 if derivative else 2

    def gains(self, x, template: tuple[PidGains, ...]) -> tuple[PidGains, ...]:
        """The schedule of ``x`` (the first ``len(speeds) × 2 or 3`` entries), T_f (and T_d when not
        tuned) from ``template``."""
        v = self.check(x) if len(x) == self.dimension else np.asarray(x, dtype=float)
        out = []
        for i, g in enumerate(template):
            p = v[i * self._per:(i + 1) * self._per]
            out.append(replace(g, kp=float(math.exp(p[0])), ti_s=float(math.exp(p[1])),
                               td_s=float(p[2]) if self.derivative else g.td_s))
        return tuple(out)

    def _template(self, design: Design) -> tuple[PidGains, ...]:
        sched = getattr(design, self.field, None) or design.pid_schedule
        if sched is None:  # no schedule yet: the SIMC PID at every speed
            sched = (design.pid,) * len(self.speeds_rpm)
        if len(sched) != len(self.speeds_rpm):
            raise TuningError(f"{self.name}: the design has {len(sched)} gain sets for {len(self.speeds_rpm)} speeds")
        return tuple(sched)

    def to_design(self, design: Design, x) -> Design:
        return replace(design, **{self.field: self.gains(self.check(x), self._template(design))})

    def _schedule_vector(self, sched: tuple[PidGains, ...]) -> list[float]:
        v = []
        for g in sched:
            v += [_clip(math.log(g.kp), *map(math.log, KP_RANGE)), _clip(math.log(g.ti_s), *map(math.log, TI_RANGE))]
            v += [_clip(g.td_s, *TD_BOUNDS)] if self.derivative else []
        return v

    def from_design(self, design: Design) -> np.ndarray:
        return np.array(self._schedule_vector(self._template(design)))

    def describe(self, x) -> list[str]:
        v = np.asarray(x, dtype=float)
        out = []
        for i, s in enumerate(self.speeds_rpm):
            p = v[i * self._per:(i + 1) * self._per]
            td = f", Td = {p[2]:.4f} s" if self.derivative else ""
            out.append(f"{s:6.0f} r/min: Kp = {math.exp(p[0]):.4f} mg per r/min, Ti = {math.exp(p[1]):.4f} s{td}")
        return out


class PidWindowFamily(PidGsFamily):
    """PID-W: PID-GS's parameters on ``pid_window_schedule`` plus log w_rpm and g of the gain window."""

    name = "PID-W"
    law = "PID-W"
    field = "pid_window_schedule"

    def __init__(self, speeds_rpm, *, derivative: bool = False):
        super().__init__(speeds_rpm, derivative=derivative)
        self.names += ("log_window_rpm", "gain_ratio")
        self.lower = np.append(self.lower, [math.log(WINDOW_RANGE[0]), GAIN_RATIO_RANGE[0]])
        self.upper = np.append(self.upper, [math.log(WINDOW_RANGE[1]), GAIN_RATIO_RANGE[1]])

    def to_design(self, design: Design, x) -> Design:
        from controllers.design import PidWindow  # part B's (issue 24)

        v = self.check(x)
        return replace(design, pid_window_schedule=self.gains(v[:-2], self._template(design)),
                       pid_window=PidWindow(window_rpm=float(math.exp(v[-2])), gain_ratio=float(v[-1])))

    def from_design(self, design: Design) -> np.ndarray:
        w = design.window()
        return np.array(self._schedule_vector(self._template(design))
                        + [_clip(math.log(w.window_rpm), *map(math.log, WINDOW_RANGE)),
                           _clip(w.gain_ratio, *GAIN_RATIO_RANGE)])

    def describe(self, x) -> list[str]:
        v = np.asarray(x, dtype=float)
        return super().describe(v[:-2]) + [f"window: w = {math.exp(v[-2]):.3f} r/min, gain ratio g = {v[-1]:.3f}"]


# DOLMMPC-P's parameters: (name, section, key, low, high, log scale)
PREDICTIVE_RANGES = (
    ("gamma_u_transient", "mpc_options", "gamma_u_transient", 0.05, 5.0, True),
    ("gamma_u_steady", "mpc_options", "gamma_u_steady", 0.5, 100.0, True),
    ("blend_error_rpm", "mpc_options", "blend_error_rpm", 2.0, 60.0, True),
    ("blend_hold_s", "mpc_options", "blend_hold_s", 0.0, 2.0, False),
    ("wave_share", "mpc_options", "wave_share", 0.0, 1.0, False),
    ("oscillator_q_ratio", "mpc_options", "oscillator_q_ratio", 1e-5, 0.1, True),
    ("k_h", "observer_linear", "k_h", 4.0, 80.0, True),
)


class PredictiveFamily(Family):
    """DOLMMPC-P: the scheduled weights, the wave estimator and the linear observer's k_h
    (:data:`PREDICTIVE_RANGES`), on a design with ``disturbance_oscillator`` and ``scheduled_weights`` on."""

    name = "DOLMMPC-P"
    law = "DOLMMPC"

    def __init__(self, speeds_rpm=(), *, derivative: bool = False):
        if derivative:
            raise TuningError("DOLMMPC-P has no derivative to tune: --derivative is for the PID families")
        r = PREDICTIVE_RANGES
        self.names = tuple(("log_" if lg else "") + n for n, _, _, _, _, lg in r)
        self.lower = np.array([math.log(lo) if lg else lo for _, _, _, lo, _, lg in r])
        self.upper = np.array([math.log(hi) if lg else hi for _, _, _, _, hi, lg in r])

    def values(self, x) -> dict[tuple[str, str], float]:
        """{(section, key): value in its units} of the vector ``x``."""
        v = self.check(x)
        return {(sec, key): float(math.exp(vi) if lg else vi)
                for vi, (_, sec, key, _, _, lg) in zip(v, PREDICTIVE_RANGES)}

    def to_design(self, design: Design, x) -> Design:
        sections: dict[str, dict[str, float]] = {}
        for (sec, key), val in self.values(x).items():
            sections.setdefault(sec, {})[key] = val
        return replace(design, params=design.params.replace(**sections))

    def from_design(self, design: Design) -> np.ndarray:
        p = design.params
        if not (p.disturbance_oscillator and p.scheduled_weights):
            raise TuningError("DOLMMPC-P tunes a design with mpc_options.disturbance_oscillator and scheduled_weights "
                              "on: start from build/design/predictive.json (controllers/design-predictive.toml)")
        out = []
        for _, sec, key, lo, hi, lg in PREDICTIVE_RANGES:
            val = _clip(getattr(getattr(p, sec) if sec == "observer_linear" else p, key), lo, hi)
            out.append(math.log(val) if lg else val)  # clipped: val >= lo > 0 on a log scale
        return np.array(out)

    def describe(self, x) -> list[str]:
        return [f"[{sec}] {key} = {val:.6g}" for (sec, key), val in self.values(x).items()]


FAMILIES = {"PID-GS": PidGsFamily, "PID-W": PidWindowFamily, "DOLMMPC-P": PredictiveFamily}


def family(name: str, design: Design, *, derivative: bool = False) -> Family:
    """The family ``name`` (:data:`FAMILIES`) for ``design``'s reference speeds; TuningError for an
    unknown name or a family whose law the registry does not have yet."""
    from controllers.registry import ALL_NAMES

    if name not in FAMILIES:
        raise TuningError(f"unknown family {name!r}; the tuner has: {', '.join(FAMILIES)}")
    f = FAMILIES[name](design.params.speeds_rpm, derivative=derivative)
    if f.law not in ALL_NAMES or (name == "PID-W" and not hasattr(design, "pid_window_schedule")):
        raise TuningError(f"family {name!r}: the registry has no law {f.law!r} yet (PID-W is issue 24's part B, "
                          "branch i24-pidwin); tune PID-GS, or merge that law first")
    return f
