"""Reading the design file (``build/design/design.json``): every value checked on reading, an
error naming its JSON path and its allowed range, the gain tables held to the models they come
from (the contract codegen reads, :mod:`controllers.design`); :func:`load_design` and
:func:`design_from_json` give the :class:`controllers.design.Design`."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .config import DesignError, DesignParams, design_from_dict
from .design import DOCUMENT_KEYS, Design, ENGINE_INT_KEYS, ENGINE_KEYS, FIT_KEYS, FORMAT, GainTable, LinearModel, NonlinearModel, OPTIONAL_KEYS, PID_KEYS, PidGains, PidTuning, PidWindow, TABLE_KEYS, TABLE_RTOL, TUNING_KEYS, WINDOW_KEYS, gain_table, step_time_s
from .identify import Fit


def _interval(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    return f"{'(' if lo_open or lo == -math.inf else '['}{lo:g}, {hi:g}{')' if hi_open or hi == math.inf else ']'}"


def _number(v: Any, path: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False,
            hi_open: bool = False, integer: bool = False, why: str = "") -> float:
    """``v`` as a float after checking it is a finite number (an integer if asked) in the range."""
    bounded = lo != -math.inf or hi != math.inf
    rng = _interval(lo, hi, lo_open, hi_open)
    kind = "an integer" if integer else "a number"
    if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
        raise DesignError(f"{path}: expected {kind}{f' in {rng}' if bounded else ''}, got {type(v).__name__} {v!r}")
    try:
        x = float(v)
    except OverflowError:  # an integer beyond any float
        raise DesignError(f"{path} = {v} is out of range; allowed {rng}{why}") from None
    if not math.isfinite(x):
        raise DesignError(f"{path} = {v!r} is not a finite number" + (f"; allowed {rng}{why}" if bounded else ""))
    if not ((x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)):
        raise DesignError(f"{path} = {v!r} is out of range; allowed {rng}{why}")
    return x


def _object(v: Any, path: str, keys: tuple[str, ...]) -> dict[str, Any]:
    """``v`` after checking it is a JSON object with exactly ``keys``."""
    if not isinstance(v, dict):
        raise DesignError(f"{path}: expected an object with keys {', '.join(keys)}, got {type(v).__name__}")
    what = _key_problems(v, keys)
    if what:
        raise DesignError(f"{path}: {what}; expected exactly {', '.join(keys)}")
    return v


def _key_problems(v: dict[str, Any], keys: tuple[str, ...]) -> str:
    """``"missing key(s) a; unknown key(s) b"`` for an object against its exact keys ("" if none)."""
    missing = [k for k in keys if k not in v]
    unknown = sorted(set(v) - set(keys))
    return "; ".join(x for x in (f"missing key(s) {', '.join(missing)}" if missing else "",
                                 f"unknown key(s) {', '.join(unknown)}" if unknown else "") if x)


def _numbers(v: Any, path: str, shape: tuple[int, ...], what: str) -> np.ndarray:
    """A list (of lists) of finite numbers of ``shape`` as an array; ``what`` says where the
    shape comes from."""
    def walk(x: Any, where: str, dims: tuple[int, ...]) -> list:
        if not dims:
            return [_number(x, where)]
        if not isinstance(x, list) or len(x) != dims[0]:
            got = f"{len(x)} entries" if isinstance(x, list) else f"a {type(x).__name__}"
            raise DesignError(f"{path}: expected {' x '.join(map(str, shape))} numbers ({what}), got {got}"
                              + (f" at {where}" if where != path else ""))
        return [y for i, item in enumerate(x) for y in walk(item, f"{where}[{i}]", dims[1:])]

    return np.array(walk(v, path, shape), dtype=float).reshape(shape)


def _check_tables(raw: list, params: DesignParams, linear: list[LinearModel]) -> tuple[GainTable, ...]:
    """The file's gain tables, checked value by value and then against the models."""
    p, m, n = params.prediction_horizon, params.control_horizon, len(linear)
    if not isinstance(raw, list) or len(raw) != n:
        got = f"{len(raw)}" if isinstance(raw, list) else f"a {type(raw).__name__}"
        raise DesignError(f"gain_tables: expected {n} tables (one per params.reference.speeds_rpm), got {got}")
    shapes = {"S_x": ((p,), "params.mpc.prediction_horizon"), "S_d": ((p,), "params.mpc.prediction_horizon"),
              "s_prev": ((p,), "params.mpc.prediction_horizon"), "k": ((p,), "params.mpc.prediction_horizon"),
              "S_u": ((p, m), "params.mpc.prediction_horizon x control_horizon")}
    read = []
    for i, t in enumerate(raw):
        where = f"gain_tables[{i}]"
        _object(t, where, TABLE_KEYS)
        vals = {k: (_numbers(t[k], f"{where}.{k}", *shapes[k]) if k in shapes else _number(t[k], f"{where}.{k}"))
                for k in TABLE_KEYS}
        read.append(vals)
    tables = []
    for i, (vals, model) in enumerate(zip(read, linear)):
        where = f"gain_tables[{i}]"
        if vals["speed_rpm"] != model.speed_rpm:
            raise DesignError(f"{where}.speed_rpm = {vals['speed_rpm']:g} is not linear[{i}].speed_rpm = "
                              f"{model.speed_rpm:g}: one table per linear model, in their order")
        for key, value in (("B", model.b), ("C", model.c)):
            if abs(vals[key] - value) > TABLE_RTOL * abs(value):
                raise DesignError(f"{where}.{key} = {vals[key]!r} is not linear[{i}].{key} = {value!r}, the model "
                                  f"of the {model.speed_rpm:g} r/min table (largest difference "
                                  f"{abs(vals[key] - value):.3g}): the tables follow from the models; re-run "
                                  "`dieselgov identify` rather than edit them")
        ref = gain_table(model, params)
        expected = {"h_s": ref.h_s, "S_x": ref.s_x, "S_u": ref.s_u, "S_d": ref.s_d, "s_prev": ref.s_prev, "k": ref.k,
                    "k_x": ref.k_x, "k_dx": ref.k_dx, "k_dd": ref.k_dd, "k_du": ref.k_du}
        for key, want in expected.items():
            got, want = np.asarray(vals[key], dtype=float), np.asarray(want, dtype=float)
            diff = np.abs(got - want)
            tol = TABLE_RTOL * float(np.max(np.abs(want))) if want.size else 0.0
            if diff.size and float(diff.max()) > tol:
                at = np.unravel_index(int(np.argmax(diff)), diff.shape)
                at_s = key + "".join(f"[{j}]" for j in at)
                raise DesignError(
                    f"{where}.{key} ({model.speed_rpm:g} r/min) does not match the table computed from linear[{i}] "
                    f"and params: largest difference {float(diff.max()):.3g} at {at_s} (tolerance {tol:.3g}, "
                    f"{TABLE_RTOL:g} of its largest magnitude); the tables follow from the models: re-run "
                    "`dieselgov identify` rather than edit them")
        tables.append(GainTable(model.speed_rpm, vals["h_s"], vals["B"], vals["C"], vals["S_x"], vals["S_u"],
                                vals["S_d"], vals["s_prev"], vals["k"]))
    return tuple(tables)


def _check_fits(raw: Any) -> None:
    if not isinstance(raw, dict):
        raise DesignError(f"fits: expected an object of fits by name, got {type(raw).__name__}")
    for name, fit in raw.items():
        where = f"fits.{name}"
        _object(fit, where, FIT_KEYS)
        names = fit["names"]
        if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
            raise DesignError(f"{where}.names: expected a list of parameter names, got {names!r}")
        for key in ("values", "std_errors"):
            _numbers(fit[key], f"{where}.{key}", (len(names),), f"one per {where}.names")
        for e, v in enumerate(fit["std_errors"]):
            _number(v, f"{where}.std_errors[{e}]", 0.0)
        _number(fit["r_squared"], f"{where}.r_squared", hi=1.0)
        _number(fit["rms_residual"], f"{where}.rms_residual", 0.0)
        _number(fit["samples"], f"{where}.samples", 1, integer=True)
        _number(fit["condition"], f"{where}.condition", 1.0)


def _check_engine(raw: Any) -> None:
    """Types of the engine facts; their ranges and the crank wheel are codegen's (codegen/validate.py)."""
    if not isinstance(raw, dict):
        raise DesignError(f"engine: expected an object of engine facts, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(ENGINE_KEYS))
    if unknown:
        raise DesignError(f"engine: unknown key(s) {', '.join(unknown)}; the engine facts are {', '.join(ENGINE_KEYS)}")
    for key, v in raw.items():
        if key == "firing_order":
            if not isinstance(v, list) or not all(isinstance(c, int) and not isinstance(c, bool) for c in v):
                raise DesignError(f"engine.firing_order: expected a list of cylinder numbers, got {v!r}")
        else:
            _number(v, f"engine.{key}", integer=key in ENGINE_INT_KEYS)


def _check_pid(raw: Any, path: str, keys: tuple[str, ...] = PID_KEYS) -> PidGains:
    pid = _object(raw, path, keys)
    return PidGains(
        kp=_number(pid["kp"], f"{path}.kp", 0.0, lo_open=True, why=" mg per r/min"),
        ti_s=_number(pid["ti_s"], f"{path}.ti_s", 0.0, lo_open=True, why=" s (the integral time)"),
        td_s=_number(pid["td_s"], f"{path}.td_s", 0.0, why=" s (the derivative time)"),
        tf_s=_number(pid["tf_s"], f"{path}.tf_s", 0.0, lo_open=True, why=" s (the derivative filter)"))


def _check_window(raw: Any) -> PidWindow:
    """PID-W's window: the ranges of ``[pid_window]`` in ``design.toml`` (controllers/config.py)."""
    from .config import BY_NAME

    win = _object(raw, "pid_window", WINDOW_KEYS)
    vals = {}
    for key in WINDOW_KEYS:
        f = BY_NAME[f"pid_window.{key}"]
        vals[key] = _number(win[key], f"pid_window.{key}", f.lo, f.hi, why=f" ({f.doc})")
    return PidWindow(**vals)


def _check_optional(raw: dict[str, Any], speeds: tuple[float, ...]) -> None:
    """The optional tuned-PID keys, where present (``dieselgov tune``)."""
    if "pid_tuned" in raw:
        _check_pid(raw["pid_tuned"], "pid_tuned")
    for key in ("pid_schedule", "pid_window_schedule"):
        if key not in raw:
            continue
        sched = raw[key]
        if not isinstance(sched, list) or len(sched) != len(speeds):
            got = f"{len(sched)}" if isinstance(sched, list) else f"a {type(sched).__name__}"
            raise DesignError(f"{key}: expected {len(speeds)} gain sets (one per params.reference.speeds_rpm), "
                              f"got {got}")
        for i, item in enumerate(sched):
            _check_pid(item, f"{key}[{i}]", ("speed_rpm",) + PID_KEYS)
            if _number(item["speed_rpm"], f"{key}[{i}].speed_rpm") != speeds[i]:
                raise DesignError(f"{key}[{i}].speed_rpm = {item['speed_rpm']!r} is not "
                                  f"params.reference.speeds_rpm[{i}] = {speeds[i]:g}: one gain set per reference "
                                  "speed, in their order")
    if "pid_window" in raw:
        _check_window(raw["pid_window"])
    if "pid_tuning" in raw:
        tu = _object(raw["pid_tuning"], "pid_tuning", TUNING_KEYS)
        _number(tu["fuel_weight"], "pid_tuning.fuel_weight", 0.0, why=" r/min s per mg/firing")
        _number(tu["seed"], "pid_tuning.seed", 0, 2**32 - 1, integer=True)
        sc = tu["scenarios"]
        if not isinstance(sc, list) or not sc or not all(isinstance(x, str) for x in sc):
            raise DesignError(f"pid_tuning.scenarios: expected a non-empty list of scenario names, got {sc!r}")
        for key in ("objective_simc", "objective_tuned", "objective_schedule"):
            _number(tu[key], f"pid_tuning.{key}", 0.0)


def _check_document(raw: dict[str, Any]) -> tuple[DesignParams, tuple[GainTable, ...]]:
    what = _key_problems({k: v for k, v in raw.items() if k not in OPTIONAL_KEYS}, DOCUMENT_KEYS)
    if what:
        raise DesignError(f"{what}; a design file has exactly {', '.join(DOCUMENT_KEYS)} (and optionally "
                          f"{', '.join(OPTIONAL_KEYS)})")
    params = design_from_dict(raw["params"], source="params")
    speeds = params.speeds_rpm

    nl = _object(raw["nonlinear"], "nonlinear", ("A0", "B0", "g0"))
    a0, b0 = _number(nl["A0"], "nonlinear.A0"), _number(nl["B0"], "nonlinear.B0")
    _number(nl["g0"], "nonlinear.g0", 0.0, lo_open=True, why=" r/min/s per mg (more fuel, more speed)")
    for x in speeds:
        rate = (a0 * x + b0) * x
        if not rate < 0.0:
            raise DesignError(f"nonlinear.A0 = {a0!r}, nonlinear.B0 = {b0!r}: without fuel the model engine does not "
                              f"slow at {x:g} r/min ((A0 x + B0) x = {rate:+.4g} r/min/s); need < 0 at every "
                              "reference speed")

    lin = raw["linear"]
    if not isinstance(lin, list) or len(lin) != len(speeds):
        got = f"{len(lin)}" if isinstance(lin, list) else f"a {type(lin).__name__}"
        raise DesignError(f"linear: expected {len(speeds)} models (one per params.reference.speeds_rpm), got {got}")
    models = []
    for i, item in enumerate(lin):
        where = f"linear[{i}]"
        _object(item, where, ("speed_rpm", "B", "C"))
        speed = _number(item["speed_rpm"], f"{where}.speed_rpm")
        if speed != speeds[i]:
            raise DesignError(f"{where}.speed_rpm = {item['speed_rpm']!r} is not params.reference.speeds_rpm[{i}] = "
                              f"{speeds[i]:g}: one model per reference speed, in their order")
        h = step_time_s(speed, params.control_interval_deg)
        b = _number(item["B"], f"{where}.B", -1.0 / h, 0.0, lo_open=True, hi_open=True,
                    why=f" 1/s at {speed:g} r/min: B < 0 (a stable engine on its load) and the one-step model "
                        f"a = 1 + B h in (0, 1) (h = {h:.4g} s)")
        c = _number(item["C"], f"{where}.C", 0.0, lo_open=True, why=" r/min/s per mg (more fuel, more speed)")
        models.append(LinearModel(speed, b, c))

    _check_pid(raw["pid"], "pid")
    _check_optional(raw, speeds)

    sw = _numbers(raw["switch_points_rpm"], "switch_points_rpm", (len(speeds) - 1,), "one between each two reference speeds")
    for i, (v, lo, hi) in enumerate(zip(sw, speeds, speeds[1:])):
        mid = 0.5 * (lo + hi)
        if abs(v - mid) > 1e-9 * mid:
            raise DesignError(f"switch_points_rpm[{i}] = {v:g} is not {mid:g}, the midpoint of the reference speeds "
                              f"{lo:g} and {hi:g}: the switch points follow from params.reference.speeds_rpm")

    tables = _check_tables(raw["gain_tables"], params, models)
    _check_fits(raw["fits"])
    _check_engine(raw["engine"])
    return params, tables


def check_document(raw: Any, *, source: str = "<json>") -> tuple[GainTable, ...]:
    """Check every value of a parsed design file.

    Parameters
    ----------
    raw : Any
        The parsed JSON document.
    source : str, keyword-only
        The file's name, for messages.

    Returns
    -------
    tuple of GainTable
        Its gain tables (checked against the models).

    Raises
    ------
    DesignError
        Naming the file, the value's JSON path (``linear[1].B``), what is wrong and the allowed range.
    """
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise DesignError(f"{source}: not a {FORMAT} file (run `dieselgov identify` to make one)")
    try:
        return _check_document(raw)[1]
    except DesignError as exc:
        raise DesignError(f"{source}: {exc}") from None


def _pid_gains(raw: dict[str, Any]) -> PidGains:
    return PidGains(**{k: float(raw[k]) for k in PID_KEYS})


def _optional_of(raw: dict[str, Any]) -> dict[str, Any]:
    """The optional tuned-PID keys of a checked document as :class:`Design` fields."""
    return {
        "pid_tuned": _pid_gains(raw["pid_tuned"]) if "pid_tuned" in raw else None,
        "pid_schedule": tuple(_pid_gains(g) for g in raw["pid_schedule"]) if "pid_schedule" in raw else None,
        "pid_tuning": (PidTuning(**{**raw["pid_tuning"], "scenarios": tuple(raw["pid_tuning"]["scenarios"])})
                       if "pid_tuning" in raw else None),
        "pid_window_schedule": (tuple(_pid_gains(g) for g in raw["pid_window_schedule"])
                                if "pid_window_schedule" in raw else None),
        "pid_window": (PidWindow(**{k: float(raw["pid_window"][k]) for k in WINDOW_KEYS})
                       if "pid_window" in raw else None),
    }


# ----------------------------------------------------------------- the tuned-gains file --
#
# The tuned PIDs' gains of record (``controllers/pid_gains.toml``): what ``dieselgov tune`` found on
# the nominal engine, kept in git as a calibration is, and attached by ``dieselgov identify`` to the
# design it identifies, so that the study, the reports and the firmware (PID-GS) compare against the
# tuned baselines by default. The same keys as the design file's optional ones (``pid_tuned``,
# ``pid_schedule``, ``pid_tuning``), in TOML; ``dieselgov tune --gains-out`` writes it.

GAINS_PATH = Path(__file__).with_name("pid_gains.toml")


def attach_gains(design: Design, path: str | Path) -> Design:
    """``design`` with the tuned PID gains of a gains file.

    The file is checked as a design file's optional keys are: one ``pid_schedule`` entry per reference
    speed of ``design``, in order.

    Parameters
    ----------
    design : Design
        The design the gains were tuned for.
    path : str or Path
        The tuned-gains file (TOML, ``dieselgov tune --gains-out``).

    Returns
    -------
    Design
        A copy carrying the file's gains.

    Raises
    ------
    DesignError
        An unreadable file, unknown keys, no gains, or gains for other reference speeds.
    """
    import tomllib
    from dataclasses import replace

    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignError(f"cannot read the tuned-gains file {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise DesignError(f"{path}: not a TOML tuned-gains file: {exc}") from None
    unknown = sorted(set(raw) - set(OPTIONAL_KEYS))
    if unknown or not raw:
        raise DesignError(f"{path}: {'unknown keys ' + ', '.join(unknown) if unknown else 'no gains'}; a tuned-gains "
                          f"file has {', '.join(OPTIONAL_KEYS)} (write one with `dieselgov tune --gains-out`)")
    speeds = design.params.speeds_rpm
    try:
        _check_optional(raw, speeds)
    except DesignError as exc:
        raise DesignError(f"{path}: {exc} (the gains were tuned for other reference speeds? retune with "
                          "`dieselgov tune`, or identify with `--gains none`)") from None
    return replace(design, **{k: v for k, v in _optional_of(raw).items() if v is not None})


def gains_toml(design: Design, *, header: str = "") -> str:
    """The tuned-gains file of ``design`` (its optional tuned-PID keys), for :func:`attach_gains`.

    Parameters
    ----------
    design : Design
        The design whose tuned gains are written.
    header : str, keyword-only
        Comment lines for the top of the file.

    Returns
    -------
    str
        The TOML text.
    """
    doc = design.to_json_dict()
    lines = [f"# {ln}" if ln else "#" for ln in header.splitlines()]

    def value(v: Any) -> str:
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    def table(name: str, d: dict[str, Any], array: bool = False) -> None:
        lines.append("")
        lines.append(f"[[{name}]]" if array else f"[{name}]")
        lines.extend(f"{k} = {value(d[k])}" for k in sorted(d))

    if "pid_tuned" in doc:
        table("pid_tuned", doc["pid_tuned"])
    for g in doc.get("pid_schedule", []):
        table("pid_schedule", g, array=True)
    if "pid_tuning" in doc:
        table("pid_tuning", doc["pid_tuning"])
    if "pid_window" in doc:
        table("pid_window", doc["pid_window"])
    for g in doc.get("pid_window_schedule", []):
        table("pid_window_schedule", g, array=True)
    return "\n".join(lines).lstrip("\n") + "\n"


def design_from_json(text: str, *, source: str = "<json>") -> Design:
    """Read a design file's text.

    The design hands out the file's gain tables (:meth:`Design.gain_tables`).

    Parameters
    ----------
    text : str
        The design file's JSON.
    source : str, keyword-only
        The file's name, for messages.

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        Not JSON, another format, or any value :func:`check_document` refuses.
    """
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DesignError(f"{source}: not a JSON design file: {exc}") from None
    tables = check_document(raw, source=source)
    try:
        params = design_from_dict(raw["params"], source=f"{source} [params]")
        nl = raw["nonlinear"]
        fits = {k: Fit(**{**v, "names": tuple(v["names"]), "values": tuple(v["values"]),
                          "std_errors": tuple(v["std_errors"])}) for k, v in raw["fits"].items()}
        design = Design(
            params=params,
            nonlinear=NonlinearModel(float(nl["A0"]), float(nl["B0"]), float(nl["g0"])),
            linear=tuple(LinearModel(float(m["speed_rpm"]), float(m["B"]), float(m["C"])) for m in raw["linear"]),
            pid=_pid_gains(raw["pid"]),
            fits=fits,
            engine=dict(raw["engine"]),
            **_optional_of(raw),
        )
    except (KeyError, TypeError, ValueError) as exc:  # a backstop: check_document refuses these first
        if isinstance(exc, DesignError):
            raise
        raise DesignError(f"{source}: malformed design file: {exc!r}") from None
    object.__setattr__(design, "_file_tables", tables)  # not a field: dataclasses.replace drops it
    return design


def load_design(path: str | Path) -> Design:
    """Read and check a design file.

    Parameters
    ----------
    path : str or Path
        The design file (``dieselgov identify`` writes it).

    Returns
    -------
    Design

    Raises
    ------
    DesignError
        An unreadable file or any value :func:`check_document` refuses.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignError(f"cannot read design file {path}: {exc.strerror}; make it with `dieselgov identify`") from None
    return design_from_json(text, source=str(path))
