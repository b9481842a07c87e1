"""The tuners' two sets of closed loops: the TUNING set a tuner sees and the EVALUATION set every
reported figure is taken on (issue 24), and the scoring of a governor on either.

A set is an explicit list of cases, each a (scenario, seed, engine) triple:

* **tuning** (:func:`tuning_set`): the tuning scenarios of :data:`hil.tuning.tune.DEFAULT_SCENARIOS`
  (first_loading, accel_decel, load_step, periodic_load, steady, genset_load, typetest_rejection)
  × the seeds :data:`TUNING_SEEDS` × the engines ``nominal`` (``plant/engine.toml``) and
  :data:`TUNING_ENGINES` engines drawn from the campaign's engine spread
  (``campaigns/sea_and_engine.toml``, its ``[engine]`` table) with :data:`TUNING_ENGINE_SEED`;
* **evaluation** (:func:`evaluation_set`): the same scenarios plus two seas, ``heavy_sea``
  (periodic_load at ±30 % rated torque, 4 s period: the campaign's worst amplitude) and
  ``campaign_sea`` (one sea state drawn from the campaign's sea spread with
  :data:`EVALUATION_ENGINE_SEED`), × the seeds :data:`EVALUATION_SEEDS` × the engines ``nominal``,
  :data:`EVALUATION_ENGINES` drawn from the campaign's spread with :data:`EVALUATION_ENGINE_SEED`,
  ``aged`` (``hil/tuning/engines.toml``: friction kf1 ×1.3, combustion kt4 −3 %, inertia +10 %)
  and ``noisy`` (the crank pickup's tooth jitter at the high end of the campaign's spread).

No triple is in both (the seeds differ; so do the drawn engines), and no evaluation figure feeds a
tuner's choice. A governor (any registry law, float transport: :func:`hil.study.runs.simulate`) is
scored on a set by :func:`score_designs` / :func:`score_set`: each case's IAE, fuel activity and
cost as the PID tuner scores a run (:func:`hil.tuning.tune.run_cost`), J the mean over the set's
(engine, seed) configurations of the summed cost of its scenarios (so that J of one configuration
is the project's J of old: 387.6 for PID-GS, nominal engine, seed 0), and per scenario class
(:data:`SCENARIO_CLASS`: transients, sea, steady, genset) the mean IAE and fuel activity per run.
The runs go over worker processes when ``jobs`` > 1; the figures do not depend on it.
"""

from __future__ import annotations

import math
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.design import Design
from plant.params import EngineParams, ParameterError, load_engine_params, params_from_dict, to_dict
from plant.scenarios import Scenario, scenario

from hil.tuning.tune import DEFAULT_SCENARIOS, FUEL_WEIGHT, TuningError, run_cost, tuning_set as scenario_set

ROOT = Path(__file__).resolve().parents[2]
CAMPAIGN = ROOT / "campaigns" / "sea_and_engine.toml"  # the engine and sea spreads both sets draw from
ENGINES_FILE = Path(__file__).with_name("engines.toml")  # the aged engine
TUNING_SEEDS = (0, 1)
EVALUATION_SEEDS = (100, 101)
TUNING_ENGINE_SEED = 2400  # the campaign's spread drawn with this seed for the tuning engines ...
EVALUATION_ENGINE_SEED = 2401  # ... and with this one for the evaluation's engines and sea state
TUNING_ENGINES = 2  # engines drawn from the spread beside the nominal one
EVALUATION_ENGINES = 2
HEAVY_SEA = {"amplitude_fraction": 0.30, "period_s": 4.0}  # periodic_load's heavy sea
SCENARIO_CLASS = {"first_loading": "transients", "accel_decel": "transients", "load_step": "transients",
                  "periodic_load": "sea", "heavy_sea": "sea", "campaign_sea": "sea", "steady": "steady",
                  "genset_load": "genset", "typetest_rejection": "genset"}
CLASSES = ("transients", "sea", "steady", "genset")


@dataclass(frozen=True, order=True)
class Case:
    """One closed loop of a set: a scenario of the set (by its name there), a plant seed, an engine."""

    scenario: str
    seed: int
    engine: str

    def label(self) -> str:
        return f"{self.scenario}/seed {self.seed}/{self.engine}"


@dataclass(frozen=True)
class EvalSet:
    """A set of closed loops: its scenarios and engines by name, and the cases over them."""

    name: str
    scenarios: dict[str, Scenario]
    engines: dict[str, EngineParams]
    seeds: tuple[int, ...]
    cases: tuple[Case, ...]

    @property
    def configurations(self) -> int:
        """How many (engine, seed) pairs the cases cover (J is the mean over them)."""
        return len({(c.engine, c.seed) for c in self.cases})

    def describe(self) -> str:
        return (f"{self.name} set: {len(self.cases)} runs = {len(self.scenarios)} scenarios ({', '.join(self.scenarios)})"
                f" x seeds {', '.join(map(str, self.seeds))} x engines {', '.join(self.engines)}")


def _cross(name: str, scenarios: dict[str, Scenario], seeds, engines: dict[str, EngineParams]) -> EvalSet:
    cases = tuple(Case(s, int(seed), e) for e in engines for seed in seeds for s in scenarios)
    return EvalSet(name, scenarios, engines, tuple(int(s) for s in seeds), cases)


# The campaign's spread, drawn as hil.campaign.draws draws it (tuning sits below the campaigns in the
# layer order, hil/README.md, so the few lines of the draw are here; a test pins them to the campaign's):
# each key of a table from its own stream, numpy's SeedSequence of (master seed, variant, crc32 of
# "table.key").
def _campaign(path: Path = CAMPAIGN) -> dict:
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TuningError(f"cannot read the campaign file {path}: {exc}") from None
    for table in ("engine", "scenario"):
        if not isinstance(raw.get(table), dict):
            raise TuningError(f"{path}: no [{table}] table (the spread the tuning sets draw from)")
    return raw


def _draw(where: str, key: str, d, rng: np.random.Generator) -> float:
    """One value of the campaign's distribution ``d`` (a number, or uniform, normal, lognormal)."""
    if not isinstance(d, dict):
        return d
    kind = d.get("dist")
    if kind == "fixed":
        return d["value"]
    if kind == "uniform":
        return float(rng.uniform(d["low"], d["high"]))
    if kind == "normal":
        lo, hi = d.get("low", -math.inf), d.get("high", math.inf)
        for _ in range(1000):
            v = float(rng.normal(d["mean"], d["std"]))
            if lo <= v <= hi:
                return v
    if kind == "lognormal":
        return float(d["median"] * math.exp(d["sigma"] * rng.standard_normal()))
    raise TuningError(f"{where}: {key} = {d!r}: the tuning sets draw a number, uniform, normal or lognormal")


def _bounds(d) -> tuple[float, float]:
    """The smallest and largest value the distribution ``d`` can draw (as the campaign bounds it)."""
    if not isinstance(d, dict):
        return d, d
    if d.get("dist") == "uniform":
        return d["low"], d["high"]
    if d.get("dist") == "normal":
        return d.get("low", d["mean"] - 4 * d["std"]), d.get("high", d["mean"] + 4 * d["std"])
    if d.get("dist") == "lognormal":
        return d["median"] * math.exp(-4 * d["sigma"]), d["median"] * math.exp(4 * d["sigma"])
    return d["value"], d["value"]


def campaign_draws(table: str, seed: int, index: int, *, campaign: Path = CAMPAIGN) -> dict:
    """The draw of variant ``index`` of the campaign's ``[table]`` (``engine``; ``scenario``: its
    ``params``) with the master seed ``seed``, as ``hil.campaign.draws.variant_values`` draws it."""
    import zlib

    raw = _campaign(campaign)
    t = raw[table]["params"] if table == "scenario" else raw[table]
    group = "scenario" if table == "scenario" else table
    out = {}
    for key, d in t.items():
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), zlib.crc32(f"{group}.{key}".encode())]))
        out[key] = _draw(f"{campaign} [{table}]", key, d, rng)
    return out


def spread_engines(count: int, seed: int, *, prefix: str, base: EngineParams | None = None,
                   campaign: Path = CAMPAIGN) -> dict[str, EngineParams]:
    """``count`` engines drawn from the campaign's ``[engine]`` spread with the master seed ``seed``
    (variants 0 .. count − 1 as the campaign draws them), named ``prefix-1`` ... on ``base``
    (default the packaged engine file)."""
    base = base if base is not None else load_engine_params()
    out = {}
    for i in range(count):
        raw = to_dict(base)
        for key, v in campaign_draws("engine", seed, i, campaign=campaign).items():
            sec, _, k = key.partition(".")
            raw[sec][k] = v
        try:
            out[f"{prefix}-{i + 1}"] = params_from_dict(raw, source=f"{campaign.name} variant {i} (seed {seed})")
        except ParameterError as exc:
            raise TuningError(str(exc)) from None
    return out


def campaign_sea(seed: int, *, campaign: Path = CAMPAIGN) -> Scenario:
    """The campaign's scenario with its sea spread (amplitude, period) drawn as variant 0 of ``seed``."""
    return scenario(_campaign(campaign)["scenario"]["name"], **campaign_draws("scenario", seed, 0, campaign=campaign))


def load_engine_changes(path: Path = ENGINES_FILE, base: EngineParams | None = None) -> dict[str, EngineParams]:
    """The engines of ``path`` (``hil/tuning/engines.toml``): each table a name with ``scale``
    ("section.key" = factor on ``base``'s value) and ``set`` ("section.key" = value) and a
    ``description``; validated as the engine file is. Raises TuningError naming the entry."""
    base = base if base is not None else load_engine_params()
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TuningError(f"cannot read the engines file {path}: {exc}") from None
    out = {}
    for name, table in raw.items():
        if not isinstance(table, dict) or not set(table) <= {"description", "scale", "set"}:
            raise TuningError(f"{path}: [{name}] takes description, scale and set (tables of \"section.key\" = number)")
        d = to_dict(base)
        for kind in ("scale", "set"):
            for key, v in table.get(kind, {}).items():
                sec, _, k = key.partition(".")
                if sec not in d or k not in d[sec] or isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise TuningError(f"{path}: [{name}] {kind} {key!r} = {v!r}: a number for a \"section.key\" of "
                                      "the engine file (plant/engine.toml)")
                d[sec][k] = d[sec][k] * float(v) if kind == "scale" else float(v)
        try:
            out[name] = params_from_dict(d, source=f"{path} [{name}]")
        except ParameterError as exc:
            raise TuningError(f"{path}: [{name}]: {exc}") from None
    return out


def noisy_engine(base: EngineParams | None = None, *, campaign: Path = CAMPAIGN) -> EngineParams:
    """``base`` with the crank pickup's tooth jitter at the high end of the campaign's spread."""
    base = base if base is not None else load_engine_params()
    high = _bounds(_campaign(campaign)["engine"]["sensors.tooth_jitter_us"])[1]
    return base.replace(sensors={"tooth_jitter_us": float(high)})


def tuning_set(*, seeds=TUNING_SEEDS, spread: int = TUNING_ENGINES, scenarios=DEFAULT_SCENARIOS,
               base: EngineParams | None = None) -> EvalSet:
    """The TUNING set: ``scenarios`` × ``seeds`` × (nominal + ``spread`` engines of the campaign's
    spread drawn with :data:`TUNING_ENGINE_SEED`)."""
    base = base if base is not None else load_engine_params()
    engines = {"nominal": base, **spread_engines(spread, TUNING_ENGINE_SEED, prefix="tuning", base=base)}
    return _cross("tuning", scenario_set(scenarios), seeds, engines)


def evaluation_set(*, seeds=EVALUATION_SEEDS, spread: int = EVALUATION_ENGINES,
                   base: EngineParams | None = None) -> EvalSet:
    """The EVALUATION set (see the module's docstring): the tuning scenarios with a heavy sea and a
    sea drawn from the campaign's spread, × ``seeds`` × nominal, ``spread`` engines drawn with
    :data:`EVALUATION_ENGINE_SEED`, the aged engine and the noisy pickup."""
    base = base if base is not None else load_engine_params()
    scenarios = scenario_set(DEFAULT_SCENARIOS)
    scenarios["heavy_sea"] = scenario("periodic_load", **HEAVY_SEA)
    scenarios["campaign_sea"] = campaign_sea(EVALUATION_ENGINE_SEED)
    engines = {"nominal": base, **spread_engines(spread, EVALUATION_ENGINE_SEED, prefix="evaluation", base=base),
               **load_engine_changes(base=base), "noisy": noisy_engine(base)}
    return _cross("evaluation", scenarios, seeds, engines)


# --------------------------------------------------------------------------- the scores --
@dataclass(frozen=True)
class ClassScore:
    """One class of scenarios on a set: mean IAE (r/min s) and fuel activity (mg per firing) per run."""

    iae_rpm_s: float
    fuel_activity_mg: float
    runs: int


@dataclass(frozen=True)
class SetScore:
    """A governor scored on a set: J, each case's (IAE, fuel activity, cost), the failed cases."""

    objective: float
    iae_rpm_s: dict[Case, float]
    fuel_activity_mg: dict[Case, float]
    cost: dict[Case, float]
    failed: tuple[Case, ...]

    def by_class(self) -> dict[str, ClassScore]:
        """Per class of :data:`SCENARIO_CLASS` (in :data:`CLASSES` order, those the set has)."""
        out = {}
        for k in CLASSES:
            cs = [c for c in self.cost if SCENARIO_CLASS.get(c.scenario) == k]
            if cs:
                out[k] = ClassScore(sum(self.iae_rpm_s[c] for c in cs) / len(cs),
                                    sum(self.fuel_activity_mg[c] for c in cs) / len(cs), len(cs))
        return out

    def by_scenario(self) -> dict[str, ClassScore]:
        """Per scenario of the set: mean IAE and fuel activity over its seeds and engines."""
        out = {}
        for s in dict.fromkeys(c.scenario for c in self.cost):
            cs = [c for c in self.cost if c.scenario == s]
            out[s] = ClassScore(sum(self.iae_rpm_s[c] for c in cs) / len(cs),
                                sum(self.fuel_activity_mg[c] for c in cs) / len(cs), len(cs))
        return out


def _run_case(task) -> tuple[float, float, float, bool]:
    from hil.study.runs import simulate

    governor, design, sc, seed, params, weight = task
    c = run_cost(simulate(governor, sc, seed, design=design, params=params), params, weight)
    return c.iae_rpm_s, c.fuel_activity_mg, c.cost, c.failed


def _score(eset: EvalSet, rows) -> SetScore:
    iae, fa, cost, failed = {}, {}, {}, []
    for case, (i, f, c, bad) in zip(eset.cases, rows):
        iae[case], fa[case], cost[case] = i, f, c
        if bad:
            failed.append(case)
    return SetScore(math.fsum(cost.values()) / eset.configurations, iae, fa, cost, tuple(failed))


class SetRunner:
    """Scores designs on a set, the runs over ``jobs`` worker processes (1: in this process).

    A context manager (the pool lives until exit); the figures are the same for any ``jobs``."""

    def __init__(self, jobs: int = 1):
        if not (isinstance(jobs, int) and jobs >= 1):
            raise TuningError(f"jobs = {jobs!r}: a whole number of worker processes >= 1")
        self.jobs = jobs
        self._pool = None

    def __enter__(self) -> "SetRunner":
        if self.jobs > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.jobs)
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def score(self, governor: str, designs: list[Design], eset: EvalSet, *,
              weight: float = FUEL_WEIGHT) -> list[SetScore]:
        """Each of ``designs`` with the law ``governor`` (a registry name) on ``eset``."""
        tasks = [(governor, d, eset.scenarios[c.scenario], c.seed, eset.engines[c.engine], weight)
                 for d in designs for c in eset.cases]
        if self._pool is None:
            rows = [_run_case(t) for t in tasks]
        else:
            rows = list(self._pool.map(_run_case, tasks, chunksize=max(1, len(tasks) // (4 * self.jobs))))
        n = len(eset.cases)
        return [_score(eset, rows[i * n:(i + 1) * n]) for i in range(len(designs))]


def score_set(governor: str, design: Design, eset: EvalSet, *, weight: float = FUEL_WEIGHT,
              jobs: int = 1) -> SetScore:
    """The law ``governor`` (a registry name, e.g. ``"PID-GS"``) of ``design`` scored on ``eset``
    (float transport)."""
    from controllers.registry import ALL_NAMES

    if governor not in ALL_NAMES:
        raise TuningError(f"unknown governor {governor!r}; the registry has: {', '.join(ALL_NAMES)}")
    with SetRunner(jobs) as r:
        return r.score(governor, [design], eset, weight=weight)[0]
