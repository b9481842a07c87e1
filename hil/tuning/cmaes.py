"""The global tuner of a family (:mod:`hil.tuning.families`): CMA-ES (the ``cma`` package) with
restarts on the TUNING set, then Powell from the best, every restart also scored on the EVALUATION
set (:mod:`hil.tuning.sets`) so that the spread shows whether the search converged and whether what
it found holds on runs it never saw. The evaluation set only reports: no choice of the search reads it.

The search (:func:`tune_family`):

1. restart 1 starts at the design's own parameters (today's schedule) with a step size
   :data:`SIGMA_START` (its best is those parameters where no sample beats them); restarts 2 .. R at seeded uniform random points of the bounds with
   :data:`SIGMA_RANDOM` (both on the unit cube over the family's bounds, ``cma``'s bound handling);
   the CMA-ES budget is split evenly (each restart ends at its share or when ``cma`` stops), the
   population ``cma``'s default 4 + 3 ln n (10 for PID-GS's 8 parameters);
2. Powell (scipy, bounded) from the best of all restarts, at most ``refine_evals`` evaluations;
3. the final parameters are the best seen on the tuning set (a restart's or Powell's).

Every evaluation is J of the family's law on the tuning set (:meth:`hil.tuning.sets.SetRunner.score`,
a generation's runs over the worker processes at once); the same seed, sets and budget give the
same parameters (``cma`` seeded per restart, the runs seeded by their cases, Powell deterministic).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from controllers.design import Design

from hil.tuning.families import Family
from hil.tuning.sets import EvalSet, SetRunner, SetScore
from hil.tuning.tune import FUEL_WEIGHT, TuningError

SIGMA_START = 0.1  # CMA-ES step size from the design's parameters, share of each bound's width
SIGMA_RANDOM = 0.25  # from a random start
RESTARTS = 3
BUDGET = 120  # CMA-ES evaluations of the tuning set over all restarts (with Powell's about 10 min on 2 shared cores)
REFINE_EVALS = 30  # Powell's


@dataclass(frozen=True)
class Restart:
    """One restart: where it started, its best parameters, its J on both sets, its evaluations."""

    index: int
    origin: str  # "design" or "random"
    x0: np.ndarray
    x: np.ndarray
    tuning: SetScore
    evaluation: SetScore
    evaluations: int
    stop: str  # why cma stopped ("budget" when its share ran out)


@dataclass(frozen=True)
class FamilyTuning:
    """A tuning of a family: the start (the design's parameters), the restarts, the refinement and
    the final parameters with their design, each scored on both sets; the budget and wall time."""

    family: Family
    start_x: np.ndarray
    start_tuning: SetScore
    start_evaluation: SetScore
    restarts: tuple[Restart, ...]
    refined_x: np.ndarray
    refined_tuning: SetScore
    final_x: np.ndarray
    final_tuning: SetScore
    final_evaluation: SetScore
    design: Design
    evaluations: int
    refine_evaluations: int
    wall_s: float
    seed: int
    jobs: int

    @property
    def better_on_evaluation(self) -> bool:
        """The final parameters' J on the evaluation set is below the start's."""
        return self.final_evaluation.objective < self.start_evaluation.objective


def _key(z) -> tuple:
    return tuple(round(float(v), 12) for v in z)


def tune_family(fam: Family, design: Design, tuning: EvalSet, evaluation: EvalSet, *, seed: int = 0,
                restarts: int = RESTARTS, budget: int = BUDGET, refine_evals: int = REFINE_EVALS,
                weight: float = FUEL_WEIGHT, jobs: int = 1, progress: bool = True) -> FamilyTuning:
    """Tune ``fam`` of ``design`` on ``tuning`` by CMA-ES with ``restarts`` restarts (``budget``
    evaluations of the set among them), then Powell (``refine_evals``); every restart's best and
    the final parameters scored on ``evaluation`` too. See the module's docstring."""
    import cma
    from scipy.optimize import minimize
    from tqdm import tqdm

    if not (isinstance(restarts, int) and restarts >= 1):
        raise TuningError(f"restarts = {restarts!r}: a whole number >= 1")
    if not (isinstance(budget, int) and budget >= 2 * restarts):
        raise TuningError(f"budget = {budget!r}: at least 2 evaluations of the tuning set per restart "
                          f"({2 * restarts} for {restarts} restarts)")
    if not (isinstance(refine_evals, int) and refine_evals >= 0):
        raise TuningError(f"refine_evals = {refine_evals!r}: a whole number >= 0 (0: no refinement)")
    if weight < 0 or not math.isfinite(weight):
        raise TuningError(f"fuel weight = {weight!r}: a finite number >= 0")
    if not tuning.cases or not evaluation.cases:
        raise TuningError("the tuning and the evaluation set each need at least one case")
    t0 = time.perf_counter()
    cache: dict[tuple, SetScore] = {}
    bar = tqdm(total=budget + refine_evals, desc=f"tune {fam.name}", unit="eval", disable=not progress)

    with SetRunner(jobs) as runner:
        def score_many(zs) -> list[SetScore]:
            todo = [z for z in dict.fromkeys(_key(z) for z in zs) if z not in cache]
            if todo:
                designs = [fam.to_design(design, fam.from_unit(np.array(z))) for z in todo]
                for z, s in zip(todo, runner.score(fam.law, designs, tuning, weight=weight)):
                    cache[z] = s
                bar.update(len(todo))
                bar.set_postfix_str(f"J {min(s.objective for s in cache.values()):.1f}")
            return [cache[_key(z)] for z in zs]

        def on_evaluation(x) -> SetScore:
            return runner.score(fam.law, [fam.to_design(design, x)], evaluation, weight=weight)[0]

        start_x = fam.check(fam.start(design))
        start_tuning = score_many([fam.to_unit(start_x)])[0]
        start_evaluation = on_evaluation(start_x)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 24]))
        done, out = 1, []
        for r in range(restarts):
            share = budget * (r + 1) // restarts - budget * r // restarts
            z0 = fam.to_unit(start_x) if r == 0 else rng.uniform(0.0, 1.0, fam.dimension)
            es = cma.CMAEvolutionStrategy(list(z0), SIGMA_START if r == 0 else SIGMA_RANDOM,
                                          {"bounds": [0.0, 1.0], "seed": int(seed) * 1000 + r + 1, "verbose": -9,
                                           "verb_log": 0, "verb_disp": 0, "maxfevals": share})
            # restart 1's best starts as the design's own parameters (cma samples around its mean, never at
            # it): no restart from the design returns worse than the design
            used, best_z, best = (0, fam.to_unit(start_x), start_tuning) if r == 0 else (0, None, None)
            while not es.stop() and used < share:
                zs = es.ask()
                zs = zs[:share - used] if used + len(zs) > share else zs
                scores = score_many(zs)
                used += len(zs)
                if len(zs) == es.popsize:
                    es.tell(zs, [s.objective for s in scores])
                for z, s in zip(zs, scores):
                    if best is None or s.objective < best.objective:
                        best_z, best = np.array(z), s
            stop = "budget" if used >= share else ", ".join(es.stop()) or "budget"
            done += used
            x = fam.from_unit(best_z)
            out.append(Restart(r + 1, "design" if r == 0 else "random", fam.from_unit(z0), x, best,
                               on_evaluation(x), used, stop))

        # Powell from the best restart on the tuning set
        best_restart = min(out, key=lambda rs: rs.tuning.objective)
        refined_x, refined = best_restart.x, best_restart.tuning
        spent = [0]
        if refine_evals > 0:
            def f(z) -> float:
                k = _key(np.clip(z, 0.0, 1.0))
                if k not in cache:
                    if spent[0] >= refine_evals:
                        return 1e30  # budget spent: refused (finite, for Powell's line search)
                    spent[0] += 1
                return score_many([np.array(k)])[0].objective

            z_best = fam.to_unit(refined_x)
            res = minimize(f, z_best, method="Powell", bounds=[(0.0, 1.0)] * fam.dimension,
                           options={"maxfev": refine_evals, "xtol": 1e-3, "ftol": 1e-4})
            z = np.clip(res.x, 0.0, 1.0)
            if _key(z) in cache and cache[_key(z)].objective < refined.objective:
                refined_x, refined = fam.from_unit(z), cache[_key(z)]
        bar.close()
        final_x, final_tuning = (refined_x, refined) if refined.objective < best_restart.tuning.objective \
            else (best_restart.x, best_restart.tuning)
        final_eval = best_restart.evaluation if final_tuning is best_restart.tuning else on_evaluation(final_x)
    return FamilyTuning(fam, start_x, start_tuning, start_evaluation, tuple(out), refined_x, refined, final_x,
                        final_tuning, final_eval, fam.to_design(design, final_x), done + spent[0], spent[0],
                        time.perf_counter() - t0, int(seed), jobs)


# ------------------------------------------------------------------------------ the report --
CONVERGENCE_FILE = "convergence_{family}.csv"


def convergence_rows(t: FamilyTuning) -> list[dict]:
    """The convergence table: the start, each restart, the refinement and the final parameters,
    with J on the tuning and the evaluation set, the evaluation set's IAE and fuel activity
    (mean per run), its failed runs, and the evaluations each spent."""
    def row(label, origin, evals, tu: SetScore, ev: SetScore | None, stop=""):
        iae = sum(ev.iae_rpm_s.values()) / len(ev.iae_rpm_s) if ev else math.nan
        fa = sum(ev.fuel_activity_mg.values()) / len(ev.fuel_activity_mg) if ev else math.nan
        return {"row": label, "start": origin, "evaluations": evals, "j_tuning": tu.objective,
                "j_evaluation": ev.objective if ev else math.nan, "iae_evaluation_rpm_s": iae,
                "fuel_activity_evaluation_mg": fa, "failed_evaluation": len(ev.failed) if ev else 0,
                "failed_tuning": len(tu.failed), "stop": stop}
    rows = [row("today", "design", 1, t.start_tuning, t.start_evaluation)]
    rows += [row(f"restart {r.index}", r.origin, r.evaluations, r.tuning, r.evaluation, r.stop) for r in t.restarts]
    refined_ev = t.final_evaluation if t.refined_tuning is t.final_tuning else None
    rows.append(row("Powell", "best restart", t.refine_evaluations, t.refined_tuning, refined_ev))
    rows.append(row("final", "", t.evaluations, t.final_tuning, t.final_evaluation))
    return rows


def format_convergence(t: FamilyTuning) -> str:
    """The convergence table and the final parameters as text (what ``dieselgov tune --family`` prints)."""
    lines = [f"{t.family.name}: CMA-ES, {len(t.restarts)} restarts, then Powell; seed {t.seed}; "
             f"{t.evaluations} evaluations of the tuning set in {t.wall_s:.0f} s ({t.jobs} worker processes)",
             f"  {'row':10s} {'start':12s} {'evals':>5s} {'J tuning':>10s} {'J evaluation':>12s} "
             f"{'IAE eval':>9s} {'FA eval':>8s} {'failed':>6s}  stop"]
    for r in convergence_rows(t):
        lines.append(f"  {r['row']:10s} {r['start']:12s} {r['evaluations']:5d} {r['j_tuning']:10.1f} "
                     f"{r['j_evaluation']:12.1f} {r['iae_evaluation_rpm_s']:9.2f} {r['fuel_activity_evaluation_mg']:8.3f} "
                     f"{r['failed_evaluation']:6d}  {r['stop']}")
    lines.append("  (J: mean over the set's engine x seed configurations of sum(IAE + w x fuel activity); "
                 "IAE, FA: mean per run of the evaluation set, r/min s and mg per firing)")
    lines.append(f"  final {t.family.name}:")
    lines += [f"    {s}" for s in t.family.describe(t.final_x)]
    lines.append("  per class on the evaluation set, IAE r/min s (fuel activity mg per firing), mean per run:")
    old, new = t.start_evaluation.by_class(), t.final_evaluation.by_class()
    for k in new:
        lines.append(f"    {k:11s} today {old[k].iae_rpm_s:8.2f} ({old[k].fuel_activity_mg:5.3f})   "
                     f"tuned {new[k].iae_rpm_s:8.2f} ({new[k].fuel_activity_mg:5.3f})   "
                     f"IAE x {new[k].iae_rpm_s / old[k].iae_rpm_s:5.3f}")
    lines.append(f"  J on the evaluation set: today {t.start_evaluation.objective:.1f}, tuned "
                 f"{t.final_evaluation.objective:.1f} ({'better' if t.better_on_evaluation else 'NOT better'})")
    return "\n".join(lines)


def write_convergence(folder, t: FamilyTuning):
    """The convergence table as CSV, ``folder/convergence_<family>.csv`` (written whole or not at
    all: :func:`hil.files.write_text`); returns its path."""
    import csv
    import io
    from pathlib import Path

    from hil.files import write_text

    rows = convergence_rows(t)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    path = Path(folder) / CONVERGENCE_FILE.format(family=t.family.name.lower().replace("-", "_"))
    write_text(path, buf.getvalue())
    return path
