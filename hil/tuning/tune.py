"""The PID tuner: the PID's gains optimised over closed loops of a tuning set of scenarios.

Every evaluation runs the float PID over each scenario of the set in the one loop
(:func:`hil.study.runs.simulate`: the loop's start mode and limiter, the plant seeded by ``seed``)
and scores it by

    J = Σ_scenarios ( IAE + w · fuel activity ),

IAE in r/min s over the closed-loop part (as the study's metric), fuel activity the mean
|u(k) − u(k−1)| of the applied fuel over the closed-loop firings, in mg per firing
(:func:`fuel_activity_mg`). A run that fails its verdict (lost, overspeed) scores
:data:`FAILED_PENALTY` more, so the search never settles on it.

The weight w (:data:`FUEL_WEIGHT`, r/min s per mg/firing): a governor that moves the fuel by
1 mg more per firing on average (about a third of a percent of the 330 mg range every firing,
i.e. the rack dithering the whole time) must buy it with 20 r/min s less IAE per scenario: the
IAE of holding a 1 % error at 1200 r/min for 1.7 s, about one load step's recovery. At that price
the search stops where more gain only turns the tooth noise and the firing ripple into fuel
movement (injector and rack wear, smoke at the limit) without a visible gain in speed. On the
default set the SIMC PID's activity (0.4–1.1 mg per firing) costs about a tenth of its J (71 of
695) and the tuned set's about two fifths (121 of 301): the term binds where the search ends,
which is what a weight is for; at K_p = 4 mg per r/min the idle loop limit-cycles (activity
30 mg per firing in ``first_loading``) and the term rules that out long before IAE would. w = 0 is
plain IAE.

The search is scipy's Powell (bounded, deterministic, no random numbers) over log K_p, log T_i
(and T_d if asked), from a given start, with at most ``max_evals`` closed-loop evaluations of
the set; the same start, seed and budget give the same gains.

The gain-scheduled PID (:func:`tune_schedule`) is tuned one reference speed at a time, each
speed's gains on the scenarios at that speed (:func:`local_scenarios`: a load step, sea-state
load and steady running at the speed; at idle the gearbox engagement too), each search started
from the single tuned set. Per speed rather than jointly because each set acts only near its
speed (the interpolation reaches its neighbours' ranges only on ramps) and two parameters per
search keep the budget small; the schedule is then scored on the whole tuning set beside the
single set, so the comparison is on the same objective.

The MPC tuner (:func:`tune_mpc`, :func:`tune_mpc_design`, ``dieselgov tune --mpc``) searches
DOLMMPC's γ_u and its linear observer's k_h and c (and the prediction horizon from a small grid) on
the same objective, set, weight and seed, optionally as the mean over plant variants; the design
keeps the paper's values unless the search lowers J. Every evaluated design is a point of the
trade-off IAE against fuel activity (:mod:`hil.tuning.pareto`). See the comment above
:data:`MPC_BOUNDS` for why those parameters.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from controllers.design import Design, PidGains, PidTuning
from controllers.pid import PidController, ScheduledPidController
from plant.params import EngineParams, load_engine_params
from plant.scenarios import GENSET_SPEED_RPM, Scenario, scenario

from hil.loop import metrics
from hil.loop.metrics import cycle_mean, iae_rpm_s  # the objective's IAE is the study's
from hil.loop.record import Run
from hil.study.runs import simulate
from hil.typetest.criteria import transient_pct
from hil.typetest.events import Event, event_scenario

# the tuning set: the transient and steady scenarios of the catalog (the start is open loop to
# 300 r/min and then what first_loading covers at idle) and the generator set's sudden load and
# rejection of rated load (the type test's duty, hil/typetest: a governor tuned without them
# trades the rejection's speed rise for less fuel activity: 4.4 -> 7.0 % for DOLMMPC)
DEFAULT_SCENARIOS = ("first_loading", "accel_decel", "load_step", "periodic_load", "steady", "genset_load",
                     "typetest_rejection")
# the type test's own run of the rejection of rated load (hil.typetest.events, seed and noise as the
# type test's), so that the tuner holds the rise the type test reads
TYPETEST_REJECTION = "typetest_rejection"
FUEL_WEIGHT = 20.0  # r/min s per mg/firing (see the module's docstring)
FAILED_PENALTY = 1e4  # added to J for each run that fails its verdict
# the type test's goal for the rejection of rated load (issue 13: a rise of at most 7 %): the speed
# rise of the tuning set's typetest_rejection, read as the type test reads it
# (hil.typetest.criteria.transient_pct on the cycle-mean speed), at most 6.8 %: 0.2 points of margin
# for the firmware (over the SIL bus the type test read 0.07 points less than the float run, seed 0)
# and for other seeds; past it J grows by RISE_PENALTY per % (steep but continuous, so that the
# search can walk back), and the run counts as failed
MAX_REJECTION_RISE_PCT = 6.8
RISE_PENALTY = 1000.0
# bounds of the search (mg per r/min, s): a decade around what SIMC and the loop's stability allow
KP_BOUNDS = (0.05, 20.0)
TI_BOUNDS = (0.02, 5.0)
TD_BOUNDS = (0.0, 0.1)
MAX_EVALS = 120


class TuningError(ValueError):
    """A tuning request that cannot be run (bad bounds, start outside them, unknown scenario)."""


def fuel_activity_mg(run: Run) -> float:
    """Mean |u(k) − u(k−1)| of the applied fuel over the closed-loop firings, mg per firing (the
    study's metric, :func:`hil.loop.metrics.fuel_activity_mg`; 0 without two closed-loop firings)."""
    v = metrics.fuel_activity_mg(run.u_mg, run.closed_loop)
    return 0.0 if math.isnan(v) else v


@dataclass(frozen=True)
class Evaluation:
    """One controller scored on a tuning set: J and its parts per scenario."""

    objective: float
    iae_rpm_s: dict[str, float]
    fuel_activity_mg: dict[str, float]
    failed: tuple[str, ...]  # scenarios whose run failed its verdict


@dataclass(frozen=True)
class RunCost:
    """One judged run's share of J: its IAE (r/min s), fuel activity (mg per firing), its cost
    IAE + w · fuel activity (+ :data:`FAILED_PENALTY` if it failed its verdict, + :data:`RISE_PENALTY`
    per % of a rejection rise past :data:`MAX_REJECTION_RISE_PCT`) and whether it counts as failed."""

    iae_rpm_s: float
    fuel_activity_mg: float
    cost: float
    failed: bool


def run_cost(run: Run, params: EngineParams, weight: float = FUEL_WEIGHT) -> RunCost:
    """The cost of ``run`` (on the engine ``params``) in J with the fuel weight ``weight``."""
    iae, fa = iae_rpm_s(run), fuel_activity_mg(run)
    ok = run.verdict is not None and run.verdict.passed and math.isfinite(iae)
    over = max(0.0, rejection_rise_pct(run, params) - MAX_REJECTION_RISE_PCT) if ok else 0.0
    cost = ((iae if math.isfinite(iae) else 0.0) + weight * fa + (0.0 if ok else FAILED_PENALTY)
            + RISE_PENALTY * over)
    return RunCost(iae, fa, cost, not ok or over > 0.0)


def evaluate(make, scenarios: dict[str, Scenario], *, design: Design, params: EngineParams, seed: int,
             weight: float = FUEL_WEIGHT) -> Evaluation:
    """J of the controller ``make()`` builds (a fresh one per scenario) over ``scenarios``."""
    iae, fa, failed = {}, {}, []
    total = 0.0
    for name, sc in scenarios.items():
        c = run_cost(simulate(make(), sc, seed, design=design, params=params), params, weight)
        iae[name], fa[name] = c.iae_rpm_s, c.fuel_activity_mg
        if c.failed:
            failed.append(name)
        total += c.cost
    return Evaluation(total, iae, fa, tuple(failed))


def rejection_rise_pct(run: Run, params: EngineParams) -> float:
    """The speed rise after the first electrical load rejection of ``run``'s scenario in % of rated
    speed, as the type test reads it (cycle-mean speed above the speed before); 0 without one."""
    drops = [t for t, kw in run.scenario.load.electrical_steps_kw if kw < 0]
    if not drops or run.t_s.size == 0:
        return 0.0
    return transient_pct(run.t_s, cycle_mean(run.speed_rpm), drops[0], params.rated.speed_rpm, kind="rejection")


@dataclass(frozen=True)
class TuneResult:
    """A search: the start and the best gains with their evaluations, the budget used."""

    start: PidGains
    start_eval: Evaluation
    gains: PidGains
    best: Evaluation
    evaluations: int
    wall_s: float


def _bounds(tune_td: bool):
    b = [tuple(math.log(v) for v in KP_BOUNDS), tuple(math.log(v) for v in TI_BOUNDS)]
    return b + [TD_BOUNDS] if tune_td else b


def _to_x(g: PidGains, tune_td: bool) -> np.ndarray:
    x = [math.log(g.kp), math.log(g.ti_s)] + ([g.td_s] if tune_td else [])
    return np.array(x)


def _from_x(x, base: PidGains, tune_td: bool) -> PidGains:
    clip = [min(max(float(v), lo), hi) for v, (lo, hi) in zip(x, _bounds(tune_td))]  # Powell may probe the bound itself
    return replace(base, kp=math.exp(clip[0]), ti_s=math.exp(clip[1]), td_s=clip[2] if tune_td else base.td_s)


def tune_gains(design: Design, scenarios: dict[str, Scenario], *, start: PidGains, make=None,
               params: EngineParams | None = None, seed: int = 0, weight: float = FUEL_WEIGHT,
               tune_td: bool = False, max_evals: int = MAX_EVALS, progress: bool = True,
               desc: str = "tune") -> TuneResult:
    """Powell over log K_p, log T_i (and T_d) of one PID gain set, within the bounds
    (``KP_BOUNDS``, ``TI_BOUNDS``, ``TD_BOUNDS``), from ``start``; at most ``max_evals``
    evaluations of the set. ``make(gains)`` builds the controller (default: the PID)."""
    from scipy.optimize import minimize
    from tqdm import tqdm

    params = params if params is not None else load_engine_params()
    make = make if make is not None else (lambda g: PidController(g))
    if not (KP_BOUNDS[0] <= start.kp <= KP_BOUNDS[1] and TI_BOUNDS[0] <= start.ti_s <= TI_BOUNDS[1]):
        raise TuningError(f"start Kp = {start.kp:g}, Ti = {start.ti_s:g} s lies outside the search bounds "
                          f"Kp {KP_BOUNDS}, Ti {TI_BOUNDS}")
    if max_evals < 1:
        raise TuningError(f"max_evals = {max_evals}: at least 1")
    cache: dict[tuple, Evaluation] = {}
    t0 = time.perf_counter()
    bar = tqdm(total=max_evals, desc=desc, unit="eval", disable=not progress)

    def score(g: PidGains) -> Evaluation:
        key = (g.kp, g.ti_s, g.td_s)
        if key not in cache:
            cache[key] = evaluate(lambda: make(g), scenarios, design=design, params=params, seed=seed, weight=weight)
            bar.update(1)
            best = min(cache.values(), key=lambda e: e.objective)
            bar.set_postfix_str(f"J {best.objective:.1f}")
        return cache[key]

    def f(x) -> float:
        if len(cache) >= max_evals:  # budget spent: answer from the cache or refuse the point
            g = _from_x(x, start, tune_td)
            hit = cache.get((g.kp, g.ti_s, g.td_s))
            return hit.objective if hit is not None else math.inf
        return score(_from_x(x, start, tune_td)).objective

    first = score(start)
    minimize(f, _to_x(start, tune_td), method="Powell", bounds=_bounds(tune_td),
             options={"maxfev": max_evals, "xtol": 1e-3, "ftol": 1e-4})
    bar.close()
    by_key = {k: v for k, v in cache.items()}
    (kp, ti, td), best = min(by_key.items(), key=lambda kv: kv[1].objective)
    gains = replace(start, kp=kp, ti_s=ti, td_s=td)
    return TuneResult(start, first, gains, best, len(cache), time.perf_counter() - t0)


def tuning_set(names=DEFAULT_SCENARIOS) -> dict[str, Scenario]:
    """The catalog's scenarios ``names`` with their default parameters (``typetest_rejection``: the
    type test's rejection of rated load)."""
    return {n: typetest_rejection() if n == TYPETEST_REJECTION else scenario(n) for n in names}


def typetest_rejection() -> Scenario:
    """The type test's rejection of rated load at rated speed (hil.typetest: its event and scenario)."""
    return event_scenario(Event("rejection", "rejection", 100.0, 0.0))


def local_scenarios(speed_rpm: float, *, idle_rpm: float) -> dict[str, Scenario]:
    """The scenarios that tune the scheduled gains at ``speed_rpm``: a ± load step and a sea-state
    load of half its size at that speed (propeller at half its curve), steady running on the
    propeller with load noise; at idle also the gearbox engagement (``first_loading``). Short
    variants, named by their speed. The step is the catalog's 20 % of rated torque at 1200 r/min
    and above, scaled with the propeller torque (∝ speed²) below: at idle 5 %, since a larger
    unloading drives the shaft faster than zero fuel can hold (the limiter, not the gains)."""
    v = float(speed_rpm)
    step = min(0.2, 0.2 * (v / 1200.0) ** 2)
    out = {
        f"load_step@{v:g}": scenario("load_step", speed_rpm=v, step_fraction=step, hold_s=3.0),
        f"periodic_load@{v:g}": scenario("periodic_load", speed_rpm=v, amplitude_fraction=step / 2, duration_s=12.0),
        f"steady@{v:g}": scenario("steady", speed_rpm=v, duration_s=6.0),
    }
    if v == idle_rpm:
        out["first_loading"] = scenario("first_loading", idle_rpm=v)
    if v == GENSET_SPEED_RPM:  # the generator set runs at rated speed
        out["genset_load"] = scenario("genset_load")
        out[TYPETEST_REJECTION] = typetest_rejection()
    return out


@dataclass(frozen=True)
class ScheduleResult:
    per_speed: tuple[TuneResult, ...]
    gains: tuple[PidGains, ...]
    wall_s: float


def tune_schedule(design: Design, *, start: PidGains, params: EngineParams | None = None, seed: int = 0,
                  weight: float = FUEL_WEIGHT, tune_td: bool = False, max_evals: int = MAX_EVALS // 2,
                  progress: bool = True) -> ScheduleResult:
    """One PID gain set per reference speed, each tuned on :func:`local_scenarios` at its speed
    from ``start`` (the single tuned set)."""
    t0 = time.perf_counter()
    speeds = design.params.speeds_rpm
    results = []
    for v in speeds:
        results.append(tune_gains(design, local_scenarios(v, idle_rpm=speeds[0]), start=start, params=params,
                                  seed=seed, weight=weight, tune_td=tune_td, max_evals=max_evals, progress=progress,
                                  desc=f"tune {v:g} r/min"))
    return ScheduleResult(tuple(results), tuple(r.gains for r in results), time.perf_counter() - t0)


@dataclass(frozen=True)
class DesignTuning:
    """``dieselgov tune``'s result: the new design and how each PID scores on the tuning set."""

    design: Design
    single: TuneResult
    schedule: ScheduleResult
    simc: Evaluation
    tuned: Evaluation
    scheduled: Evaluation
    wall_s: float


def tune_design(design: Design, *, scenarios=DEFAULT_SCENARIOS, params: EngineParams | None = None, seed: int = 0,
                weight: float = FUEL_WEIGHT, tune_td: bool = False, max_evals: int = MAX_EVALS,
                schedule_evals: int = MAX_EVALS // 2, progress: bool = True) -> DesignTuning:
    """Tune the single PID (from the SIMC gains) on ``scenarios``, then the schedule (from the tuned
    set, per speed), score both on ``scenarios``; the design returned carries ``pid_tuned``,
    ``pid_schedule`` and ``pid_tuning`` (the rest of ``design`` unchanged)."""
    if weight < 0 or not math.isfinite(weight):
        raise TuningError(f"fuel weight = {weight!r}: a finite number >= 0")
    t0 = time.perf_counter()
    params = params if params is not None else load_engine_params()
    sset = tuning_set(scenarios)
    single = tune_gains(design, sset, start=design.pid, params=params, seed=seed, weight=weight, tune_td=tune_td,
                        max_evals=max_evals, progress=progress, desc="tune PID-T")
    sched = tune_schedule(design, start=single.gains, params=params, seed=seed, weight=weight, tune_td=tune_td,
                          max_evals=schedule_evals, progress=progress)
    speeds = design.params.speeds_rpm
    scheduled = evaluate(lambda: ScheduledPidController(speeds, sched.gains), sset, design=design, params=params,
                         seed=seed, weight=weight)
    tuning = PidTuning(fuel_weight=float(weight), seed=int(seed), scenarios=tuple(scenarios),
                       objective_simc=single.start_eval.objective, objective_tuned=single.best.objective,
                       objective_schedule=scheduled.objective)
    new = replace(design, pid_tuned=single.gains, pid_schedule=sched.gains, pid_tuning=tuning)
    return DesignTuning(new, single, sched, single.start_eval, single.best, scheduled, time.perf_counter() - t0)
