"""The campaign file: which governors, over which spread of engines, designs, seas and faults.

A campaign is ``runs`` *variants* (each one engine, design, scenario and fault draw), every variant
run by every governor of ``governors`` (a paired comparison: both governors meet the same engine,
sea and noise seed). Every value of the spread is a distribution or a grid over a key of
``plant/engine.toml`` (``[engine]``, ``"section.key"``), of ``controllers/design.toml``
(``[design]``), a firmware calibration value by name (``[calibration]``, ``cal.pid_kp``), a
parameter of the scenario (``[scenario.params]``), a bus fault or effect (``[faults]``,
``[effects]``, SIL transport). A value is one of::

    1.5                                          # fixed (a number, a boolean or a string)
    {dist = "fixed", value = 1.5}
    {dist = "uniform", low = 5.0, high = 7.0}
    {dist = "normal", mean = 6.0, std = 0.3}     # optional low/high: truncated by redrawing
    {dist = "lognormal", median = 6.0, sigma = 0.05}
    {dist = "choice", values = [0.1, 0.2], weights = [3, 1]}
    {dist = "grid", values = [1, 2, 3]}          # variant i walks the grids' full factorial

Every key is validated on load (:func:`load_spec`): an unknown key, a malformed distribution, an
engine value its range refuses (:func:`plant.params.params_from_dict` on the low and high ends), a
fault or effect its bench check refuses (:class:`hil.sil.effects.Faults`, ``Effects``), a design
file that is missing or broken is a :class:`CampaignError` naming it. The distributions and their
draws are :mod:`hil.campaign.draws` (re-exported here).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from codegen.calrows import firmware_design_keys
from controllers.config import DesignError, design_from_dict, load_design_params
from controllers.registry import ALL_NAMES
from plant.params import ParameterError, load_engine_params, params_from_dict, to_dict
from plant.scenarios import ScenarioError, scenario

from hil.loop.transport import TRANSPORTS, TransportError, check_governor
from hil.sil.effects import BenchConfigError, Effects, Faults
from hil.typetest.events import Event
from hil.typetest.limits import TypeTestError, load_classes

from hil.campaign.draws import (DISTRIBUTIONS, CampaignError, Dist, _fail, _is_number, parse_dist,  # noqa: F401
                                parse_run_id, run_id, run_seed, variant_values)

CAMPAIGN_KEYS = {"name", "runs", "seed", "governors", "transport", "batch_size", "keep_traces", "fail_runs",
                 "design_file"}
TOP_KEYS = {"campaign", "scenario", "engine", "design", "calibration", "faults", "effects", "typetest", "criteria"}
SCENARIO_KEYS = {"name", "params"}
TYPETEST_KEYS = {"class", "events"}
EVENT_KEYS = {"name", "kind", "initial_pct", "final_pct", "t_event_s", "duration_s"}
CRITERION_KEYS = {"max", "min"}
FAULT_KEYS = ("frame_loss", "corrupt", "command_delay_s", "missing_tooth_every", "extra_tooth_every", "cam_loss",
              "cam_fails_at_s")
EFFECT_KEYS = ("latency_s", "jitter_s", "timer_quantum_us", "tooth_noise_us")
# what a fault or effect key takes besides numbers (hil.sil.effects.Faults, Effects)
BENCH_TYPES = {"cam_loss": "bool", "missing_tooth_every": "int", "extra_tooth_every": "int", "timer_quantum_us": "int"}

# design keys that a firmware governor takes as calibration values of its working page (the rest
# change the identification or the generated tables: a new design, `dieselgov identify`, and a build)
FIRMWARE_DESIGN_KEYS = firmware_design_keys()  # the design keys its writable rows read (codegen/calrows.py)
# design keys a float governor takes without a new identification (its gains are computed from
# the models and these when it is made)
FLOAT_REFUSED_SECTIONS = ("identification", "timing")
FLOAT_REFUSED_KEYS = ("reference.speeds_rpm", "mpc.input_delay_steps", "pid.tau_c_factor", "pid.tf_s")


@dataclass(frozen=True)
class TypeTestSpec:
    cls: str
    events: tuple[Any, ...]  # hil.typetest.events.Event


@dataclass(frozen=True)
class Criterion:
    metric: str
    max: float | None
    min: float | None


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file (see the module's docstring)."""

    name: str
    runs: int
    seed: int
    governors: tuple[str, ...]
    transport: str
    scenario: str
    batch_size: int | None
    keep_traces: bool
    fail_runs: tuple[int, ...]
    design_file: str | None
    dists: dict[str, dict[str, Dist]]  # group ("scenario", "engine", "design", "calibration", "faults", "effects") -> key -> Dist
    typetest: TypeTestSpec | None
    criteria: tuple[Criterion, ...]
    source: str = "<dict>"
    raw: dict[str, Any] = field(default_factory=dict, compare=False)
    text: str = field(default="", compare=False)  # the campaign file as read (hil.campaign.execute.prepare)

    @property
    def varied(self) -> list[str]:
        """The columns of the parameters that vary (``group.key``), in file order."""
        return [f"{g}.{k}" for g, ds in self.dists.items() for k, d in ds.items() if d.varied]

    def run_ids(self) -> list[str]:
        return [run_id(i, g) for i in range(self.runs) for g in self.governors]


# --------------------------------------------------------------------------- validation --
def _only(source: str, where: str, table: Any, allowed: set[str] | tuple[str, ...]) -> dict:
    if not isinstance(table, dict):
        raise _fail(source, f"[{where}] must be a table, got {type(table).__name__}")
    extra = sorted(set(table) - set(allowed))
    if extra:
        raise _fail(source, f"[{where}] has unknown key(s) {', '.join(extra)}; allowed: {', '.join(sorted(allowed))}")
    return table


def _dists(source: str, group: str, table: Any) -> dict[str, Dist]:
    if table is None:
        return {}
    if not isinstance(table, dict):
        raise _fail(source, f"[{group}] must be a table")
    return {k: parse_dist(source, f"{group}.{k}", v) for k, v in table.items()}


def _check_bounds(source: str, table: str, key: str, d: Dist, base: dict, load, error: type) -> None:
    """Every value ``d`` can draw at its ends, put into ``base`` (a parameter file as a dict) at
    ``key``, passes the file's own check (``load(raw, source=...)`` raising ``error``)."""
    sec, _, name = key.partition(".")
    for v in d.bounds():
        raw = {s: dict(t) for s, t in base.items()}
        raw[sec][name] = v
        try:
            load(raw, source=f"[{table}] {key}")
        except error as exc:
            raise _fail(source, f"{exc} (a value its {d.kind} distribution can draw)") from None


def _check_engine(source: str, ds: dict[str, Dist]) -> None:
    """Every engine key exists and every bound of its distribution passes the engine file's check."""
    base = to_dict(load_engine_params())
    for key, d in ds.items():
        sec, _, name = key.partition(".")
        if sec not in base or name not in base[sec]:
            known = ", ".join(f"{s}.{k}" for s in base for k in base[s]) if sec in base else ", ".join(base)
            raise _fail(source, f"[engine] key {key!r} is not a key of plant/engine.toml (\"section.key\"); "
                        f"known: {known}")
        _check_bounds(source, "engine", key, d, base, params_from_dict, ParameterError)


def _check_design(source: str, ds: dict[str, Dist], transport: str) -> None:
    base = load_design_params().to_dict()
    for key, d in ds.items():
        sec, _, name = key.partition(".")
        if sec not in base or name not in base[sec]:
            known = ", ".join(f"{s}.{k}" for s in base for k in base[s])
            raise _fail(source, f"[design] key {key!r} is not a key of controllers/design.toml; known: {known}")
        if sec == "verdict":
            raise _fail(source, f"[design] {key} is a limit of the verdict, not of the governor: every run of a campaign "
                        "is judged by controllers/design.toml's [verdict] (a campaign compares governors by one "
                        "yardstick); vary the governor's keys, or compare a criterion in [criteria]")
        if transport == "float":
            if sec == "pid_window":  # a drawn value would lose to the design's window of record: refused, not ignored
                raise _fail(source, f"[design] {key}: PID-W runs on the window of record the design carries "
                            "(controllers/pid_gains.toml [pid_window], attached by `dieselgov identify`), not on "
                            "design.toml's; a campaign cannot vary it yet: identify with another gains file instead")
            if sec in FLOAT_REFUSED_SECTIONS or key in FLOAT_REFUSED_KEYS:
                raise _fail(source, f"[design] {key} changes the identification (a new `dieselgov identify`): a "
                            f"campaign cannot vary it; the float governors take every other key")
        elif key not in FIRMWARE_DESIGN_KEYS:
            raise _fail(source, f"[design] {key}: a firmware governor ({transport}) takes only the design keys that are "
                        f"calibration values of its working page: {', '.join(FIRMWARE_DESIGN_KEYS)} (the others need a "
                        "new design and build: `dieselgov identify`, `make build`); or vary a calibration value by "
                        "name in [calibration]")
        _check_bounds(source, "design", key, d, base, design_from_dict, DesignError)


def _check_calibration(source: str, design: dict[str, Dist], cal: dict[str, Dist],
                       engine: dict[str, Dist] | None = None) -> None:
    """Every bound of a firmware governor's design, engine and calibration values inside the write
    range of its calibration value (the range that keeps the firmware's proofs)."""
    from hil.campaign.runner import check_calibration_name, design_calibration, to_raw  # runner imports this module

    for key, d in cal.items():
        check_calibration_name(key)
        for v in d.bounds():
            if not _is_number(v):
                raise _fail(source, f"[calibration] {key}: {v!r} is not a number")
            try:
                to_raw(key, v)
            except CampaignError as exc:
                raise _fail(source, f"[calibration] {exc} (a value its {d.kind} distribution can draw)") from None
    for key, d in design.items():
        for v in d.bounds():
            try:
                for name, x in design_calibration({key: v}).items():
                    to_raw(name, x, quantised=True)
            except CampaignError as exc:
                raise _fail(source, f"[design] {key} = {v:g}: {exc} (a value its {d.kind} distribution can draw)") from None
    for key, d in (engine or {}).items():  # an engine key a writable row reads (codegen/calrows.py)
        for v in d.bounds():
            try:
                for name, x in design_calibration({}, {key: v}).items():
                    to_raw(name, x, quantised=True)
            except CampaignError as exc:
                raise _fail(source, f"[engine] {key} = {v:g}: {exc} (a value its {d.kind} distribution can draw; the "
                            "firmware's calibration follows it)") from None


def _check_bench(source: str, group: str, ds: dict[str, Dist]) -> None:
    """Every value a fault or effect can draw is of its key's type and passes the bench's own check
    (:class:`hil.sil.effects.Faults`, ``Effects``) at the ends of its distribution."""
    make = Faults if group == "faults" else Effects
    for key, d in ds.items():
        want, got = BENCH_TYPES.get(key, "float"), d.value_type
        if want == "bool" and got != "bool":
            raise _fail(source, f"[{group}] {group}.{key} = {d.bounds()!r}: true or false")
        if want == "int" and got != "int":
            raise _fail(source, f"[{group}] {group}.{key} takes whole numbers: a fixed value, or a choice or grid of "
                        f"them (a {d.kind} distribution draws {got} values)")
        if want == "float" and got not in ("int", "float"):
            raise _fail(source, f"[{group}] {group}.{key} = {d.bounds()!r}: a number")
        for v in d.bounds():
            try:
                make(**{key: v})
            except BenchConfigError as exc:
                raise _fail(source, f"[{group}] {group}.{exc} (a value its {d.kind} distribution can draw)") from None


def _check_design_file(source: str, path: Any, transport: str) -> None:
    """The float governors' design file exists and loads; the firmware governors run the design the
    firmware was built from, so another transport refuses the key (it was ignored)."""
    if path is None:
        return
    if not isinstance(path, str) or not path:
        raise _fail(source, "campaign.design_file must be a path (the float governors' design)")
    if transport != "float":
        raise _fail(source, f"campaign.design_file is read by the float transport only; the {transport} transport runs "
                    "the firmware built from build/design/design.json (drop the key, or transport = \"float\")")
    if not Path(path).is_file():
        raise _fail(source, f"campaign.design_file = {path!r}: no such file (relative paths are from the folder the "
                    "campaign runs in); make one with `dieselgov identify --out FILE`")

    from hil.campaign.runner import _design  # runner imports this module at its top

    try:
        _design(path)
    except (DesignError, OSError, ValueError) as exc:
        raise _fail(source, f"campaign.design_file = {path!r}: {exc}") from None


def _typetest(source: str, raw: Any) -> TypeTestSpec | None:
    if raw is None:
        return None

    t = _only(source, "typetest", raw, TYPETEST_KEYS)
    classes = load_classes()
    cls = t.get("class", "G2")
    if cls not in classes:
        raise _fail(source, f"typetest.class = {cls!r}; allowed: {', '.join(classes)}")
    events = t.get("events")
    if not isinstance(events, list) or not events:
        raise _fail(source, "typetest.events must be a non-empty list of tables (name, kind, initial_pct, final_pct, "
                    "optional t_event_s, duration_s)")
    out = []
    for i, e in enumerate(events):
        e = _only(source, f"typetest.events[{i}]", e, EVENT_KEYS)
        try:
            out.append(Event(**e))
        except (TypeError, TypeTestError) as exc:
            raise _fail(source, f"typetest.events[{i}]: {exc}") from None
    names = [e.name for e in out]
    if len(set(names)) != len(names):
        raise _fail(source, f"typetest.events: names must differ, got {names}")
    return TypeTestSpec(cls, tuple(out))


def spec_from_dict(raw: Any, *, source: str = "<dict>") -> CampaignSpec:
    """A validated :class:`CampaignSpec` from a parsed campaign file."""
    if not isinstance(raw, dict):
        raise _fail(source, "expected a TOML document of tables")
    _only(source, "the file", raw, TOP_KEYS)
    c = _campaign_table(source, raw)
    transport, govs = c["transport"], c["governors"]
    sc_name, dists = _spread(source, raw, transport, govs)
    typetest = _typetest(source, raw.get("typetest"))
    spec = CampaignSpec(c["name"], c["runs"], c["seed"], tuple(govs), transport, sc_name, c["batch"], c["keep"],
                        tuple(sorted(set(c["fail_runs"]))), c["design_file"], dists, typetest, _criteria(source, raw),
                        source, raw)
    _check_grid(spec)
    return spec


def _campaign_table(source: str, raw: dict) -> dict[str, Any]:
    """The ``[campaign]`` table checked: its values by name."""
    c = _only(source, "campaign", raw.get("campaign", {}), CAMPAIGN_KEYS)
    runs = c.get("runs")
    if not isinstance(runs, int) or isinstance(runs, bool) or not 1 <= runs <= 10_000_000:
        raise _fail(source, f"campaign.runs = {runs!r}: the number of variants, an integer in [1, 1e7]")
    seed = c.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _fail(source, f"campaign.seed = {seed!r}: the master seed, an integer >= 0")
    transport = c.get("transport", "direct")
    if transport not in TRANSPORTS:
        raise _fail(source, f"campaign.transport = {transport!r}; allowed: {', '.join(TRANSPORTS)}")
    govs = c.get("governors")
    if not isinstance(govs, list) or not govs or not all(isinstance(g, str) for g in govs) or len(set(govs)) != len(govs):
        raise _fail(source, "campaign.governors must be a non-empty list of distinct controller names")
    for g in govs:
        if g not in ALL_NAMES:
            raise _fail(source, f"campaign.governors: unknown controller {g!r}; known: {', '.join(ALL_NAMES)}")
        try:
            check_governor(transport, g)
        except TransportError as exc:
            raise _fail(source, f"campaign.governors: {exc}") from None
    batch = c.get("batch_size")
    if batch is not None and (not isinstance(batch, int) or isinstance(batch, bool) or not 1 <= batch <= 10_000):
        raise _fail(source, f"campaign.batch_size = {batch!r}: runs per task, an integer in [1, 10000]")
    keep = c.get("keep_traces", False)
    if not isinstance(keep, bool):
        raise _fail(source, f"campaign.keep_traces = {keep!r} must be true or false")
    fail_runs = c.get("fail_runs", [])
    if not isinstance(fail_runs, list) or not all(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < runs
                                                   for i in fail_runs):
        raise _fail(source, f"campaign.fail_runs = {fail_runs!r}: variant indices in [0, {runs - 1}] that fail on "
                    "purpose (the error path of the campaign)")
    design_file = c.get("design_file")
    _check_design_file(source, design_file, transport)
    name = c.get("name", Path(source).stem if source != "<dict>" else "campaign")
    if not isinstance(name, str) or not name:
        raise _fail(source, "campaign.name must be a non-empty string")
    return {"name": name, "runs": runs, "seed": seed, "governors": govs, "transport": transport, "batch": batch,
            "keep": keep, "fail_runs": fail_runs, "design_file": design_file}


def _spread(source: str, raw: dict, transport: str, govs: list[str]) -> tuple[str, dict[str, dict[str, Dist]]]:
    """The scenario's name and the distributions of every group (scenario, engine, design, calibration, faults, effects), each
    checked at the ends of its distribution."""
    s = _only(source, "scenario", raw.get("scenario", {}), SCENARIO_KEYS)
    sc_name = s.get("name", "periodic_load")
    dists = {"scenario": _dists(source, "scenario.params", s.get("params", {}))}
    try:  # every bound of every parameter makes a scenario
        scenario(sc_name, **{k: d.bounds()[0] for k, d in dists["scenario"].items()})
        for k, d in dists["scenario"].items():
            for v in d.bounds():
                scenario(sc_name, **{**{k2: d2.bounds()[0] for k2, d2 in dists["scenario"].items()}, k: v})
    except (ScenarioError, ValueError, TypeError) as exc:
        raise _fail(source, f"[scenario] {exc}") from None
    dists["engine"] = _dists(source, "engine", raw.get("engine"))
    _check_engine(source, dists["engine"])
    dists["design"] = _dists(source, "design", raw.get("design"))
    _check_design(source, dists["design"], transport)
    if "mpc.gamma_u" in dists["design"] or "mpc.gamma_y" in dists["design"]:
        if transport != "float" and "DOLMMPC" in govs:
            raise _fail(source, "[design] mpc.gamma_u / gamma_y: in the firmware only DOLMPC computes with the weights "
                        "(gu2_q20); DOLMMPC's gain rows are made from them by `dieselgov identify` (vary "
                        "calibration t<speed>.k rows instead, or use the float transport)")
    dists["calibration"] = _dists(source, "calibration", raw.get("calibration"))
    if dists["calibration"] and transport == "float":
        raise _fail(source, "[calibration] is the firmware's working page: the float transport has none (use [design])")
    for group, keys in (("faults", FAULT_KEYS), ("effects", EFFECT_KEYS)):
        table = raw.get(group)
        if table is not None:
            _only(source, group, table, keys)
            if transport != "sil":
                raise _fail(source, f"[{group}] needs the bus: campaign.transport = \"sil\"")
        dists[group] = _dists(source, group, table)
        _check_bench(source, group, dists[group])
    if transport != "float":
        _check_calibration(source, dists["design"], dists["calibration"], dists["engine"])
    return sc_name, dists


def _criteria(source: str, raw: dict) -> tuple[Criterion, ...]:
    """The ``[criteria]`` table: a max and/or min per metric."""
    crit = []
    for metric, lim in _only(source, "criteria", raw.get("criteria", {}), METRICS).items():
        lim = _only(source, f"criteria.{metric}", lim, CRITERION_KEYS)
        if not lim or not all(_is_number(v) for v in lim.values()):
            raise _fail(source, f"criteria.{metric}: give max and/or min, numbers")
        crit.append(Criterion(metric, lim.get("max"), lim.get("min")))
    return tuple(crit)

# the metrics of a run (hil.loop.metrics.Metrics less its wall-clock compute times, which no
# replay reproduces)
METRICS = ("iae_rpm_s", "overshoot_pct", "settling_s", "max_dev_rpm", "recovery_s", "fluct_std_rpm", "fluct_p2p_rpm",
           "fuel_g", "fuel_activity_mg", "max_transient_pct", "at_limit_pct")


def _check_grid(spec: CampaignSpec) -> None:
    n = math.prod(len(d.args["values"]) for ds in spec.dists.values() for d in ds.values() if d.kind == "grid")
    if n > 1 and spec.runs % n:
        raise _fail(spec.source, f"campaign.runs = {spec.runs} is not a multiple of the grids' {n} combinations")


def with_runs(spec: CampaignSpec, runs: int) -> CampaignSpec:
    """The same campaign with ``runs`` variants (``dieselgov campaign --runs``), validated again.
    The first variants are the same as the original's: each draw depends on its index only."""
    raw = {**spec.raw, "campaign": {**spec.raw.get("campaign", {}), "runs": runs}}
    return spec_from_dict(raw, source=spec.source)


def load_spec(path: str | Path) -> CampaignSpec:
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CampaignError(f"cannot read campaign file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CampaignError(f"{path}: not a UTF-8 text file; a campaign file is TOML (campaigns/*.toml)") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from None
    return spec_from_dict(raw, source=str(path))
