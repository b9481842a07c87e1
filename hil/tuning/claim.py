"""The claim of issue 24, measured: a predictive governor against the best tuned PID on the
EVALUATION set (:func:`hil.tuning.sets.evaluation_set`), scenario by scenario and on the aged
engine alone (``python -m hil.tuning.claim``, ``make claim``).

Every entry is a (label, registry law, design file) triple run over every case of the set (float
transport). Per scenario each entry's mean IAE (r/min s) and fuel activity (mg per firing) over
its seeds and engines; on ``steady`` also the fluctuation std (r/min). The *best PID* of a scenario
is the PID entry (PID-GS, PID-W...) with the lowest IAE there; every other entry is given as ratios
to it, and the goal of the issue is checked: IAE ≤ 0.7 × the best PID's at a fuel activity no
higher (steady: fluctuation std and fuel activity no higher). ``start``, which no PID sets the pace
of, is checked against the limiter's bound (:func:`hil.study.bound.limiter_bound`): within 5 %.

Where the goal is missed, what bounds it (:func:`bounds_table`): on the scenarios with discrete events
the limiter's bounds, the oracle one (the limit governor acts at the event) and the causal one (it
acts once the load shows in the error), each as the lowest IAE ratio to the best PID any governor can
reach; and on every scenario the share of each governor's IAE accrued at the limit.
"""

from __future__ import annotations

import argparse
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from hil.tuning import sets

IAE_GOAL = 0.7  # the candidate's IAE over the best PID's
START_GOAL = 1.05  # start's IAE over the limiter's bound
PIDS = ("PID-GS", "PID-W", "PID-T", "PID")


@dataclass(frozen=True)
class Entry:
    """A governor of the comparison: its label in the tables, its registry law, its design file."""

    label: str
    governor: str
    design: Path


@lru_cache(maxsize=8)
def _design(path: Path):
    """A design file read once per process (every case of an entry runs the same one)."""
    from controllers.design_file import load_design

    return load_design(path)


def _case(task) -> tuple[float, float, float, bool, float]:
    from hil.loop.metrics import compute
    from hil.study.bound import limited_share
    from hil.study.runs import simulate

    governor, design_path, sc, seed, params = task
    run = simulate(governor, sc, seed, design=_design(design_path), params=params)
    c = sets.run_cost(run, params)
    return c.iae_rpm_s, c.fuel_activity_mg, compute(run).fluct_std_rpm, c.failed, limited_share(run)


def measure(entries: list[Entry], eset, jobs: int = 2) -> dict[str, dict[tuple, tuple]]:
    """{label: {(scenario, engine, seed): (IAE, fuel activity, fluct std, failed, share of the IAE at the
    limit (:func:`hil.study.bound.limited_share`))}}."""
    tasks = [(e.governor, e.design, eset.scenarios[c.scenario], c.seed, eset.engines[c.engine])
             for e in entries for c in eset.cases]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        rows = list(pool.map(_case, tasks, chunksize=4))
    n = len(eset.cases)
    return {e.label: {(c.scenario, c.engine, c.seed): rows[i * n + k] for k, c in enumerate(eset.cases)}
            for i, e in enumerate(entries)}


def _mean(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return math.fsum(xs) / len(xs) if xs else math.nan


def summary(results: dict, entries: list[Entry], *, engine: str | None = None) -> dict[str, dict[str, tuple]]:
    """{scenario: {label: (IAE, fuel activity, fluct std, failed runs, share at the limit)}} (``engine``:
    that engine only; the share NaN where the results do not carry it)."""
    out: dict[str, dict[str, tuple]] = {}
    for e in entries:
        groups: dict[str, list] = {}
        for (sc, eng, _), r in results[e.label].items():
            if engine is None or eng == engine:
                groups.setdefault(sc, []).append(r)
        for sc, rows in groups.items():
            out.setdefault(sc, {})[e.label] = (_mean(r[0] for r in rows), _mean(r[1] for r in rows),
                                               _mean(r[2] for r in rows), sum(bool(r[3]) for r in rows),
                                               _mean(r[4] for r in rows if len(r) > 4))
    return out


def table(summ: dict, entries: list[Entry]) -> str:
    """Markdown: per scenario, each entry's IAE / fuel activity (steady: / fluct std) and, for a
    non-PID entry, its ratios to the scenario's best PID and whether the goal holds."""
    pids = [e.label for e in entries if e.governor in PIDS]
    lines = ["| scenario | governor | IAE r/min s | fuel activity mg | fluct std r/min | failed | vs best PID: IAE | fuel | goal |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for sc, row in summ.items():
        best = min(pids, key=lambda p: row[p][0]) if pids else None
        for e in entries:
            iae, fa, fl, bad = row[e.label][:4]
            ratio = fuel = goal = ""
            if best is not None and e.governor not in PIDS:
                b = row[best]
                ratio, fuel = f"{iae / b[0]:.2f}", f"{fa / b[1]:.2f}"
                if sc == "steady":
                    ok = fl <= b[2] and fa <= b[1]
                else:
                    ok = iae <= IAE_GOAL * b[0] and fa <= b[1]
                goal = "met" if ok else "missed"
            name = f"**{e.label}** (best PID)" if e.label == best else e.label
            lines.append(f"| {sc} | {name} | {iae:.1f} | {fa:.2f} | {fl:.2f} | {bad} | {ratio} | {fuel} | {goal} |")
    return "\n".join(lines)


BOUND_SCENARIOS = ("first_loading", "accel_decel", "load_step")  # the goal's scenarios with discrete events


def _bound_case(task) -> tuple[float, float, float, float]:
    """(oracle bound, causal bound, the oracle limit governor's whole-run IAE, the causal one's), r/min s."""
    from hil.study.bound import limiter_bound

    design_path, sc, seed, params = task
    b = [limiter_bound(sc, seed, design=_design(design_path), params=params, causal=c) for c in (False, True)]
    return (b[0].bound_iae_rpm_s, b[1].bound_iae_rpm_s,
            sets.run_cost(b[0].run, params).iae_rpm_s, sets.run_cost(b[1].run, params).iae_rpm_s)


def measure_bounds(design: Path, eset, jobs: int = 2) -> dict[str, tuple[float, float, float, float]]:
    """Per scenario of :data:`BOUND_SCENARIOS` in ``eset``, the means over its cases of
    :func:`_bound_case`'s four figures (the limit governor's inner law DOLMMPC of ``design``)."""
    cases = [c for c in eset.cases if c.scenario in BOUND_SCENARIOS]
    tasks = [(design, eset.scenarios[c.scenario], c.seed, eset.engines[c.engine]) for c in cases]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        rows = list(pool.map(_bound_case, tasks, chunksize=2))
    out: dict[str, tuple] = {}
    for sc in BOUND_SCENARIOS:
        mine = [r for c, r in zip(cases, rows) if c.scenario == sc]
        if mine:
            out[sc] = tuple(_mean(r[i] for r in mine) for i in range(4))
    return out


def bounds_table(summ: dict, bounds: dict, entries: list[Entry], eventless: frozenset[str] = frozenset()) -> str:
    """Markdown: what bounds the goal, per scenario. The limiter's bounds (oracle and causal, each
    over the best PID's IAE: the lowest ratio any governor can reach, under the causal bound's
    assumption for the second), the limit governors' whole runs, and the share of each entry's IAE
    accrued at the limit (no authority left in the direction needed). ``eventless``: the scenarios
    without a discrete event (no bound exists for them here); the others not in ``bounds`` are not
    goal scenarios (not computed)."""
    pids = [e.label for e in entries if e.governor in PIDS]
    others = [e.label for e in entries if e.governor not in PIDS]
    head = ("| scenario | best PID, IAE | bound, oracle (x best PID) | bound, causal (x) | limit governor's run, "
            "oracle (x) | causal (x) | goal 0.7 | " + " | ".join(f"at the limit: {x}" for x in pids + others) + " |")
    lines = [head, "| --- | --- | ---: | ---: | ---: | ---: | --- | " + " | ".join("---:" for _ in pids + others) + " |"]
    for sc, row in summ.items():
        if not pids:
            break
        best = min(pids, key=lambda p: row[p][0])
        b_iae = row[best][0]
        cells = ["–"] * 4
        verdict = "no bound (no discrete event)" if sc in eventless else "not bounded here (not a goal scenario)"
        if sc in bounds:
            cells = [f"{v:.1f} ({v / b_iae:.2f})" for v in bounds[sc]]
            oracle, causal = bounds[sc][0] / b_iae, bounds[sc][1] / b_iae
            verdict = ("excluded" if oracle > IAE_GOAL else "excluded if causal" if causal > IAE_GOAL
                       else "not excluded")
        share = [f"{row[x][4]:.2f}" if len(row[x]) > 4 and math.isfinite(row[x][4]) else "–" for x in pids + others]
        lines.append(f"| {sc} | {best} {b_iae:.1f} | " + " | ".join(cells) + f" | {verdict} | " + " | ".join(share) + " |")
    return "\n".join(lines)


def start_rows(entries: list[Entry], seeds=sets.EVALUATION_SEEDS) -> str:
    """start on the nominal and aged engines: each entry's IAE against the limiter's bound."""
    from hil.study.bound import limiter_bound
    from hil.study.runs import simulate
    from plant.scenarios import scenario

    sc = scenario("start")
    engines = sets.evaluation_set().engines
    lines = ["| engine | seed | bound r/min s | " + " | ".join(f"{e.label} (x bound)" for e in entries) + " |",
             "| --- | ---: | ---: | " + " | ".join("---:" for _ in entries) + " |"]
    for eng in ("nominal", "aged"):
        for seed in seeds:
            base = _design(entries[0].design)
            b = limiter_bound(sc, seed, design=base, params=engines[eng])
            cells = []
            for e in entries:
                run = simulate(e.governor, sc, seed, design=_design(e.design), params=engines[eng])
                iae = sets.run_cost(run, engines[eng]).iae_rpm_s
                cells.append(f"{iae:.1f} ({iae / b.bound_iae_rpm_s:.2f})")
            lines.append(f"| {eng} | {seed} | {b.bound_iae_rpm_s:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _entry(text: str) -> Entry:
    try:
        label, rest = text.split("=", 1)
        governor, design = rest.split(":", 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: write LABEL=GOVERNOR:DESIGN_FILE "
                                         "(e.g. PID-GS=PID-GS:build/design/design.json)") from None
    from controllers.registry import ALL_NAMES

    if governor not in ALL_NAMES:
        raise argparse.ArgumentTypeError(f"{governor!r} is not a registry law; the registry has {', '.join(ALL_NAMES)}")
    if not Path(design).is_file():
        raise argparse.ArgumentTypeError(f"no design file {design} (make identify makes build/design/design.json)")
    return Entry(label, governor, Path(design))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.tuning.claim", description=__doc__.split("\n\n")[0])
    ap.add_argument("entry", nargs="+", type=_entry, help="LABEL=GOVERNOR:DESIGN_FILE, the PIDs among them")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", type=Path, help="write the tables as markdown here too")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: need at least 1")
    if not any(e.governor in PIDS for e in args.entry):
        ap.error("no PID among the entries: the claim is against the best tuned PID (add PID-GS=PID-GS:...)")
    ev = sets.evaluation_set()
    print(ev.describe(), file=sys.stderr)
    res = measure(args.entry, ev, args.jobs)
    bounds = measure_bounds(args.entry[0].design, ev, args.jobs)
    from hil.study.bound import disturbance_events

    eventless = frozenset(n for n, sc in ev.scenarios.items() if not disturbance_events(sc))
    summ = summary(res, args.entry)
    text = ["## Evaluation set, every engine", table(summ, args.entry),
            "", "## What bounds the goal (evaluation set, every engine; hil/study/bound.py)", bounds_table(summ, bounds, args.entry, eventless),
            "", "## Evaluation set, the aged engine", table(summary(res, args.entry, engine="aged"), args.entry),
            "", "## start against the limiter's bound (goal: within 5 %)", start_rows(args.entry)]
    out = "\n".join(text)
    print(out)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(out + "\n")
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
