"""From a design file to fixed-point C: validate → range analysis → quantise → context (JSON,
hashed) → render with Jinja2 (StrictUndefined) → strings. The caller writes the files.

The context holds every number the C needs, already formatted choices made here; the templates
only lay them out. Output is byte-identical for the same design (no dates; the banner carries
the design's hash).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
from jinja2 import Environment, FileSystemLoader, StrictUndefined, UndefinedError

from candb import DBC_PATH  # the frames' one definition
from controllers.design import ENGINE_KEYS, Design, step_time_s

from . import calrows, options
from .calpage import k_sum_min
from .calrows import (CAM_WAIT_CYCLES, CLASS_OVERSPEED_FACTOR, DROOP_SHIFT, GOVERNOR_REJECTION_FACTOR,  # noqa: F401
                      REF_TIMEOUT_CYCLES, ctrl_interval10, ctrl_phase10, inv_k_h, requant_int, trip_margin_x,
                      trip_period_us, trip_rpm_per_mg, trip_us_per_mg)
from .fixedpoint import FormatError, QFormat, choose, quantisation_error
from .pid_tables import GAIN_RATIO_MAX, _pid_schedule, _pid_window, _slope_format, pid_window_gains  # noqa: F401

TEMPLATES = Path(__file__).with_name("templates")
OUTPUTS = ("dg_formats.h", "dg_tables.h", "dg_tables.c")
PREFIX = "dg_"
ENVELOPE_SPEED = 1.2  # speed 0 .. 1.2 x rated
TOLERANCE_SHARE = 0.05  # the quantised law may use 5 % of the 0.1 % u_max equivalence tolerance
_requant_int = requant_int  # the name it had here


class GenerationError(ValueError):
    """The design cannot be generated as fixed-point C (a value named in the message)."""


def droop_k(p, eng, f_x: int, f_u: int) -> int:
    """The speed droop as a gain on the fuel command (the row ``droop_k`` of :mod:`codegen.calrows`):
    droop_pct % of rated speed per rated fuel, in Q(f_x - f_u + DROOP_SHIFT) r/min per mg (0:
    isochronous).

    Raises
    ------
    GenerationError
        When it does not fit int32 (a droop that large on so little fuel is not a governor).
    """
    fmts = {"X": QFormat("X", f_x, 0.0), "U": QFormat("U", f_u, 0.0)}
    try:
        return calrows._droop_raw(calrows.Sources(p=p, eng=eng, formats=fmts), {})
    except FormatError as exc:
        raise GenerationError(str(exc)) from None


def _signal_formats(design: Design) -> dict[str, QFormat]:
    p = design.params
    rated = float(design.engine["rated_speed_rpm"])
    x_env = ENVELOPE_SPEED * rated
    u_max = p.u_max_mg
    d_max = 2.0 * max(abs(m.b) * x_env + abs(m.c) * u_max for m in design.linear)
    h_max = calrows.h_max_s(p)  # the longest step the closed loop takes (s)
    kh = max(p.observer_linear.k_h, p.observer_nonlinear.k_h)
    return {
        "X": choose("speed (x, reference, z1, e1, dx)", 2.0 * x_env, unit="r/min"),
        "U": choose("fuel (u, du, u_lmt)", 2.0 * u_max, unit="mg"),
        "D": choose("disturbance (z2, e2, model rate)", d_max, unit="r/min/s"),
        "V": choose("observer law v", p.observer_linear.r0 + p.observer_linear.lambda_ * d_max, unit="r/min/s^2"),
        "T": choose("time (h, h0)", kh * h_max, unit="s"),
    }


def _coef(name: str, values, unit: str) -> tuple[QFormat, list[int]]:
    v = np.abs(np.asarray(values, dtype=float))
    fmt = choose(name, float(v.max()) if v.size else 0.0, unit=unit)
    return fmt, fmt.quantise_all(values)


def _cycle_time_ms(dbc_path: Path, name: str) -> int:
    """The cycle time (GenMsgCycleTime, cantools' ``Message.cycle_time``) of frame ``name``, ms."""
    import cantools

    try:
        cycle = cantools.database.load_file(dbc_path, database_format="dbc", strict=True) \
            .get_message_by_name(name).cycle_time
    except (OSError, KeyError, ValueError, cantools.database.Error) as exc:
        raise GenerationError(f"{dbc_path}: cannot read the cycle time of {name}: {exc}") from None
    if not cycle or cycle <= 0:
        raise GenerationError(f"{dbc_path}: {name} has no GenMsgCycleTime: the firmware's timeout for it is "
                              "derived from it")
    return int(cycle)


# --- input limits (apart from the formats): the DBC's signal ranges in raw units, and the
# plausibility of the inputs that the DBC does not bound (limits.boost_*_kpa of design.toml).
# Rendered into dg_formats.h.
def input_limits(dp, dbc_path: Path = DBC_PATH) -> dict:
    """The raw range of every signal the ECU sends (the frames whose sender is the DBC's ``Ecu``
    node: what the firmware saturates to), and the inputs' plausibility limits.

    Returns ``{"signals": [{"macro", "min", "max", "signed"}], "boost_min_pa", "boost_max_pa"}``:
    ``macro`` is ``DG_CAN_<FRAME>_<SIGNAL>`` as cantools names the frame's other macros, ``min`` and
    ``max`` the DBC's [minimum|maximum] through the signal's scale and offset (raw units, as the
    cantools-generated ``_is_in_range`` checks take them). Raises GenerationError.
    """
    import cantools
    from cantools.database.can.c_source import camel_to_snake_case

    try:
        db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
    except (OSError, ValueError, cantools.database.Error) as exc:
        raise GenerationError(f"{dbc_path}: cannot read the signal ranges: {exc}") from None
    signals = []
    for msg in db.messages:
        if "Ecu" not in msg.senders:
            continue  # received frames are checked with cantools' _is_in_range functions
        if not any(sig.name == "E2E_CRC" for sig in msg.signals):
            continue  # XCP: packets of bytes, not signals the firmware saturates
        for sig in msg.signals:
            if sig.minimum is None or sig.maximum is None:
                continue
            raw = [int(round((v - sig.offset) / sig.scale)) for v in (sig.minimum, sig.maximum)]
            name = f"DG_CAN_{camel_to_snake_case(msg.name)}_{camel_to_snake_case(sig.name)}".upper()
            signals.append({"macro": name, "min": raw[0], "max": raw[1], "signed": bool(sig.is_signed)})
    return {"signals": signals, "boost_min_pa": int(round(dp.boost_min_kpa * 1e3)),
            "boost_max_pa": int(round(dp.boost_max_kpa * 1e3))}


def _formats(design: Design, tables) -> dict[str, QFormat]:
    """Every fixed-point format of the context, by key (the signals' first, then the coefficients',
    in the order dg_formats.h lists them). Raises FormatError."""
    p = design.params
    f = _signal_formats(design)
    f["K"], _ = _coef("gain row k", np.array([t.k for t in tables]), "mg per r/min")
    f["KX"], _ = _coef("k_x, k_dx", [[t.k_x, t.k_dx] for t in tables], "mg per r/min")
    f["KDD"], _ = _coef("k_dd", [t.k_dd for t in tables], "mg per r/min/s")
    f["KDU"], _ = _coef("k_du", [t.k_du for t in tables] + [1e-6], "1")
    f["B"], _ = _coef("B", [t.b for t in tables], "1/s")
    f["C"], _ = _coef("C", [t.c for t in tables], "r/min/s per mg")
    lo = p.observer_linear
    f["R0"], _ = _coef("observer r0", [lo.r0], "r/min/s^2")
    f["LAM"], _ = _coef("observer lambda", [lo.lambda_], "1/s")
    f["CD"], _ = _coef("observer c, k_h", [lo.c, lo.k_h], "1")
    if not lo.k_h > 0.0:
        raise FormatError(f"observer k_h = {lo.k_h:g}: the filter factor must be positive")
    pid, sched = design.pid, design.pid_schedule or ()
    # one format for the SIMC gains and the schedule's (pid_move takes either): a design without
    # pid_schedule gets the formats, and so the C, it always had
    kp_fmt, _ = _coef("PID kp", [pid.kp] + [g.kp for g in sched], "mg per r/min")
    ki_fmt, _ = _coef("PID kp/ti", [pid.kp / pid.ti_s] + [g.kp / g.ti_s for g in sched], "mg per r/min s")
    f["KP"], f["KI"] = kp_fmt, ki_fmt
    smoke = calrows.smoke_mg_per_kpa(p)  # mg per kPa of boost
    f["SM"], _ = _coef("smoke limit", [smoke], "mg per kPa")
    f["INJ"], _ = _coef("injector", [1000.0 / design.engine["injector_flow_mg_per_ms"]], "us per mg")
    f["ETA"] = choose("observer feedback gain eta", 1.0, unit="1")
    # 1/h0 = (1/h) / k_h with 1/h = x / 20 (x in r/min, 20 = h x at any speed for 120 deg): the
    # firmware multiplies, never divides
    f["IKH"], _ = _coef("observer 1/k_h", [1.0 / lo.k_h], "1")
    f["IH"] = choose("observer 1/h0", 2.0 ** (31 - f["X"].frac) / step_time_s(1.0, p.control_interval_deg) / lo.k_h,
                     unit="1/s")
    # the firmware takes boost in Pa and keeps only the limit per Pa: 9 more fractional bits
    # than the per-kPa format (1/1000 < 2^-9 keeps it inside int32 whenever that one is)
    f["SMP"] = QFormat("smoke limit per Pa", f["SM"].frac + 9, smoke / 1000.0, "mg per Pa")
    if len(tables) > 255:
        raise FormatError(f"{len(tables)} reference speeds: the table index is a uint8_t (at most 255)")
    return f


def _table_rows(design: Design, tables, f: dict[str, QFormat]) -> list[dict]:
    """The context of every DOLMMPC table: its quantised row, sums and model. Raises GenerationError."""
    x, k_fmt, kx_fmt = f["X"], f["K"], f["KX"]
    switch = list(design.switch_points_rpm) + [math.inf]
    out = []
    for t, hi in zip(tables, switch):
        kq = k_fmt.quantise_all(t.k)
        # the closed-form first move (dg_gov.c) multiplies sums of the raw k by speeds below 2^31
        # in int64: sum |k| < 2^32 keeps every product below 2^63
        if sum(abs(v) for v in kq) >= 2**32:
            raise GenerationError(
                f"the gain row of the {t.speed_rpm:g} r/min table sums to {sum(abs(v) for v in kq) / 2**k_fmt.frac:.3g} "
                f"mg per r/min in magnitude: the firmware's int64 first move needs it below {2**32 / 2**k_fmt.frac:.3g}; "
                "lower mpc.gamma_y / mpc.gamma_u or the horizon")
        # the bumpless table switch (dg_gov.c) forms B and C differences of two tables in int32
        for sym, val in (("B", t.b), ("C", t.c)):
            if abs(f[sym].quantise(val)) >= 2**30:
                raise GenerationError(
                    f"{sym} of the {t.speed_rpm:g} r/min table ({val:.6g}) leaves no guard bit in Q{f[sym].frac}: "
                    "the firmware's table switch needs |B|, |C| below 2^30 in their formats")
        out.append({
            "k_cum": [sum(kq[:n]) for n in range(len(kq) + 1)],
            "w_cum": [sum((j + 1) * v for j, v in enumerate(kq[:n])) for n in range(len(kq) + 1)],
            "speed_rpm": t.speed_rpm, "speed_x": x.quantise(t.speed_rpm),
            "switch_hi": x.quantise(hi) if math.isfinite(hi) else "INT32_MAX",
            "b": f["B"].quantise(t.b), "c": f["C"].quantise(t.c),
            "k": k_fmt.quantise_all(t.k), "k_x": kx_fmt.quantise(t.k_x), "k_dx": kx_fmt.quantise(t.k_dx),
            "k_dd": f["KDD"].quantise(t.k_dd), "k_du": f["KDU"].quantise(t.k_du),
        })
    for t in out:
        t["k_sum_min"] = k_sum_min(t["k"])  # (a row that does not sum above 0: check_loop_gain refuses it)
    return out


def _error_bound(design: Design, tables, f: dict[str, QFormat]) -> tuple[float, float]:
    """(bound, tolerance) mg: the worst-case error of the quantised first move over the envelope
    (inputs at their bounds), and what it may be. Raises GenerationError when it is above."""
    x, u, d = f["X"], f["U"], f["D"]
    k_fmt, kx_fmt, kdd_fmt, kdu_fmt = f["K"], f["KX"], f["KDD"], f["KDU"]
    x_env = ENVELOPE_SPEED * float(design.engine["rated_speed_rpm"])
    bound = 0.0
    for t in tables:
        # the C forms sum_i k_i (x_ref(i) - x) - k_dx dx - k_dd dD - k_du du_prev (no k_x)
        coef = (quantisation_error(k_fmt, t.k) * 2.0 * x_env * len(t.k)
                + quantisation_error(kx_fmt, [t.k_dx]) * x_env + quantisation_error(kdd_fmt, [t.k_dd]) * d.bound
                + quantisation_error(kdu_fmt, [t.k_du]) * u.bound)
        # inputs: x from 20e6/h truncated (1 LSB), x_ref(i) accumulating (i + 1)/2 LSB of the ramp
        # step, dx two truncated speeds, dD two rounded estimates, du_prev exact
        ramp_lsb = np.abs(t.k) @ (0.5 * (np.arange(len(t.k)) + 2.0)) * x.lsb
        inputs = (x.lsb * np.abs(t.k).sum() + ramp_lsb + 2.0 * x.lsb * abs(t.k_dx) + d.lsb * abs(t.k_dd))
        rounding = (len(t.k) + 6) * 0.5 * u.lsb
        bound = max(bound, coef + inputs + rounding)
    tolerance = TOLERANCE_SHARE * 1e-3 * design.params.u_max_mg
    if bound > tolerance:
        raise GenerationError(
            f"the quantised DOLMMPC law's worst-case error {bound:.3g} mg exceeds the tolerance {tolerance:.3g} mg"
        )
    return bound, tolerance


def _law_bound(design: Design, tables, opt_tables, osc, f: dict[str, QFormat]) -> tuple[float, float]:
    """(bound, tolerance) mg of the quantised first move: the main rows', the scheduled weights' rows' (each
    proven as the main rows'), plus the wave oscillator's term (codegen/options.py). Raises GenerationError."""
    bound, tolerance = _error_bound(design, tables, f)
    for extra_set in opt_tables:
        bound = max(bound, _error_bound(design, extra_set, f)[0])
    if osc is not None:
        bound += osc[0]["bound_mg"]
        if bound > tolerance:
            raise GenerationError(f"the quantised DOLMMPC law with the wave oscillator's term has the worst-case error "
                                  f"{bound:.3g} mg, above the tolerance {tolerance:.3g} mg")
    return bound, tolerance


def _option_context(design: Design, opt_tables, blend, osc, f: dict[str, QFormat], formats: dict) -> dict:
    """The render context's ``dolmmpc_sched`` and ``dolmmpc_osc`` (codegen/options.py), each only with its
    switch on (a design without them renders the C it always did); the oscillator's formats into ``formats``."""
    out = {}
    if blend is not None:
        out["dolmmpc_sched"] = {**blend, "steady": _table_rows(design, opt_tables[0], f),
                                "transient": _table_rows(design, opt_tables[1], f)}
    if osc is not None:
        formats.update({k: asdict(v) for k, v in osc[1].items()})
        out["dolmmpc_osc"] = {**osc[0], "bound_mg": float(f"{osc[0]['bound_mg']:.6g}")}
    return out


def _check_overspeed(p) -> None:
    """Refuse a ``limits.overspeed_factor`` outside [GOVERNOR_REJECTION_FACTOR, CLASS_OVERSPEED_FACTOR]."""
    allowed = f"allowed [{GOVERNOR_REJECTION_FACTOR:g}, {CLASS_OVERSPEED_FACTOR:g}]"
    if p.overspeed_factor > CLASS_OVERSPEED_FACTOR:
        raise GenerationError(f"limits.overspeed_factor = {p.overspeed_factor:g} is above the class limit "
                              f"{CLASS_OVERSPEED_FACTOR:g} (IACS UR M3: the overspeed trip holds the speed at or below "
                              f"{CLASS_OVERSPEED_FACTOR:g} x rated); {allowed}")
    if p.overspeed_factor < GOVERNOR_REJECTION_FACTOR:
        raise GenerationError(f"limits.overspeed_factor = {p.overspeed_factor:g} is below {GOVERNOR_REJECTION_FACTOR:g}: "
                              "the trip would act on a full load rejection the governor must ride through (IACS UR M3, "
                              f"+10 %); {allowed}")


def build_context(design: Design, *, design_text: str | None = None, dbc_path: Path = DBC_PATH) -> dict:
    """Everything the templates need, as plain data.

    Parameters
    ----------
    design : controllers.design.Design
        The design file's content.
    design_text : str or None, keyword-only
        The design file as read (its sha256 goes into every banner); None: the design's own JSON.
    dbc_path : Path, keyword-only
        The DBC (the cycle time of SpeedReference, the ECU's signal ranges).

    Returns
    -------
    dict
        The render context (``dg_context.json``), with its calibration page.

    Raises
    ------
    GenerationError
        A value that does not fit its format, a gain row or model the firmware's arithmetic cannot
        take, an overspeed factor outside the class's, or a DBC without what the firmware reads.
    """
    missing = [k for k in ENGINE_KEYS if k not in design.engine]
    if missing:
        raise GenerationError(f"the design file has no engine facts {missing}: re-run `dieselgov identify`")
    text = design_text if design_text is not None else design.to_json()
    digest = hashlib.sha256(text.encode()).hexdigest()
    p, eng = design.params, design.engine
    tables = design.gain_tables()
    try:
        opt_tables = options.option_tables(design)  # the scheduled weights' rows: one format with the main rows
        f = _formats(design, tuple(tables) + sum(opt_tables, ()))
        pid_sched = _pid_schedule(design, f["X"], f["KP"], f["KI"]) if design.pid_schedule else None
        pid_win = _pid_window(design, f["X"])
        blend = options.blend_context(design, f["X"], f["T"]) if opt_tables else None
        osc = options.oscillator_context(design, tables, f) if p.disturbance_oscillator else None
    except FormatError as exc:
        raise GenerationError(str(exc)) from None
    table_ctx = _table_rows(design, tables, f)
    bound, tolerance = _law_bound(design, tables, opt_tables, osc, f)
    _check_overspeed(p)
    src = calrows.Sources(p=p, eng=eng, pid=design.pid, c_per_mg=[t.c for t in tables], formats=f,
                          ref_cycle_ms=_cycle_time_ms(dbc_path, "SpeedReference"))
    try:
        cal = {**calrows.cal_values(src), "m": p.control_horizon}
    except FormatError as exc:
        raise GenerationError(str(exc)) from None
    formats = {k: asdict(v) for k, v in f.items()}
    extra = {}
    if pid_sched is not None:  # only when present: a design without it renders the C it always did
        formats.update(pid_sched.pop("formats"))
        extra["pid_schedule"] = pid_sched
    formats.update(pid_win.pop("formats"))
    extra.update(_option_context(design, opt_tables, blend, osc, f, formats))  # likewise DOLMMPC's options
    # floats in the context are rounded so that its hash (in every banner) does not depend on
    # the last bit of a library's summation order
    for fmt in formats.values():
        fmt["bound"] = float(f"{fmt['bound']:.9g}")
    ctx = {
        "prefix": PREFIX, "design_sha256": digest, "design_format": "dieselgov-design/1",
        "horizon": p.prediction_horizon, "n_tables": len(tables), "tables": table_ctx, "formats": formats,
        "cal": cal, "error_bound_mg": float(f"{bound:.6g}"), "tolerance_mg": float(f"{tolerance:.6g}"),
        "speeds_rpm": list(p.speeds_rpm), "switch_points_rpm": list(design.switch_points_rpm),
        "limits": input_limits(p, dbc_path),
        "droop_shift": DROOP_SHIFT,
        # what the calibration ranges (calpage.py) need of the engine
        "engine": {"rated_speed_rpm": float(eng["rated_speed_rpm"]), "fuel_max_mg": float(eng["fuel_max_mg"]),
                   "rated_fuel_mg": float(eng["rated_fuel_mg"])},
        **extra,
        "pid_window": pid_win,
        "timing": {"cylinders": int(eng["cylinders"]), "interval_deg10": ctrl_interval10(p),
                   "tdc_ahead_deg10": int(round(p.control_phase_deg * 10)),
                   # x = (interval / 6) / h: interval_deg10 / 60 r/min s, in us (exact: the interval is 720 / n)
                   "speed_num_us": ctrl_interval10(p) * 1_000_000 // 60},
    }
    return with_calibration(ctx)


def check_loop_gain(ctx: dict) -> None:
    """Refuse a render context with a DOLMMPC gain row that does not sum above 0: its integral gain
    (sum k), which the calibration's floor (half of it, ``k_sum_min``) keeps, must be positive."""
    for t in ctx["tables"]:
        if sum(t["k"]) <= 0:
            raise GenerationError(f"the gain row of the {t['speed_rpm']:g} r/min table sums to {sum(t['k'])} (raw, "
                                  f"Q{ctx['formats']['K']['frac']}): DOLMMPC needs a positive integral gain (sum k) at "
                                  "every reference speed")


def with_calibration(ctx: dict) -> dict:
    """The context with its calibration page (``calpage.calibration``): the objects an engineer may
    read and write live, their layout, conversions and ranges."""
    from .calpage import calibration

    return {**ctx, "calibration": calibration(ctx)}


def _c_value(r: calrows.CalRow, v) -> str:
    if isinstance(v, list):
        return "{ " + ", ".join(str(x) for x in v) + " }"
    return f"{v}U" if r.ctype.startswith("uint") else str(v)


def c_initialiser(cal: dict) -> str:
    """The C initialiser of ``dg_cal`` (its members, the crank's nested) from the context's raw values.

    Parameters
    ----------
    cal : Mapping
        The render context's ``cal`` (:func:`codegen.calrows.cal_values`).

    Returns
    -------
    str
        The initialiser's lines (4 spaces in, no final newline), a row's ``join_next`` keeping the next
        member on its line; unsigned scalars carry the ``U`` suffix.
    """
    def lines(rows, values):
        out, cur = [], []
        for r in rows:
            if r.name not in values:  # as the template's StrictUndefined refuses a missing value
                raise UndefinedError(f"the render context's cal has no {r.name!r}")
            cur.append(f".{r.name} = {_c_value(r, values[r.name])}")
            if not r.join_next:
                out.append(", ".join(cur))
                cur = []
        return out + ([", ".join(cur)] if cur else [])

    crank = lines(calrows.CRANK_ROWS, cal["crank"])
    crank = [".crank = { " + crank[0]] + ["           " + ln for ln in crank[1:]]
    return ",\n".join("    " + ln for ln in lines(calrows.ROWS, cal) + crank) + " }"


def context_json(ctx: dict) -> str:
    """The render context as the JSON ``dg_context.json`` holds (sorted keys: its hash is stable).

    Parameters
    ----------
    ctx : dict
        The render context.

    Returns
    -------
    str
    """
    return json.dumps(ctx, indent=2, sort_keys=True) + "\n"


def render(ctx: dict) -> dict[str, str]:
    """Render every output from the context.

    Parameters
    ----------
    ctx : dict
        The render context (:func:`build_context`).

    Returns
    -------
    dict
        ``{file name: text}`` of :data:`OUTPUTS`.
    """
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), undefined=StrictUndefined, keep_trailing_newline=True,
                      trim_blocks=True, lstrip_blocks=True, autoescape=False)
    ctx_hash = hashlib.sha256(context_json(ctx).encode()).hexdigest()
    # the calibration page's initialiser laid out from its rows (codegen/calrows.py), values from the context
    init = c_initialiser(ctx["cal"])
    return {name: env.get_template(name + ".j2").render(**ctx, context_sha256=ctx_hash, cal_initialiser=init)
            for name in OUTPUTS}


def generate(design: Design, *, design_text: str | None = None, engine=None, source: str = "<design>") -> dict[str, str]:
    """All generated files as strings, plus the render context as ``dg_context.json``.

    The design is checked first (codegen/validate.py): ``design_text`` value by value as the
    design file ``source`` it was read from, and its engine facts against ``engine``, the engine
    parameters (``plant.params.EngineParams``) when given.

    Parameters
    ----------
    design : Design
        The controller design (``controllers.design_file.load_design``).
    design_text : str, optional
        The design file's text, for checks that name its keys.
    engine : plant.params.EngineParams, optional
        The engine the design's facts are checked against.
    source : str
        The design file's name in error messages.

    Returns
    -------
    dict of str to str
        File name -> text: ``dg_formats.h``, ``dg_tables.h``, ``dg_tables.c`` and ``dg_context.json``.

    Raises
    ------
    DesignError, GenerationError
        Both ValueErrors, naming the value.
    """
    from .validate import check_context, check_design

    check_design(design, design_text=design_text, engine=engine, source=source)
    ctx = build_context(design, design_text=design_text)
    check_context(ctx, design)
    check_loop_gain(ctx)
    files = render(ctx)
    files["dg_context.json"] = context_json(ctx)
    return files
