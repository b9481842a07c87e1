"""Controller design parameters: schema of ``design.toml``, loader and validation.

Same rules as the engine's parameter file: an unknown, missing, mistyped or out-of-range key is
a :class:`DesignError` that names the key and its allowed range; so are inconsistent values
(p <= m, unsorted or duplicate reference speeds, a default reference outside them, non-positive
weights or observer gains, a wave period range upside down, the constrained moves with m > 4, an overspeed resume not below the cut, a control interval that does
not divide the 720 deg cycle or a control phase beyond it).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_PATH = Path(__file__).with_name("design.toml")
# the paper's MPC weights and horizon (the MPC tuner's start); design.toml has the tuned ones
PAPER_PATH = Path(__file__).with_name("design-paper.toml")


class DesignError(ValueError):
    """A design parameter is missing, malformed or out of range."""


@dataclass(frozen=True)
class Field:
    """One key of ``design.toml``.

    The one declaration from which the :class:`DesignParams` field, the reader's check, the writer
    (:meth:`DesignParams.to_dict`) and the key table (:func:`key_table`) follow.

    Parameters
    ----------
    section, key : str
        Where it is in the file (``[limits]``, ``u_max_mg``).
    kind : {"float", "int", "floats"}
        A number, an integer, or a non-empty list of numbers.
    lo, hi : float
        The allowed range (inclusive).
    attr : str
        The :class:`DesignParams` attribute (``section_key`` where the key alone would be ambiguous;
        the observers' gains are the fields of an :class:`ObserverGains`).
    doc : str
        What it is, with its unit.
    """

    section: str
    key: str
    kind: str
    lo: float
    hi: float
    attr: str = ""
    doc: str = ""

    @property
    def name(self) -> str:
        """``section.key``, as error messages and campaigns name it."""
        return f"{self.section}.{self.key}"


_OBSERVERS = ("observer_linear", "observer_nonlinear")


def _observer(section: str, what: str) -> tuple[Field, ...]:
    return (Field(section, "lambda_", "float", 1e-9, 1e4, doc=f"{what}: direct damping lambda, 1/s"),
            Field(section, "r0", "float", 1e-9, 1e7, doc=f"{what}: fhan gain r0, r/min/s^2"),
            Field(section, "c", "float", 1e-9, 100.0, doc=f"{what}: fhan damping factor c"),
            Field(section, "k_h", "float", 1e-9, 1000.0, doc=f"{what}: fhan filter factor k_h (h0 = k_h h)"))


FIELDS: tuple[Field, ...] = (
    Field("reference", "speeds_rpm", "floats", 100.0, 3000.0, doc="telegraph positions, one model each, r/min"),
    Field("reference", "default_rpm", "float", 100.0, 3000.0, doc="reference before any SpeedReference, r/min"),
    Field("reference", "droop_pct", "float", 0.0, 10.0, doc="speed droop, % of rated speed per rated fuel"),
    Field("mpc", "prediction_horizon", "int", 1, 100, doc="p, firings"),
    Field("mpc", "control_horizon", "int", 1, 50, doc="m, moves"),
    Field("mpc", "gamma_y", "float", 1e-9, 1e6, doc="weight of the speed error"),
    Field("mpc", "gamma_u", "float", 1e-9, 1e6, doc="weight of the fuel increment"),
    Field("mpc", "feedback_gain", "float", 0.0, 1.0, doc="eta on the observed disturbance increment"),
    Field("mpc", "input_delay_steps", "int", 0, 1, doc="the models' transport delay, firings"),
    *_observer("observer_linear", "linear observer (eq 42)"),
    *_observer("observer_nonlinear", "nonlinear observer (eq 25)"),
    Field("pid", "tau_c_factor", "float", 0.1, 100.0, "pid_tau_c_factor", doc="SIMC closed-loop time / dead time"),
    Field("pid", "tf_s", "float", 1e-4, 10.0, "pid_tf_s", doc="derivative filter time constant, s"),
    Field("pid_window", "window_rpm", "float", 0.1, 500.0, "pid_window_rpm",
          doc="PID-W: half-width of the speed-error window, r/min"),
    Field("pid_window", "gain_ratio", "float", 1.0, 8.0, "pid_gain_ratio",
          doc="PID-W: gain on the error outside the window / inside (1: PID-GS)"),
    Field("limits", "u_max_mg", "float", 1e-3, 1e4, doc="largest fuel command, mg"),
    Field("limits", "lambda_min", "float", 0.5, 5.0, doc="smoke limit's air excess ratio"),
    Field("limits", "air_mg_per_bar", "float", 1.0, 1e6, doc="trapped air per cylinder per bar of boost, mg"),
    Field("limits", "afr_stoich", "float", 10.0, 20.0, doc="stoichiometric air/fuel ratio"),
    Field("limits", "overspeed_factor", "float", 1.01, 1.5, doc="fuel cut above this x rated speed"),
    Field("limits", "overspeed_resume_factor", "float", 1.0, 1.5, doc="fuel back below this x rated speed"),
    Field("limits", "stall_time_s", "float", 0.01, 10.0, doc="no tooth this long: stalled, s"),
    Field("limits", "boost_min_kpa", "float", 1.0, 500.0, doc="lowest plausible boost reading, kPa"),
    Field("limits", "boost_max_kpa", "float", 100.0, 4000.0, doc="highest plausible boost reading, kPa"),
    Field("verdict", "band_pct", "float", 0.1, 100.0, doc="the verdict's speed band, %"),
    Field("verdict", "allowance_s", "float", 0.0, 60.0, doc="time off band allowed after an event, s"),
    Field("verdict", "lost_share", "float", 0.0, 1.0, doc="share off band that makes a run lost"),
    Field("verdict", "lost_excursion_s", "float", 0.0, 3600.0, doc="excursion that makes a run lost, s"),
    Field("timing", "control_phase_deg", "float", 0.1, 360.0, doc="control step before its TDC, deg"),
    Field("timing", "control_interval_deg", "float", 10.0, 720.0, doc="one firing, deg"),
    Field("start", "closed_loop_rpm", "float", 10.0, 2000.0, doc="closed loop from this speed, r/min"),
    Field("start", "cranking_fuel_mg", "float", 0.0, 1e4, doc="open-loop cranking fuel, mg"),
    Field("identification", "excitation_fraction", "float", 1e-3, 0.5, doc="fuel steps, share of the steady fuel"),
    Field("identification", "hold_firings", "int", 1, 1000, doc="firings each step is held"),
    Field("identification", "duration_s", "float", 1.0, 3600.0, "identification_duration_s",
          doc="simulated time per reference speed, s"),
    # DOLMMPC's predictive options (controllers/predictive.py, controllers/kalman.py): 0/1 switches, all 0
    # is the paper's law as the gain row folds it, bit for bit
    Field("mpc_options", "disturbance_oscillator", "int", 0, 1,
          doc="1: predict the disturbance over the horizon as an oscillator at the estimated wave frequency"),
    Field("mpc_options", "disturbance_ramp", "int", 0, 1, doc="1: predict the disturbance's mean as a ramp"),
    Field("mpc_options", "wave_period_min_s", "float", 0.5, 60.0, doc="shortest wave period estimated, s"),
    Field("mpc_options", "wave_period_max_s", "float", 1.0, 120.0, doc="longest wave period estimated, s"),
    Field("mpc_options", "oscillator_q_ratio", "float", 1e-9, 1.0,
          doc="harmonic estimator: process / measurement noise variance ratio (its bandwidth)"),
    Field("mpc_options", "constrained_moves", "int", 0, 1,
          doc="1: the m moves bounded by 0 and u_lmt inside the QP (exact active-set enumeration)"),
    Field("mpc_options", "scheduled_weights", "int", 0, 1,
          doc="1: gamma_u blended between a transient and a steady value by the speed error"),
    Field("mpc_options", "gamma_u_transient", "float", 1e-9, 1e6, doc="gamma_u at and above blend_error_rpm"),
    Field("mpc_options", "gamma_u_steady", "float", 1e-9, 1e6, doc="gamma_u at zero speed error"),
    Field("mpc_options", "blend_error_rpm", "float", 0.01, 1000.0,
          doc="speed error (peak held) at which the transient weight takes over fully, r/min"),
    Field("mpc_options", "blend_hold_s", "float", 0.0, 60.0, doc="decay time of the held error peak, s"),
    Field("mpc_options", "wave_share", "float", 0.0, 1.0,
          doc="with (a) and (c): the least transient share while a wave is predicted"),
    Field("mpc_options", "kalman_observer", "int", 0, 1,
          doc="1: the linear observer is a steady-state Kalman filter from the identified noise"),
    Field("mpc_options", "kalman_q_d", "float", 1e-12, 1e12,
          doc="identified disturbance random walk: variance of its increment per firing, (r/min/s)^2"),
    Field("mpc_options", "kalman_r_x", "float", 1e-12, 1e6,
          doc="identified speed measurement noise variance, (r/min)^2"),
)
FIELDS = tuple(f if f.attr else Field(f.section, f.key, f.kind, f.lo, f.hi,
                                      f"{f.section}.{f.key}" if f.section in _OBSERVERS else f.key, f.doc)
               for f in FIELDS)
BY_NAME: dict[str, Field] = {f.name: f for f in FIELDS}
SECTIONS: tuple[str, ...] = tuple(dict.fromkeys(f.section for f in FIELDS))
# section -> key -> (kind, low, high): the table by section, as the reader walks it
_SCHEMA: dict[str, dict[str, tuple[str, float, float]]] = {
    sec: {f.key: (f.kind, f.lo, f.hi) for f in FIELDS if f.section == sec} for sec in SECTIONS}


@dataclass(frozen=True)
class ObserverGains:
    """Gains of the discrete disturbance observer (eqs 24, 25, 42).

    The observer's law is ẑ2(k+1) = ẑ2(k) + h(k) [−λ e2(k) + fhan(e1(k), c e2(k), r0, k_h h(k))],
    ẑ2 the disturbance estimate in r/min/s; ``design.toml`` has one set for the linear observer
    (``[observer_linear]``, eq 42) and one for the nonlinear one (``[observer_nonlinear]``, eq 25).

    Parameters
    ----------
    lambda_ : float
        λ, the direct damping on the disturbance error e2 (estimated from e1's differences), 1/s.
    r0 : float
        r0, the gain of fhan (eq 24), the bound of its output, r/min/s².
    c : float
        c, fhan's damping factor, dimensionless.
    k_h : float
        k_h, fhan's filter factor as a share of the step: h0 = k_h h(k), dimensionless.
    """

    lambda_: float
    r0: float
    c: float
    k_h: float


_TYPES = {"float": float, "int": int, "floats": tuple[float, ...]}


class _DesignParamsMethods:
    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The parameters in the shape of the TOML file.

        Returns
        -------
        dict
            ``{section: {key: value}}`` (lists for the lists of numbers).
        """
        out: dict[str, dict[str, Any]] = {sec: {} for sec in SECTIONS}
        for f in FIELDS:
            v = _get(self, f.attr)
            out[f.section][f.key] = list(v) if f.kind == "floats" else v
        return out

    def replace(self, **sections: dict[str, Any]) -> "DesignParams":
        """Copy with values changed and validated: ``replace(mpc={"gamma_u": 0.5})``.

        Parameters
        ----------
        **sections : dict
            Per section, the keys to change.

        Returns
        -------
        DesignParams
            The validated copy.

        Raises
        ------
        DesignError
            An unknown section, or a value the reader refuses.
        """
        raw = self.to_dict()
        for name, changes in sections.items():
            if name not in raw or not isinstance(changes, dict):
                raise DesignError(f"replace({name}=...): unknown section or not a dict; sections: {', '.join(raw)}")
            raw[name] = {**raw[name], **changes}
        return design_from_dict(raw, source=f"{self.source} (modified)")

    def with_keys(self, values: dict[str, Any]) -> "DesignParams":
        """Copy with keys named ``section.key`` set as given, not validated (a campaign's draw,
        whose bounds its spec checked): ``with_keys({"limits.u_max_mg": 300.0})``.

        Parameters
        ----------
        values : dict
            ``{"section.key": value}``.

        Returns
        -------
        DesignParams

        Raises
        ------
        DesignError
            A key that is not one of ``design.toml``.
        """
        changes: dict[str, Any] = {}
        for name, v in values.items():
            f = BY_NAME.get(name)
            if f is None:
                raise DesignError(f"{name!r} is not a key of controllers/design.toml; known: {', '.join(BY_NAME)}")
            top, _, sub = f.attr.partition(".")
            if sub:
                changes[top] = dataclasses.replace(changes.get(top, getattr(self, top)), **{sub: v})
            else:
                changes[top] = v
        return dataclasses.replace(self, **changes)


def _get(obj: Any, attr: str) -> Any:
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def _make_params_class() -> type:
    fields: list[tuple] = []
    for f in FIELDS:
        top = f.attr.partition(".")[0]
        if top in _OBSERVERS:
            if all(name != top for name, *_ in fields):
                fields.append((top, ObserverGains))
        else:
            fields.append((top, _TYPES[f.kind]))
    fields.append(("source", str, dataclasses.field(default="<dict>")))
    cls = dataclasses.make_dataclass("DesignParams", fields, bases=(_DesignParamsMethods,), frozen=True)
    cls.__module__ = __name__
    cls.__doc__ = "Every controller design parameter (the sections of ``design.toml``; one field per :data:`FIELDS` row)."
    return cls


DesignParams = _make_params_class()


def key_table() -> str:
    """The keys of ``design.toml`` as a Markdown table (section.key, kind, range, what it is).

    Returns
    -------
    str
        The table, one row per :data:`FIELDS` entry.
    """
    lines = ["| key | kind | range | what |", "| --- | --- | --- | --- |"]
    lines += [f"| `{f.name}` | {f.kind} | [{f.lo:g}, {f.hi:g}] | {f.doc} |" for f in FIELDS]
    return "\n".join(lines) + "\n"


def _value(where: str, kind: str, lo: float, hi: float, v: Any) -> Any:
    rng = f"[{lo:g}, {hi:g}]"

    def number(x: Any, what: str) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise DesignError(f"{where}: expected {what} in {rng}, got {type(x).__name__} {x!r}")
        if isinstance(x, int) and abs(x) > 1e300 or not (math.isfinite(x) and lo <= x <= hi):
            raise DesignError(f"{where} = {x!r} is out of range; allowed {rng}")
        return x

    if kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            raise DesignError(f"{where}: expected an integer in {rng}, got {type(v).__name__} {v!r}")
        return int(number(v, "an integer"))
    if kind == "floats":
        if not isinstance(v, list) or not v:
            raise DesignError(f"{where}: expected a non-empty list of numbers in {rng}, got {v!r}")
        return tuple(float(number(x, "numbers")) for x in v)
    return float(number(v, "a number"))


def design_from_dict(raw: Any, *, source: str = "<dict>") -> DesignParams:
    """Validated :class:`DesignParams` from a parsed TOML document.

    Parameters
    ----------
    raw : Any
        The parsed document (``{section: {key: value}}``).
    source : str, keyword-only
        The file's name, for messages.

    Returns
    -------
    DesignParams

    Raises
    ------
    DesignError
        An unknown, missing, mistyped or out-of-range key (named, with its range), or inconsistent values.
    """
    if not isinstance(raw, dict):
        raise DesignError(f"{source}: expected a TOML document of tables")
    unknown = sorted(set(raw) - set(_SCHEMA))
    if unknown:
        raise DesignError(f"{source}: unknown section(s) [{'], ['.join(unknown)}]; known: {', '.join(_SCHEMA)}")
    vals: dict[str, dict[str, Any]] = {}
    for sec, keys in _SCHEMA.items():
        table = raw.get(sec)
        if not isinstance(table, dict):
            raise DesignError(f"{source}: missing section [{sec}]" if table is None else f"{source}: [{sec}] must be a table")
        extra = sorted(set(table) - set(keys))
        if extra:
            raise DesignError(f"{source}: [{sec}] has unknown key(s) {', '.join(extra)}; known keys: {', '.join(keys)}")
        missing = [k for k in keys if k not in table]
        if missing:
            hint = ", ".join(f"{sec}.{k} [{keys[k][1]:g}, {keys[k][2]:g}]" for k in missing)
            raise DesignError(f"{source}: missing key(s) {hint}")
        try:
            vals[sec] = {k: _value(f"{sec}.{k}", *keys[k], table[k]) for k in keys}
        except DesignError as exc:
            raise DesignError(f"{source}: {exc}") from None
    speeds = vals["reference"]["speeds_rpm"]
    if any(b <= a for a, b in zip(speeds, speeds[1:])):
        raise DesignError(f"{source}: reference.speeds_rpm = {list(speeds)} must be strictly ascending (sorted, no duplicates)")
    default = vals["reference"]["default_rpm"]
    if not speeds[0] <= default <= speeds[-1]:
        raise DesignError(f"{source}: reference.default_rpm = {default:g} must lie within reference.speeds_rpm "
                          f"[{speeds[0]:g}, {speeds[-1]:g}] (the speeds the governor has models for)")
    mpc = vals["mpc"]
    if mpc["control_horizon"] >= mpc["prediction_horizon"]:
        raise DesignError(
            f"{source}: mpc.control_horizon ({mpc['control_horizon']}) must be below "
            f"mpc.prediction_horizon ({mpc['prediction_horizon']})"
        )
    lim = vals["limits"]
    if not lim["boost_min_kpa"] < lim["boost_max_kpa"]:
        raise DesignError(f"{source}: limits.boost_min_kpa ({lim['boost_min_kpa']:g}) must be below "
                          f"limits.boost_max_kpa ({lim['boost_max_kpa']:g}): the plausible boost readings")
    if not lim["overspeed_resume_factor"] < lim["overspeed_factor"]:
        raise DesignError(f"{source}: limits.overspeed_resume_factor ({lim['overspeed_resume_factor']:g}) must be below "
                          f"limits.overspeed_factor ({lim['overspeed_factor']:g}): the fuel comes back below the cut")
    tm = vals["timing"]
    per_cycle = 720.0 / tm["control_interval_deg"]
    if abs(per_cycle - round(per_cycle)) > 1e-9:
        raise DesignError(f"{source}: timing.control_interval_deg = {tm['control_interval_deg']:g} must divide the "
                          "720 deg cycle (720 / cylinders: one control step per firing)")
    if tm["control_phase_deg"] > tm["control_interval_deg"]:
        raise DesignError(f"{source}: timing.control_phase_deg = {tm['control_phase_deg']:g} must be at most "
                          f"timing.control_interval_deg ({tm['control_interval_deg']:g}): the step runs within the "
                          "firing interval before its TDC")
    opt = vals["mpc_options"]
    if not opt["wave_period_min_s"] < opt["wave_period_max_s"]:
        raise DesignError(f"{source}: mpc_options.wave_period_min_s ({opt['wave_period_min_s']:g}) must be below "
                          f"mpc_options.wave_period_max_s ({opt['wave_period_max_s']:g})")
    if opt["constrained_moves"] and mpc["control_horizon"] > 4:
        raise DesignError(f"{source}: mpc_options.constrained_moves = 1 enumerates 3^m active sets: it needs "
                          f"mpc.control_horizon <= 4, got {mpc['control_horizon']}")
    kwargs: dict[str, Any] = {}
    for f in FIELDS:
        top, _, sub = f.attr.partition(".")
        if sub:
            kwargs.setdefault(top, {})[sub] = vals[f.section][f.key]
        else:
            kwargs[top] = vals[f.section][f.key]
    for name in _OBSERVERS:
        kwargs[name] = ObserverGains(**kwargs[name])
    return DesignParams(**kwargs, source=source)


def load_design_params(path: str | Path | None = None) -> DesignParams:
    """Read and validate a design parameter file.

    Parameters
    ----------
    path : str, Path or None
        The file (None: the packaged ``design.toml``).

    Returns
    -------
    DesignParams

    Raises
    ------
    DesignError
        An unreadable file, not TOML, or a value :func:`design_from_dict` refuses.
    """
    path = Path(path) if path is not None else DEFAULT_PATH
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignError(f"cannot read design parameter file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise DesignError(f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: not valid TOML: {exc}") from None
    return design_from_dict(raw, source=str(path))
