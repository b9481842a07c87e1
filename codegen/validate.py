"""What a design must pass before it is generated as fixed-point C (called by ``generate()``).

Three stages, each refusing with one line that names the value (its JSON path in the design
file), what is wrong and what is allowed:

1. :func:`check_design`, before any arithmetic: every value of the design file
   (:func:`controllers.design_file.check_document`: finite, signs, ranges, shapes, the gain tables
   against the models), then what the firmware needs of it: the engine facts complete and in
   range, a crank wheel the decoder can count (the pitch a whole number of 0.1 deg, the 120 deg
   control interval a whole number of pitches, control points on teeth, the cam edge on a tooth
   of revolution 1), a PI for the PID and for its schedule (PID-GS), the largest fuel command within the injector's limits,
   the reference speeds below the overspeed cut; and, given the engine file the command was
   given, the same engine facts as that file.
2. ``build_context`` (generate.py): the fixed-point formats and range proofs.
3. :func:`check_context`, after quantisation: no gain row, B or C of a table and no
   calibration gain that quantises to zero.

Raises :class:`~controllers.config.DesignError` for a value of the design file and
:class:`~codegen.generate.GenerationError` for one that does not survive quantisation (both
ValueErrors).

codegen does not import ``plant`` (DESIGN.md's layers), so the ranges of the engine facts are
written here; a test holds them equal to those of ``plant/params.py``.
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

from controllers.config import DesignError
from controllers.design import ENGINE_KEYS, Design
from controllers.design_file import check_document

from .calrows import ROWS, Sources, ctrl_interval10, ctrl_phase10
from .generate import GenerationError

# the control point must come this many teeth before the start of injection it commands: the
# command is computed at one tooth and may arrive at the next (a lost control tooth)
MIN_COMMAND_TEETH = 2
REV_DEG10 = 3600
CYCLE_DEG10 = 7200

# engine fact -> (its key in engine.toml, low, high, high open): the ranges of plant/params.py
ENGINE_FACTS: dict[str, tuple[str, float, float, bool]] = {
    "rated_speed_rpm": ("rated.speed_rpm", 100.0, 5000.0, False),
    "cylinders": ("geometry.cylinders", 6, 6, False),
    "firing_order": ("geometry.firing_order", 0, 0, False),  # a permutation of 1..cylinders
    "fuel_max_mg": ("injector.fuel_max_mg", 1.0, 5000.0, False),
    "injector_flow_mg_per_ms": ("injector.flow_mg_per_ms", 1.0, 5000.0, False),
    "injector_dead_time_us": ("injector.dead_time_us", 0.0, 2000.0, False),
    "pulse_max_us": ("injector.pulse_max_us", 100.0, 20000.0, False),
    "soi_nominal_deg": ("injector.soi_nominal_deg", -60.0, 30.0, False),
    "teeth": ("sensors.teeth", 12, 360, False),
    "missing_teeth": ("sensors.missing_teeth", 1, 3, False),
    "first_tooth_deg": ("sensors.first_tooth_deg", 0.0, 360.0, True),
    "cam_edge_deg": ("sensors.cam_edge_deg", 0.0, 720.0, True),
    "rated_fuel_mg": ("rated.fuel_mg", 1.0, 5000.0, False),
}
assert tuple(ENGINE_FACTS) == ENGINE_KEYS


def engine_facts(params: Any) -> dict[str, Any]:
    """The engine facts of an engine parameter set, in the form of the design file's ``engine`` object.

    Parameters
    ----------
    params : plant.params.EngineParams
        Read by attribute (``params.rated.speed_rpm``).

    Returns
    -------
    dict
        ``{fact: value}`` for every key of :data:`ENGINE_FACTS`.
    """
    facts = {}
    for key, (toml, *_) in ENGINE_FACTS.items():
        section, name = toml.split(".")
        v = getattr(getattr(params, section), name)
        facts[key] = list(v) if isinstance(v, tuple) else v
    return facts


def _tenths(v: float, path: str, why: str) -> int:
    """``v`` degrees in tenths, refusing a value between two tenths."""
    q = round(v * 10.0)
    if abs(v * 10.0 - q) > 1e-6:
        raise DesignError(f"{path} = {v!r} is not a whole number of 0.1 deg ({why})")
    return int(q)


def _check_teeth(teeth: int, interval10: int) -> int:
    """The tooth pitch in tenths of a degree."""
    lo, hi = ENGINE_FACTS["teeth"][1:3]
    allowed = [t for t in range(lo, hi + 1) if REV_DEG10 % t == 0 and interval10 % (REV_DEG10 // t) == 0]
    wrong = []
    if not lo <= teeth <= hi:
        wrong.append(f"outside [{lo}, {hi}]")
    if REV_DEG10 % teeth != 0:
        wrong.append(f"the pitch 360/{teeth} deg is not a whole number of 0.1 deg (the decoder counts tenths)")
    elif interval10 % (REV_DEG10 // teeth) != 0:
        wrong.append(f"the {interval10 / 10:g} deg control interval is not a whole number of pitches "
                     f"({(REV_DEG10 // teeth) / 10:g} deg)")
    if wrong:
        raise DesignError(f"engine.teeth = {teeth}: {'; '.join(wrong)}; allowed: a tooth count in [{lo}, {hi}] that "
                          f"divides 3600 and is a multiple of 3 ({', '.join(map(str, allowed))})")
    return REV_DEG10 // teeth


def _check_engine(eng: Mapping[str, Any], design: Design) -> None:
    missing = [k for k in ENGINE_KEYS if k not in eng]
    if missing:
        raise DesignError(f"the design file has no engine facts {missing}: re-run `dieselgov identify`")
    for key, (toml, lo, hi, hi_open) in ENGINE_FACTS.items():
        v = eng[key]
        if key in ("teeth", "firing_order"):
            continue  # below, with their own rules
        if not (lo <= v < hi if hi_open else lo <= v <= hi):
            raise DesignError(f"engine.{key} = {v!r} is out of range; allowed [{lo:g}, {hi:g}{')' if hi_open else ']'} "
                              f"(the range of {toml} in the engine file)")
    n = int(eng["cylinders"])
    if sorted(eng["firing_order"]) != list(range(1, n + 1)):
        raise DesignError(f"engine.firing_order = {list(eng['firing_order'])} must be a permutation of 1..{n}")
    p = design.params
    if not math.isclose(p.control_interval_deg, 720.0 / n, rel_tol=0.0, abs_tol=1e-9):
        raise DesignError(f"params.timing.control_interval_deg = {p.control_interval_deg:g} is not one firing of "
                          f"engine.cylinders = {n} (720 / {n} = {720.0 / n:g} deg): the governor steps once per firing")
    interval10, phase10 = ctrl_interval10(p), ctrl_phase10(p)
    teeth, missing_teeth = int(eng["teeth"]), int(eng["missing_teeth"])
    pitch = _check_teeth(teeth, interval10)
    pitch_deg = 360.0 / int(eng["teeth"])
    window = p.control_phase_deg + float(eng["soi_nominal_deg"])
    if window < MIN_COMMAND_TEETH * pitch_deg:
        raise DesignError(f"params.timing.control_phase_deg = {p.control_phase_deg:g}: the command comes "
                          f"{window:g} deg before the start of injection (engine.soi_nominal_deg = "
                          f"{float(eng['soi_nominal_deg']):g}); it needs at least {MIN_COMMAND_TEETH} teeth "
                          f"({MIN_COMMAND_TEETH * pitch_deg:g} deg) to reach the injector in time")
    if missing_teeth >= teeth // 4:
        raise DesignError(f"engine.missing_teeth = {missing_teeth} with engine.teeth = {teeth}: need missing_teeth "
                          f"below teeth / 4 (at most {teeth // 4 - 1}) for a gap the decoder tells from lost teeth")
    first = _tenths(float(eng["first_tooth_deg"]), "engine.first_tooth_deg", "the decoder counts tenths")
    if (phase10 - first) % pitch != 0:
        near = (first + (phase10 - first) % pitch) / 10.0
        raise DesignError(f"engine.first_tooth_deg = {first / 10:g}: the control points ({phase10 / 10:g} deg + k x "
                          f"{interval10 / 10:g} deg) fall between teeth of pitch {pitch / 10:g} deg; allowed: "
                          f"{phase10 / 10:g} deg plus a whole number of pitches (e.g. {near:g})")
    cam = _tenths(float(eng["cam_edge_deg"]), "engine.cam_edge_deg", "the decoder counts tenths")
    # revolution 1, the one the cam marks, runs from first + 360 to first + 720 deg (mod 720)
    offset = (cam - first - REV_DEG10) % CYCLE_DEG10

    def span(a: int, b: int) -> str:  # cycle angles a .. b (tenths), wrapping at 720 deg
        a, b = a % CYCLE_DEG10, b % CYCLE_DEG10
        return f"{a / 10:g} .. {b / 10:g} deg" if a < b else f"{a / 10:g} .. 720 and 0 .. {b / 10:g} deg"

    last = first + REV_DEG10 + (teeth - missing_teeth - 1) * pitch  # the last tooth of revolution 1
    if offset >= REV_DEG10:
        raise DesignError(f"engine.cam_edge_deg = {cam / 10:g} is not in revolution 1, the one the cam marks: "
                          f"{span(first + REV_DEG10, first)} (first_tooth_deg + 360 deg on); allowed: "
                          f"{span(first + REV_DEG10, last + pitch)}")
    if offset // pitch >= teeth - missing_teeth:
        raise DesignError(f"engine.cam_edge_deg = {cam / 10:g} falls in the gap of revolution 1 "
                          f"({span(last + pitch, first)}, the pitches of the missing teeth): the decoder counts the cam edge from "
                          "the tooth before it; allowed: "
                          f"{span(first + REV_DEG10, last + pitch)}")
    _tenths(float(eng["soi_nominal_deg"]), "engine.soi_nominal_deg", "the firmware takes tenths of a degree")
    if p.u_max_mg > float(eng["fuel_max_mg"]):
        raise DesignError(f"engine.fuel_max_mg = {eng['fuel_max_mg']:g} is below params.limits.u_max_mg = "
                          f"{p.u_max_mg:g}: the engine would refuse the governor's largest command; allowed "
                          f"[{p.u_max_mg:g}, {ENGINE_FACTS['fuel_max_mg'][2]:g}]")
    pulse = float(eng["injector_dead_time_us"]) + p.u_max_mg * 1000.0 / float(eng["injector_flow_mg_per_ms"])
    if pulse > float(eng["pulse_max_us"]):
        raise DesignError(f"engine.pulse_max_us = {eng['pulse_max_us']:g} is shorter than the pulse of "
                          f"params.limits.u_max_mg = {p.u_max_mg:g} mg ({pulse:.0f} us: injector_dead_time_us + "
                          "u_max_mg / injector_flow_mg_per_ms)")
    cut = p.overspeed_resume_factor * float(eng["rated_speed_rpm"])
    for i, s in enumerate(p.speeds_rpm):
        if s >= cut:
            raise DesignError(f"params.reference.speeds_rpm[{i}] = {s:g} is at or above {cut:g} r/min, where the "
                              f"overspeed protection holds the fuel cut (params.limits.overspeed_resume_factor {p.overspeed_resume_factor:g} x "
                              f"engine.rated_speed_rpm = {eng['rated_speed_rpm']:g}); allowed below {cut:g}")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)


def _check_against_engine_file(eng: Mapping[str, Any], params: Any) -> None:
    theirs = engine_facts(params)
    source = getattr(params, "source", "the engine file")
    for key, (toml, *_) in ENGINE_FACTS.items():
        if not _same(eng[key], theirs[key]):
            raise DesignError(f"engine.{key} = {eng[key]!r} in the design file, but {source} has {toml} = "
                              f"{theirs[key]!r}: the design was identified for another engine; pass --params the "
                              "engine file it was identified with, or identify again with this one")


def check_design(design: Design, *, design_text: str | None = None, engine: Any = None,
                 source: str = "<design>") -> None:
    """Refuse a design the firmware cannot be generated from (see the module's docstring).

    Parameters
    ----------
    design : Design
        The design.
    design_text : str or None, keyword-only
        The design file as read (checked value by value; None: the design's own JSON).
    engine : plant.params.EngineParams or None, keyword-only
        The engine parameters the command was given (None: no comparison with an engine file).
    source : str, keyword-only
        The design file's name, for messages.

    Raises
    ------
    DesignError
        Naming the value (its JSON path), what is wrong and what is allowed.
    """
    if design_text is not None:
        try:
            raw = json.loads(design_text)
        except json.JSONDecodeError as exc:
            raise DesignError(f"{source}: not a JSON design file: {exc}") from None
    else:
        raw = json.loads(design.to_json())  # the file it would be
    check_document(raw, source=source)
    try:
        _check_engine(design.engine, design)
        if design.pid.td_s != 0.0:
            raise DesignError(f"pid.td_s = {design.pid.td_s:g}: the firmware's governor is a PI (no derivative term); "
                              "allowed 0")
        for key in ("pid_schedule", "pid_window_schedule"):
            for i, g in enumerate(getattr(design, key) or ()):
                if g.td_s != 0.0:
                    raise DesignError(f"{key}[{i}].td_s = {g.td_s:g}: the firmware's gain-scheduled governors are PIs "
                                      "(no derivative term); allowed 0")
        if engine is not None:
            _check_against_engine_file(design.engine, engine)
    except DesignError as exc:
        raise DesignError(f"{source}: {exc}") from None


def check_context(ctx: dict, design: Design) -> None:
    """Refuse a render context in which a table or a calibration gain quantised to zero.

    Parameters
    ----------
    ctx : dict
        The render context (:func:`codegen.generate.build_context`).
    design : Design
        The design it was built from.

    Raises
    ------
    GenerationError
        Naming the value, its format and half an LSB of it.
    """
    fmt = ctx["formats"]
    for i, (t, m) in enumerate(zip(ctx["tables"], design.linear)):
        model = f"its model, linear[{i}].B = {m.b:.6g} and linear[{i}].C = {m.c:.6g}"
        for sym, key in (("B", "b"), ("C", "c")):
            if t[key] == 0:
                f = fmt[sym]["frac"]
                raise GenerationError(
                    f"gain_tables[{i}].{sym} of the {t['speed_rpm']:g} r/min table quantises to 0 in Q{f} "
                    f"(half an LSB is {0.5 * 2.0**-f:.3g}; the format holds the largest |{sym}| of all tables): "
                    f"{model}, is too weak beside the others")
        if not any(t["k"]):
            f = fmt["K"]["frac"]
            raise GenerationError(
                f"gain_tables[{i}].k, the gain row of the {t['speed_rpm']:g} r/min table, quantises to all zeros in "
                f"Q{f} (half an LSB is {0.5 * 2.0**-f:.3g} mg per r/min): the governor would never move the fuel "
                f"there; {model}, has too little fuel gain beside the other tables")
    src = Sources(p=design.params, eng=design.engine, pid=design.pid)
    for row in ROWS:  # the calibration values that must not quantise to zero (their rows say so)
        if row.nonzero is not None and ctx["cal"][row.name] == 0:
            frac = fmt[row.fmt]["frac"]
            what = row.nonzero + (f" (pid.ti_s = {design.pid.ti_s:g} s)" if "pid.ti_s" in row.other else "")
            raise GenerationError(f"{what} = {row.physical(src):.3g} quantises to 0 in Q{frac}; allowed: at least half "
                                  f"an LSB, {0.5 * 2.0**-frac:.3g} {fmt[row.fmt]['unit']}")
    rows = ctx["pid_schedule"]["rows"] if "pid_schedule" in ctx else []
    for i, (row, g) in enumerate(zip(rows, design.pid_schedule or ())):
        for key, what, value, f in (("kp", "kp", g.kp, "KP"), ("ki", "kp / ti_s", g.kp / g.ti_s, "KI")):
            if row[key] == 0:
                frac = fmt[f]["frac"]
                raise GenerationError(
                    f"pid_schedule[{i}].{what} = {value:.3g} quantises to 0 in Q{frac} (the format holds the largest "
                    f"gain of the PID and the schedule); allowed: at least half an LSB, {0.5 * 2.0**-frac:.3g} "
                    f"{fmt[f]['unit']}")
    for i, (row, g) in enumerate(zip(ctx["pid_window"]["rows"], design.pid_window_schedule or ())):
        for key, what, value, f in (("kp", "kp", g.kp, "KPW"), ("ki", "kp / ti_s", g.kp / g.ti_s, "KIW")):
            if row[key] == 0:
                frac = fmt[f]["frac"]
                raise GenerationError(
                    f"pid_window_schedule[{i}].{what} = {value:.3g} quantises to 0 in Q{frac} (the format holds the "
                    f"largest gain of the schedule); allowed: at least half an LSB, {0.5 * 2.0**-frac:.3g} "
                    f"{fmt[f]['unit']}")
