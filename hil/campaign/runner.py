"""One run of a campaign, and a batch of them (the unit of work a Dask task carries).

A run is variant ``index`` of the spread (:func:`hil.campaign.spec.variant_values`) governed by one
governor over the campaign's transport, through the one closed loop: the firmware called directly
(``direct``, :class:`hil.loop.direct.DirectFirmware`), over the SIL bus (``sil``,
:func:`hil.sil.run.run_sil`, the lockstep bus) or the float controller (``float``,
:func:`hil.study.runs.simulate`). Its row (:func:`run_row`) holds the run id, variant index,
governor, seed, every drawn parameter (``engine.inertia.engine_kg_m2``...), the metrics, the verdict
and each type-test criterion's value and pass/fail; a run that raises is a row with its error text
(``error``) and the rest empty, never a lost run.

A firmware governor's design and calibration values are written into its RAM working page after the
ECU is made (``dg_ecu_init`` resets the page, so nothing leaks into the next run), then
``dg_cal_derive``: no rebuild. Each raw value is range-checked against the write range that keeps
the firmware's proofs (the generated calibration page's, ``build/generated/dg_context.json``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import traceback
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from hil.loop.transport import LoopRequest
from hil.loop.verdict import Limits
from hil.sil import switch
from hil.sil.effects import Effects, Faults

from hil.campaign.spec import METRICS, CampaignError, CampaignSpec, run_id, run_seed, variant_values

CONTEXT = Path(__file__).resolve().parents[2] / "build" / "generated" / "dg_context.json"
DESIGN_FILE = Path(__file__).resolve().parents[2] / "build" / "design" / "design.json"


class DeliberateFailure(RuntimeError):
    """The failure a campaign asks for (``fail_runs``): the error path, tested."""


# ----------------------------------------------------------------------- calibration --
@lru_cache(maxsize=1)
def calibration_objects() -> dict[str, dict]:
    """The generated calibration page's objects by name (``cal.k_h``, ``t1500.k_dx``...)."""
    try:
        ctx = json.loads(CONTEXT.read_text())
    except OSError:
        raise CampaignError(f"no {CONTEXT}: generate the firmware first (make generate build)") from None
    return {o["name"]: o for o in ctx["calibration"]["objects"]}


def check_calibration_name(name: str) -> dict:
    objs = calibration_objects()
    o = objs.get(name)
    if o is None or not o["writable"] or o["count"] != 1:
        writable = sorted(n for n, x in objs.items() if x["writable"] and x["count"] == 1)
        raise CampaignError(f"[calibration] {name!r} is not a writable scalar of the firmware's calibration page; "
                            f"writable: {', '.join(writable)}")
    return o


def to_raw(name: str, value: float, *, quantised: bool = False) -> int:
    """A physical calibration value as its raw integer, refused outside its write range.

    Parameters
    ----------
    name : str
        The calibration object (``cal.k_h``).
    value : float
        The physical value.
    quantised : bool, keyword-only
        False (a value stated physically, ``[calibration]``): the same inclusive physical limits as the
        A2L's and ``dieselgov xcp --list``'s (:func:`hil.xcp.names.physical_limits`). True (a value a row
        computed from drawn design or engine keys): rounded to its raw value as codegen quantises the
        design's, and that raw value range-checked (the released design gives the released raw value,
        though its physical value may lie a fraction of an LSB beyond the limits rounded inward).

    Returns
    -------
    int

    Raises
    ------
    CampaignError
        Not a writable scalar, or outside its write range (nan too).
    """
    from hil.xcp.names import limit_text, physical_limits

    o = check_calibration_name(name)
    lo, hi = physical_limits(o["raw_min"], o["raw_max"], o["frac"])
    x = float(value)
    raw = int(round(x * 2.0 ** o["frac"])) if math.isfinite(x) else None
    inside = raw is not None and o["raw_min"] <= raw <= o["raw_max"] if quantised else lo <= x <= hi  # nan too
    if not inside:
        raise CampaignError(f"{name} = {value!r} {o['unit']} is outside its write range "
                            f"[{limit_text(lo)}, {limit_text(hi)}]")
    return raw


@lru_cache(maxsize=1)
def _base_design_params():
    from controllers.config import load_design_params

    return load_design_params()


def design_calibration(values: dict[str, Any], engine_values: dict[str, Any] | None = None,
                       engine=None) -> dict[str, float]:
    """The firmware calibration values (physical) that a firmware governor takes for the drawn
    design keys ``values`` (``"observer_linear.k_h": 20.0``) and engine keys ``engine_values``
    (``"rated.speed_rpm": 1400.0``): the writable rows of :mod:`codegen.calrows` that read a drawn
    key, each by its own formula, with the draw in force (no formula here).

    Parameters
    ----------
    values : dict
        Drawn ``design.toml`` keys.
    engine_values : dict or None
        Drawn engine keys (``section.key`` of the engine file).
    engine : plant.params.EngineParams or None
        The variant's engine (None: made from ``engine_values``), read only when a drawn engine key
        is an engine fact a writable row reads.

    Returns
    -------
    dict
        ``{"cal.<name>": physical value}``.

    Raises
    ------
    CampaignError
        A design key no writable row reads (a new design and build would be needed).
    """
    from codegen.calrows import firmware_design_keys, rows_reading, varied_values
    from codegen.validate import ENGINE_FACTS, engine_facts

    for key in values:
        if key not in firmware_design_keys():  # spec validation refuses them first
            raise CampaignError(f"[design] {key}: not a calibration value of the firmware")
    drawn = engine_values or {}
    facts = [k for k, (toml, *_) in ENGINE_FACTS.items() if toml in drawn]
    if not rows_reading(values, facts):
        return {}
    p = _base_design_params().with_keys(values)
    if engine is None:
        engine = _engine(drawn) if facts else _engine({})  # the engine the firmware was generated for
    return varied_values(p, engine_facts(engine), values, facts)


def write_calibration(lib, raws: dict[str, int]) -> None:
    """Write raw calibration values (:func:`to_raw`'s) into the firmware's working page, then derive.

    Raises
    ------
    CampaignError
        A name that is not a writable scalar, or a calibration ``dg_cal_derive`` refuses.
    """
    for name, raw in raws.items():
        o = check_calibration_name(name)
        target = getattr(lib, o["symbol"])
        path = o["member"]
        if path.startswith("["):
            i, path = path[1:].split("]", 1)
            target = target[int(i)]
        *parents, last = path.lstrip(".").split(".")
        for p in parents:
            target = getattr(target, p)
        setattr(target, last, int(raw))
    if raws and lib.dg_cal_derive() != 0:
        raise CampaignError(f"dg_cal_derive refused the calibration {raws} (raw)")


# -------------------------------------------------------------------------- the run --
def _engine(values: dict[str, Any]):
    from plant.params import load_engine_params, params_from_dict, to_dict

    base = load_engine_params()
    if not values:
        return base
    raw = to_dict(base)
    for key, v in values.items():
        sec, _, name = key.partition(".")
        raw[sec][name] = v
    return params_from_dict(raw, source="campaign variant")


@lru_cache(maxsize=4)
def _design(path: str | None):
    from controllers.design_file import load_design

    return load_design(path or DESIGN_FILE)


def _float_design(spec: CampaignSpec, values: dict[str, Any]):
    design = _design(spec.design_file)
    if not values:
        return design
    changes: dict[str, dict[str, Any]] = {}
    for key, v in values.items():
        sec, _, name = key.partition(".")
        changes.setdefault(sec, {})[name] = v
    return dataclasses.replace(design, params=design.params.replace(**changes))


def _firmware_cal(spec: CampaignSpec, values: dict[str, dict[str, Any]], params=None) -> dict[str, int]:
    """The raw calibration of a variant: the rows its design and engine draws recompute, then its
    [calibration] values (which take precedence)."""
    cal = {n: to_raw(n, x, quantised=True)
           for n, x in design_calibration(values.get("design", {}), values.get("engine", {}), params).items()}
    cal.update({n: to_raw(n, v) for n, v in values.get("calibration", {}).items()})
    return cal


def close_loop(spec: CampaignSpec, governor: str, sc, seed: int, params, values: dict[str, dict[str, Any]], *,
               limits=None, expect=None):
    """One closed loop of ``governor`` on scenario ``sc`` over the campaign's transport
    (:func:`hil.sil.switch.close_loop`), with the variant's design, calibration, faults and effects;
    returns the judged :class:`Run`."""
    if limits is None:
        of = values.get("design", {}).get("limits.overspeed_factor")
        limits = Limits() if of is None else Limits(overspeed_factor=float(of))
    if spec.transport == "float":
        req = LoopRequest("float", governor, sc, seed, params=params, limits=limits, expect=expect,
                          design=_float_design(spec, values.get("design", {})))
    else:
        cal = _firmware_cal(spec, values, params)
        bench = {"faults": Faults(**values.get("faults", {})), "effects": Effects(**values.get("effects", {}))
                 } if spec.transport == "sil" else {}
        req = LoopRequest(spec.transport, governor, sc, seed, params=params, limits=limits, expect=expect,
                          calibrate=lambda lib: write_calibration(lib, cal), **bench)
    return switch.close_loop(req).run


def variant(spec: CampaignSpec, index: int):
    """(values, seed, scenario, engine params) of variant ``index``."""
    from plant.scenarios import scenario

    values = variant_values(spec, index)
    seed = run_seed(spec.seed, index)
    return values, seed, scenario(spec.scenario, **values["scenario"]), _engine(values["engine"])


def _flat(values: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {f"{g}.{k}": v for g, t in values.items() for k, v in t.items()}


def run_one(spec: CampaignSpec, index: int, governor: str, *, trace_dir: Path | None = None) -> tuple[dict, Any]:
    """Variant ``index`` governed by ``governor``: (its row, the main run). Raises on a failing run."""
    from hil.loop.metrics import compute

    values, seed, sc, params = variant(spec, index)
    if index in spec.fail_runs:
        raise DeliberateFailure(f"variant {index} fails on purpose (campaign.fail_runs)")
    run = close_loop(spec, governor, sc, seed, params, values)
    m = compute(run).to_dict()
    v = run.verdict
    row: dict[str, Any] = {f"m.{k}": float(m[k]) for k in METRICS}
    row.update({"verdict": v.outcome, "verdict_causes": v.summary(), "verdict_pass": bool(v.passed),
                "verdict_off_share": float(v.off_share), "verdict_off_time_share": float(v.off_time_share),
                "verdict_longest_excursion_s": float(v.longest_excursion_s),
                "sim_s": float(run.t_s[-1]) if run.t_s.size else 0.0})
    if spec.typetest is not None:
        row.update(typetest_row(spec, governor, seed, params, values))
    for c in spec.criteria:
        x = row[f"m.{c.metric}"]
        row[f"c.{c.metric}.ok"] = bool(math.isfinite(x) and (c.max is None or x <= c.max)
                                       and (c.min is None or x >= c.min))
    if trace_dir is not None:
        from hil.loop.record import write_csv

        write_csv(trace_dir / f"{run_id(index, governor)}.csv", run)
    return row, run


def typetest_row(spec: CampaignSpec, governor: str, seed: int, params, values) -> dict[str, Any]:
    """Each type-test event of the campaign on this variant: every criterion's value and pass/fail
    against the campaign's class (``tt.<event>.<criterion>``, ``....ok``: True, False, or None
    where the class has no limit)."""
    from controllers.config import load_design_params
    from hil.loop.verdict import Limits
    from hil.typetest.events import event_scenario
    from hil.typetest.limits import load_classes
    from hil.typetest.runner import EventResult, judge
    from hil.loop.metrics import cycle_mean

    cls = load_classes()[spec.typetest.cls]
    of = float(values.get("design", {}).get("limits.overspeed_factor", load_design_params().overspeed_factor))
    out: dict[str, Any] = {}
    for e in spec.typetest.events:
        run = close_loop(spec, governor, event_scenario(e, params), seed, params, values,
                         limits=Limits(band_pct=50.0, overspeed_factor=of), expect="degraded")
        t = np.asarray(run.t_s, float)
        if t.size == 0 or t[-1] <= e.t_event_s:
            raise CampaignError(f"type-test event {e.name}: the run ended before the event ({run.verdict})")
        x = np.asarray(run.speed_rpm, float)
        res = EventResult(e, run, float(params.rated.speed_rpm), t, cycle_mean(x), x,
                          np.asarray(run.true_speed_rpm, float))
        for chk in judge(res, cls, overspeed_factor=of):
            out[f"tt.{e.name}.{chk.criterion}"] = float(chk.value)
            out[f"tt.{e.name}.{chk.criterion}.ok"] = chk.ok
    return out


def run_row(spec: CampaignSpec, index: int, governor: str, *, trace_dir: Path | None = None,
            runs: list | None = None) -> dict[str, Any]:
    """The campaign row of one run; a run that raises gives a row with its error, not an exception.
    ``runs``: the judged run is appended to it (a replay's trace)."""
    t0 = time.perf_counter()
    head = {"run_id": run_id(index, governor), "index": index, "governor": governor,
            "seed": run_seed(spec.seed, index)}
    try:
        head.update({f"p.{k}": v for k, v in _flat(variant_values(spec, index)).items()})
        row, run = run_one(spec, index, governor, trace_dir=trace_dir)
        head.update(row)
        if runs is not None:
            runs.append(run)
        head["error"] = None
    except Exception as exc:  # recorded, never dropped: the report counts and lists them
        head["error"] = f"{type(exc).__name__}: {exc}"
        head["traceback"] = traceback.format_exc(limit=8)
    head["wall_s"] = time.perf_counter() - t0
    return head


def run_batch(spec: CampaignSpec, ids: list[str], trace_dir: str | None = None) -> list[dict[str, Any]]:
    """The rows of the runs ``ids`` in order (a Dask task): the firmware module is built or loaded
    in this process first (the build's lock keeps two workers from building at once)."""
    from hil.campaign.spec import parse_run_id

    if spec.transport != "float":
        from hil.host.build import load

        load("release")
    td = Path(trace_dir) if trace_dir else None
    return [run_row(spec, *parse_run_id(r), trace_dir=td) for r in ids]
