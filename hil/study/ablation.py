"""The ablation of DOLMMPC's predictive options (design file ``[mpc_options]``, :mod:`controllers.predictive`).

Each option switched on alone over the design's DOLMMPC (every other switch off), then all of them
together, beside the design's own DOLMMPC (all off: today's law), the tuned predictive governor
(``--predictive``: DOLMMPC-P of ``controllers/design-predictive.toml``, its tuned option values) and
the tuned PIDs (PID-GS and PID-W, the gains of ``controllers/pid_gains.toml`` that ``dieselgov
identify`` attaches): IAE (r/min s) and fuel activity (mean |Δu|, mg per firing) per scenario, each
the mean over the reporting seeds (not seed 0, the tuners'), and each governor's IAE and fuel activity
against the best PID's (per scenario the PID of the lower IAE, the row ``best PID``). The issue's goal
is IAE <= 0.7 x the best PID's at equal or lower fuel activity.

The scenarios (:data:`ABLATION_SCENARIOS`) are the catalog's transients and steady running plus a
heavy sea (``periodic_load`` at 30 % rated torque, an 8 s period, 40 s long: a sea state lasts, so
the estimator has the cycles it needs); the type test's duty is the tuner's, not the ablation's.

``python -m hil.study.ablation --design build/design/design.json --out build/ablation`` (``make
ablation``) writes ``ablation.md`` (the table) and ``ablation.json`` (every figure); with
``--identify-noise`` it prints the observer noise identified on simulated steady running
(:func:`identify_observer_noise`), the values of ``mpc_options.kalman_q_d`` and ``kalman_r_x``. The
scheduled weights' values come from a grid on the tuning set (:mod:`hil.tuning.tune_options`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from controllers.config import DesignError
from controllers.design import Design
from controllers.kalman import NoiseError, identify_noise
from controllers.mpc import DOLMMPC
from plant.params import EngineParams, load_engine_params
from plant.scenarios import Scenario, scenario

from hil.loop.metrics import fuel_activity_mg as _fuel_activity, iae_rpm_s
from hil.study.runs import simulate

# the options, each a 0/1 switch of [mpc_options], as the table names them
OPTIONS = {
    "disturbance_oscillator": "(a) wave oscillator",
    "disturbance_ramp": "(a) ramp",
    "constrained_moves": "(b) limits in the QP",
    "scheduled_weights": "(c) scheduled weights",
    "kalman_observer": "(d) Kalman observer",
}
REPORT_SEEDS = (1, 2, 3)  # the tuners use seed 0
BEST = "best PID"  # the reference row: per scenario the tuned PID of the lower IAE
# the options that pay (the ablation's finding, seeds 1-3): the new governor's set
CHOSEN = ("disturbance_oscillator", "scheduled_weights")


def ablation_scenarios() -> dict[str, Scenario]:
    """The ablation's scenarios by name (see the module's docstring)."""
    out = {n: scenario(n) for n in ("first_loading", "accel_decel", "load_step", "periodic_load")}
    heavy = scenario("periodic_load", amplitude_fraction=0.3, period_s=8.0, duration_s=40.0)
    out["heavy_sea"] = dataclasses.replace(heavy, name="heavy_sea")
    out["steady"] = scenario("steady")
    return out


class AblationError(ValueError):
    """An ablation request that cannot be run (a design without PID-GS, no seeds, an unknown option)."""


def with_options(design: Design, **switches: int) -> Design:
    """``design`` with the ``[mpc_options]`` switches set as given (validated), the others as they are.

    Parameters
    ----------
    design : Design
        The design.
    **switches : int
        ``disturbance_oscillator=1`` ...

    Returns
    -------
    Design
    """
    return dataclasses.replace(design, params=design.params.replace(mpc_options=switches))


def configurations(design: Design) -> dict[str, Design]:
    """The ablation's rows: all off, each option alone, all on, and the chosen set (:data:`CHOSEN`), each a design."""
    off = {k: 0 for k in OPTIONS}
    rows = {"DOLMMPC (all off)": with_options(design, **off)}
    for key, label in OPTIONS.items():
        rows[f"+ {label}"] = with_options(design, **{**off, key: 1})
    rows["all on"] = with_options(design, **{k: 1 for k in OPTIONS})
    rows["chosen: (a) oscillator + (c) weights"] = with_options(design, **{**off, **{k: 1 for k in CHOSEN}})
    return rows


def run_ablation(design: Design, *, seeds=REPORT_SEEDS, params: EngineParams | None = None,
                 scenarios: dict[str, Scenario] | None = None, rows: dict[str, Design] | None = None) -> dict:
    """Every row (and PID-GS) over every scenario and seed.

    Parameters
    ----------
    design : Design
        The design (with ``pid_schedule``).
    seeds : sequence of int
        The plant's seeds, averaged.
    params : EngineParams, optional
        The engine (default ``plant/engine.toml``).
    scenarios : dict, optional
        Default :func:`ablation_scenarios`.
    rows : dict, optional
        Name -> design of the DOLMMPC rows (default :func:`configurations`).

    Returns
    -------
    dict
        ``{"seeds": [...], "scenarios": [...], "rows": {name: {scenario: {"iae_rpm_s", "fuel_activity_mg",
        "failed"}}}}``, PID-GS's row under ``"PID-GS"`` (PID-W's under ``"PID-W"`` where the design has
        its schedule), and under :data:`BEST` per scenario the one of the lower IAE (its name in ``"pid"``).

    Raises
    ------
    AblationError
        No seeds, or a design without ``pid_schedule``.
    """
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise AblationError("no seeds: give at least one (--seeds 1,2,3)")
    if design.pid_schedule is None:
        raise AblationError("the design has no pid_schedule (PID-GS): identify with the default --gains "
                            "controllers/pid_gains.toml")
    params = params if params is not None else load_engine_params()
    scenarios = scenarios if scenarios is not None else ablation_scenarios()
    rows = rows if rows is not None else configurations(design)
    pids = {"PID-GS": ("PID-GS", design)}
    if getattr(design, "pid_window_schedule", None) is not None:
        pids["PID-W"] = ("PID-W", design)
    makers = {**pids, **{name: (None, d) for name, d in rows.items()}}
    out: dict = {"seeds": list(seeds), "scenarios": list(scenarios), "rows": {}}
    for name, (law, d) in makers.items():
        row = {}
        for sn, sc in scenarios.items():
            iae, fa, failed = [], [], 0
            for seed in seeds:
                run = simulate(law if law is not None else DOLMMPC(d), sc, seed, design=d, params=params)
                iae.append(iae_rpm_s(run))
                v = _fuel_activity(run.u_mg, run.closed_loop)
                fa.append(0.0 if math.isnan(v) else v)
                failed += int(run.verdict is None or not run.verdict.passed)
            row[sn] = {"iae_rpm_s": float(np.mean(iae)), "fuel_activity_mg": float(np.mean(fa)), "failed": failed}
        out["rows"][name] = row
    best = {}
    for sn in scenarios:  # the reference: per scenario the PID of the lower IAE
        pid = min(pids, key=lambda n: out["rows"][n][sn]["iae_rpm_s"])
        best[sn] = {**out["rows"][pid][sn], "pid": pid}
    out["rows"][BEST] = best
    return out


def ablation_markdown(result: dict, *, reference: str = BEST) -> str:
    """The ablation as a Markdown table: per scenario IAE / fuel activity, and both against ``reference``.

    Parameters
    ----------
    result : dict
        :func:`run_ablation`'s.
    reference : str
        The row the ratios are taken against.

    Returns
    -------
    str
    """
    scs = result["scenarios"]
    ref = result["rows"][reference]
    seeds = ", ".join(str(s) for s in result["seeds"])
    lines = [f"IAE r/min s / fuel activity mg per firing, mean over seeds {seeds}; below each, both as a ratio "
             f"to {reference}'s (goal: IAE ratio <= 0.70 at fuel ratio <= 1.00). A run that failed its "
             "verdict is marked with !.", "",
             "| governor | " + " | ".join(scs) + " |", "| --- |" + " --- |" * len(scs)]
    for name, row in result["rows"].items():
        cells, ratios = [], []
        for sn in scs:
            c, r = row[sn], ref[sn]
            mark = "!" if c["failed"] else ""
            who = f" ({c['pid']})" if "pid" in c else ""
            cells.append(f"{c['iae_rpm_s']:.1f} / {c['fuel_activity_mg']:.2f}{mark}{who}")
            ratios.append(f"{_ratio(c['iae_rpm_s'], r['iae_rpm_s'])} / {_ratio(c['fuel_activity_mg'], r['fuel_activity_mg'])}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if name != reference:
            lines.append(f"| ↳ vs {reference} | " + " | ".join(ratios) + " |")
    return "\n".join(lines) + "\n"


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b > 0 and math.isfinite(a) and math.isfinite(b) else "–"


def identify_observer_noise(design: Design, *, seed: int = 0, params: EngineParams | None = None,
                            duration_s: float = 30.0) -> tuple[float, float]:
    """q_d and r_x of the Kalman observer (option d), identified on simulated steady running.

    The design's DOLMMPC (all options off) governs the ``steady`` scenario (load noise on) at each
    reference speed for ``duration_s``; :func:`controllers.kalman.identify_noise` takes the closed-loop
    data of all of them (each with the model of its speed's table) in one fit.
    Seed 0, the tuners' (the noise is a design input, not a reported figure).

    Parameters
    ----------
    design : Design
        The design (its linear models).
    seed : int
        The plant's seed.
    params : EngineParams, optional
        The engine.
    duration_s : float
        Simulated time per speed, s.

    Returns
    -------
    q_d : float
        (r/min/s)² per firing.
    r_x : float
        (r/min)².
    """
    params = params if params is not None else load_engine_params()
    off = with_options(design, **{k: 0 for k in OPTIONS})
    segments = []
    delay = design.params.input_delay_steps
    for model in design.linear:
        sc = scenario("steady", speed_rpm=model.speed_rpm, duration_s=duration_s)
        run = simulate(DOLMMPC(off), sc, seed, design=off, params=params)
        keep = run.closed_loop & (run.t_s > 2.0)  # past the entry transient
        x, h, u = run.speed_rpm[keep], run.h_s[keep], run.u_mg[keep]
        u_model = np.concatenate(([u[0]] * delay, u[: u.size - delay])) if delay else u
        segments.append((x, np.concatenate((h[1:], [h[-1]])), model.b * x + model.c * u_model))
    return identify_noise(segments)


def main(argv=None) -> int:
    """``python -m hil.study.ablation``: the table into ``--out``, or ``--identify-noise``."""
    ap = argparse.ArgumentParser(prog="python -m hil.study.ablation", description=__doc__.split("\n")[0])
    ap.add_argument("--design", type=Path, default=Path("build/design/design.json"), help="the design file")
    ap.add_argument("--out", type=Path, default=Path("build/ablation"), help="the folder for ablation.md/.json")
    ap.add_argument("--predictive", type=Path, default=None,
                    help="also the tuned predictive governor of this design file (build/design/predictive.json)")
    ap.add_argument("--seeds", default=",".join(str(s) for s in REPORT_SEEDS), help="reporting seeds, e.g. 1,2,3")
    ap.add_argument("--identify-noise", action="store_true", help="print the identified kalman_q_d, kalman_r_x")
    a = ap.parse_args(argv)
    from controllers.design_file import load_design

    try:
        seeds = tuple(int(s) for s in a.seeds.split(",") if s.strip())
    except ValueError:
        print(f"error: --seeds {a.seeds!r}: give whole numbers separated by commas, e.g. 1,2,3", file=sys.stderr)
        return 2
    try:
        design = load_design(a.design)
        if a.identify_noise:
            q, r = identify_observer_noise(design)
            print(f"kalman_q_d = {q:.6g}   # (r/min/s)^2 per firing\nkalman_r_x = {r:.6g}   # (r/min)^2")
            return 0
        if 0 in seeds:
            raise AblationError("seed 0 is the tuners': report on other seeds (--seeds 1,2,3)")
        rows = configurations(design)
        if a.predictive is not None:
            rows["DOLMMPC-P (design-predictive.toml, tuned)"] = load_design(a.predictive)
        result = run_ablation(design, seeds=seeds, rows=rows)
    except (DesignError, AblationError, NoiseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = ablation_markdown(result)
    a.out.mkdir(parents=True, exist_ok=True)
    for name, body in (("ablation.json", json.dumps(result, indent=2) + "\n"), ("ablation.md", text)):
        tmp = a.out / f".{name}.tmp"
        tmp.write_text(body, encoding="utf-8")
        tmp.replace(a.out / name)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
