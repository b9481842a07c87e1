"""The MPC tuner (``dieselgov tune --mpc``): DOLMMPC's weights, the linear observer's gains and the
horizon on the PID tuner's objective, tuning set, weight and seed (:mod:`hil.tuning.tune`), over the
nominal engine or the mean over plant variants; every evaluated design a point of the trade-off
(:mod:`hil.tuning.pareto`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from controllers.config import PAPER_PATH, load_design_params
from controllers.design import Design
from controllers.mpc import DOLMMPC
from controllers.pid import PidController, ScheduledPidController
from plant.params import EngineParams, load_engine_params
from plant.scenarios import Scenario

from hil.tuning.tune import DEFAULT_SCENARIOS, FUEL_WEIGHT, Evaluation, TuningError, evaluate, tuning_set


# ============================================================================ the MPC tuner --
#
# DOLMMPC on the same objective, tuning set, weight and seed as the PID. What is searched:
#
# * gamma_u with gamma_y fixed: K of eq (47) is (S_uᵀ S_u + (γ_u/γ_y)² I)⁻¹ S_uᵀ, so only the
#   ratio reaches the gain row (:func:`controllers.design.gain_matrix`; a test pins it). It is the
#   parameter that matters most: on the default set γ_u = 0.1 triples the paper's J (fuel activity
#   4×), 1.6 cuts it by a quarter.
# * the linear observer's k_h (h0 = k_h h: the estimate's bandwidth) and c (fhan's damping): from
#   the paper's values, k_h halved or c doubled each move J by 3–4 %. r0 (the largest tracked
#   disturbance acceleration, 2000–20000 r/min/s²: J within 0.5 %) and lambda_ (0.5 → 2: 1 %) barely
#   act on these scenarios, so they stay the paper's: two more dimensions would double a Powell
#   sweep for nothing.
# * optionally the prediction horizon p from a small grid (``horizons``), the budget shared
#   among the grid's points, each searched from the same start.
#
# All three continuous parameters in log space (each spans a decade or more). The objective may be
# the mean over plant variants (engine-file overrides, :func:`load_variants`).

MPC_BOUNDS = {"gamma_u": (0.05, 10.0), "k_h": (2.0, 60.0), "c": (0.2, 5.0)}  # log-space search
HORIZON_RANGE = (3, 40)  # p: at least the control horizon m, at most ~13 revolutions
MPC_MAX_EVALS = 60
_REFUSED = 1e30  # J of a point past the budget: finite, so that Powell's line search does no inf - inf


@dataclass(frozen=True)
class MpcParams:
    """What the MPC tuner sets: γ_u (γ_y fixed), the linear observer's k_h and c, and p."""

    gamma_u: float
    k_h: float
    c: float
    prediction_horizon: int

    @classmethod
    def of(cls, design: Design) -> "MpcParams":
        p = design.params
        return cls(p.gamma_u, p.observer_linear.k_h, p.observer_linear.c, p.prediction_horizon)

    def apply(self, design: Design) -> Design:
        """``design`` with these values in its params (validated) and its gain tables re-derived
        from the models (a ``dataclasses.replace`` copy computes its own tables)."""
        params = design.params.replace(mpc={"gamma_u": float(self.gamma_u),
                                            "prediction_horizon": int(self.prediction_horizon)},
                                       observer_linear={"k_h": float(self.k_h), "c": float(self.c)})
        return replace(design, params=params)

    def label(self) -> str:
        return f"gamma_u = {self.gamma_u:.3f}, k_h = {self.k_h:.2f}, c = {self.c:.3f}, p = {self.prediction_horizon}"


def paper_mpc_params() -> MpcParams:
    """The paper's γ_u, k_h, c and p (``controllers/design-paper.toml``): the MPC tuner's start."""
    p = load_design_params(PAPER_PATH)
    return MpcParams(p.gamma_u, p.observer_linear.k_h, p.observer_linear.c, p.prediction_horizon)


def tuned_mpc_of(other: Design, design: Design) -> MpcParams | None:
    """The MPC params ``other`` (an earlier tuned file) carries for ``design``: its :class:`MpcParams`
    where it has the same models and differs from ``design``'s params in those alone, else None.
    (The PID tuner keeps them when it rewrites the tuned file, as the MPC tuner keeps the PID gains.)"""
    if other.linear != design.linear or other.nonlinear != design.nonlinear:
        return None
    mp = MpcParams.of(other)
    if mp == MpcParams.of(design) or mp.apply(design).params.to_dict() != other.params.to_dict():
        return None
    return mp


@dataclass(frozen=True)
class Point:
    """One evaluated design on the trade-off: the IAE summed over the set, the mean fuel activity
    over its scenarios (mg per firing), J, and its label (``MpcParams`` for a searched design)."""

    label: str
    iae_rpm_s: float
    fuel_activity_mg: float
    objective: float
    params: MpcParams | None = None


def point(label: str, e: Evaluation, params: MpcParams | None = None) -> Point:
    fa = list(e.fuel_activity_mg.values())
    return Point(label, float(sum(e.iae_rpm_s.values())), float(np.mean(fa)) if fa else 0.0, e.objective, params)


def evaluate_variants(make, scenarios: dict[str, Scenario], *, design: Design, variants: dict[str, EngineParams],
                      seed: int, weight: float = FUEL_WEIGHT) -> Evaluation:
    """:func:`evaluate` on each plant variant; J and each scenario's IAE and fuel activity are the
    mean over the variants, ``failed`` names ``scenario@variant`` (bare names for one variant)."""
    if not variants:
        raise TuningError("no plant variants to evaluate on")
    evs = {name: evaluate(make, scenarios, design=design, params=p, seed=seed, weight=weight)
           for name, p in variants.items()}
    if len(evs) == 1:
        return next(iter(evs.values()))
    n = len(evs)
    iae = {s: sum(e.iae_rpm_s[s] for e in evs.values()) / n for s in scenarios}
    fa = {s: sum(e.fuel_activity_mg[s] for e in evs.values()) / n for s in scenarios}
    failed = tuple(f"{s}@{v}" for v, e in evs.items() for s in e.failed)
    return Evaluation(sum(e.objective for e in evs.values()) / n, iae, fa, failed)


def load_variants(path, base: EngineParams) -> dict[str, EngineParams]:
    """Plant variants from a TOML file of ``[[variant]]`` tables: each a ``name`` and engine-file
    sections to override (``inertia = { engine_kg_m2 = 5.0 }``), applied to ``base`` and validated
    as the engine file is (:meth:`plant.params.EngineParams.replace`)."""
    import tomllib
    from pathlib import Path

    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TuningError(f"cannot read plant variants {path}: {exc}") from None
    tables = raw.get("variant")
    if not isinstance(tables, list) or not tables or set(raw) != {"variant"}:
        raise TuningError(f"{path}: expected one or more [[variant]] tables and nothing else")
    out: dict[str, EngineParams] = {}
    for i, t in enumerate(tables):
        name = t.get("name")
        if not isinstance(name, str) or not name or name in out:
            raise TuningError(f"{path}: variant {i + 1} needs a unique string 'name'")
        sections = {k: v for k, v in t.items() if k != "name"}
        try:
            out[name] = base.replace(**sections)
        except (ValueError, TypeError) as exc:
            raise TuningError(f"{path}: variant {name!r}: {exc}") from None
    return out


@dataclass(frozen=True)
class MpcTuneResult:
    """An MPC search: the start and the best params with their evaluations, every evaluated design
    as a point (in evaluation order), the budget used, and whether the best beats the start."""

    start: MpcParams
    start_eval: Evaluation
    params: MpcParams
    best: Evaluation
    points: tuple[Point, ...]
    evaluations: int
    wall_s: float

    @property
    def improved(self) -> bool:
        return self.best.objective < self.start_eval.objective


_MPC_KEYS = ("gamma_u", "k_h", "c")


def _check_mpc_start(start: MpcParams, horizons) -> None:
    for k in _MPC_KEYS:
        lo, hi = MPC_BOUNDS[k]
        v = getattr(start, k)
        if not (lo <= v <= hi):
            raise TuningError(f"start {k} = {v:g} lies outside the search bounds {MPC_BOUNDS[k]}")
    for p in horizons:
        if not (isinstance(p, int) and HORIZON_RANGE[0] <= p <= HORIZON_RANGE[1]):
            raise TuningError(f"prediction horizon {p!r}: an integer in {HORIZON_RANGE}")


def tune_mpc(design: Design, scenarios: dict[str, Scenario], *, start: MpcParams | None = None,
             variants: dict[str, EngineParams] | None = None, seed: int = 0, weight: float = FUEL_WEIGHT,
             horizons: tuple[int, ...] | None = None, max_evals: int = MPC_MAX_EVALS, progress: bool = True,
             desc: str = "tune DOLMMPC") -> MpcTuneResult:
    """Powell over log γ_u, log k_h, log c of DOLMMPC, within :data:`MPC_BOUNDS`, from ``start``
    (default: the design's), for each prediction horizon of ``horizons`` (default:
    the start's; shortest first, each searched from the best found so far), at most ``max_evals``
    evaluations of the set in all (shared among the horizons).
    J is the mean over ``variants`` (default: the nominal engine). Deterministic: the same start,
    seed, variants and budget give the same params."""
    from scipy.optimize import minimize
    from tqdm import tqdm

    if weight < 0 or not math.isfinite(weight):
        raise TuningError(f"fuel weight = {weight!r}: a finite number >= 0")
    start = start if start is not None else MpcParams.of(design)
    horizons = tuple(horizons) if horizons else (start.prediction_horizon,)
    _check_mpc_start(start, horizons)
    if max_evals < len(horizons):
        raise TuningError(f"max_evals = {max_evals}: at least one per prediction horizon ({len(horizons)})")
    variants = variants if variants is not None else {"nominal": load_engine_params()}
    bounds = [tuple(math.log(v) for v in MPC_BOUNDS[k]) for k in _MPC_KEYS]
    cache: dict[MpcParams, Evaluation] = {}
    t0 = time.perf_counter()
    bar = tqdm(total=max_evals, desc=desc, unit="eval", disable=not progress)

    def score(mp: MpcParams) -> Evaluation:
        if mp not in cache:
            d = mp.apply(design)
            cache[mp] = evaluate_variants(lambda: DOLMMPC(d), scenarios, design=d, variants=variants, seed=seed,
                                          weight=weight)
            bar.update(1)
            bar.set_postfix_str(f"J {min(e.objective for e in cache.values()):.1f}")
        return cache[mp]

    def from_x(x, p: int) -> MpcParams:
        # clipped (Powell may probe a bound) and rounded to 6 digits: exp(log v) gives v back, the file reads clean
        v = [float(f"{math.exp(min(max(float(xi), lo), hi)):.6g}") for xi, (lo, hi) in zip(x, bounds)]
        return MpcParams(v[0], v[1], v[2], p)

    first = score(start)
    for i, p in enumerate(sorted(horizons)):
        limit = max_evals * (i + 1) // len(horizons)  # this horizon's share, what earlier ones left included

        def f(x, p=p, limit=limit) -> float:
            mp = from_x(x, p)
            if mp not in cache and len(cache) >= limit:  # budget spent: the cache answers or the point is refused
                return _REFUSED
            return score(mp).objective

        # from the best so far (the start, or what the shorter horizons found) at this horizon
        here = min(cache.items(), key=lambda kv: kv[1].objective)[0]
        x0 = np.array([math.log(getattr(here, k)) for k in _MPC_KEYS])
        if len(cache) < limit:
            f(x0)  # the start at this horizon is a point too
            # xtol 0.02 in log space (2 %) and ftol 1e-3: J is flat near its optimum (k_h from 16 to 27 moves it
            # by 0.1 %), and finer line searches spend the budget there instead of on the next parameter
            minimize(f, x0, method="Powell", bounds=bounds, options={"maxfev": limit, "xtol": 2e-2, "ftol": 1e-3})
    bar.close()
    best_params, best = min(cache.items(), key=lambda kv: kv[1].objective)
    points = tuple(point(mp.label(), e, mp) for mp, e in cache.items())
    return MpcTuneResult(start, first, best_params, best, points, len(cache), time.perf_counter() - t0)


@dataclass(frozen=True)
class MpcDesignTuning:
    """``dieselgov tune --mpc``'s result: the design to write (the tuned MPC params where they beat
    the paper's, else the design's own), the search, and the reference points for the trade-off."""

    design: Design
    search: MpcTuneResult
    adopted: bool
    references: dict[str, Evaluation]  # "DOLMMPC (paper)", "PID (SIMC)", "PID-T", "PID-GS" where the design has them
    wall_s: float


def tune_mpc_design(design: Design, *, scenarios=DEFAULT_SCENARIOS, variants: dict[str, EngineParams] | None = None,
                    seed: int = 0, weight: float = FUEL_WEIGHT, horizons: tuple[int, ...] | None = None,
                    max_evals: int = MPC_MAX_EVALS, progress: bool = True) -> MpcDesignTuning:
    """Tune DOLMMPC on ``scenarios`` from the paper's params (:func:`paper_mpc_params`, whatever
    ``design`` carries, so that a tuned design retuned gives the same result); the design written
    has the tuned params where J improves on the paper's, else the paper's; score the PIDs the design
    has on the same set and variants (the trade-off's references)."""
    t0 = time.perf_counter()
    variants = variants if variants is not None else {"nominal": load_engine_params()}
    sset = tuning_set(scenarios)
    search = tune_mpc(design, sset, start=paper_mpc_params(), variants=variants, seed=seed, weight=weight,
                      horizons=horizons, max_evals=max_evals, progress=progress)
    adopted = search.improved
    new = (search.params if adopted else search.start).apply(design)
    refs = {"DOLMMPC (paper)": search.start_eval}

    def ev(make):
        return evaluate_variants(make, sset, design=design, variants=variants, seed=seed, weight=weight)

    refs["PID (SIMC)"] = ev(lambda: PidController(design.pid))
    if design.pid_tuned is not None:
        refs["PID-T"] = ev(lambda: PidController(design.pid_tuned))
    if design.pid_schedule is not None:
        refs["PID-GS"] = ev(lambda: ScheduledPidController(design.params.speeds_rpm, design.pid_schedule))
    return MpcDesignTuning(new, search, adopted, refs, time.perf_counter() - t0)
