"""The fault matrix (``dieselgov faults``, ``make faults``): every fault an engine room sees, on
every scenario of the catalog, with the DOLMMPC and the PID firmware over the SIL bus.

Each run is checked four ways:

1. **verdict**: :func:`hil.loop.verdict.judge` admits the run against the case's expectation (a fault
   run may be documented to be lost: then it passes only when it is lost the documented way);
2. **overspeed**: the true speed never reaches 1.15 x rated (the firmware's cut);
3. **reported**: every status bit the fault must raise was carried by the ECU's EcuMode frames
   (their FaultWord, OR-ed over the run: bit 8 is live, so the last word alone is not enough);
4. **band**: the verdict's band (10 % of the reference, :class:`hil.loop.verdict.Limits`) is judged
   against the reference the fault allows: the telegraph's, or for a telegraph that is never
   heard the ECU's documented default reference (``controllers/design.toml``
   ``reference.default_rpm``).

A case names what the fault is, why its expectation is what the firmware documents
(``firmware/README.md``), and which bits it must raise.
"""

from __future__ import annotations

import dataclasses
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.config import load_design_params
from controllers.registry import ECU_GOVERNORS
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario

from hil.files import output_folder, write_text
from hil.host.build import build, load
from hil.host.ecu import FAULT_NAMES
from hil.loop.verdict import Limits, judge

from hil.sil import Effects, Faults, run_sil

FIRMWARE_GOVERNORS = ECU_GOVERNORS  # the ECU's governors (controllers/registry.py)


@dataclass(frozen=True)
class FaultCase:
    """One row of the matrix.

    name : short label (the CLI's ``--cases`` takes these)
    faults, effects : what the bench injects
    expect : the documented outcome (:func:`hil.loop.verdict.parse_expect`; None: governed or degraded)
    bits : DG_FAULT_* names (without the prefix) the ECU must report
    default_reference : the telegraph is never heard: the band is judged against the ECU's default
    why : the reasoning behind expect and bits, from the firmware's fault table
    expect_by_scenario : scenario name -> documented outcome where it differs from ``expect`` (the
        physics of that scenario decides it; ``why`` says how)
    """

    name: str
    faults: Faults = field(default_factory=Faults)
    effects: Effects = field(default_factory=Effects)
    expect: str | None = None
    bits: tuple[str, ...] = ()
    default_reference: bool = False
    why: str = ""
    expect_by_scenario: tuple[tuple[str, str], ...] = ()

    def expect_for(self, scenario_name: str) -> str | None:
        return dict(self.expect_by_scenario).get(scenario_name, self.expect)

    def bits_for(self, scenario_name: str) -> tuple[str, ...]:
        """The status bits the ECU must report on a scenario (a case's: :attr:`bits`)."""
        return self.bits

    def chance_for(self, scenario_name: str) -> tuple[str, ...]:
        """The cause kinds by which a run of the case may be lost by chance on the scenario, beside its
        expectation (the seed decides; :data:`hil.sil.pairs.PAIR_CHANCES` says why and how often): a
        lost verdict passes only if all its causes are among them. A case of its own: none."""
        return ()


TOOTHS_LOST = "teeth lost on the bus show as ToothCount gaps: the decoder skips their positions (TOOTH_TIME)"

CASES: tuple[FaultCase, ...] = (
    FaultCase("loss 2 %", Faults(frame_loss=0.02), bits=("TOOTH_TIME",), why=TOOTHS_LOST),
    FaultCase("loss 5 %", Faults(frame_loss=0.05), bits=("TOOTH_TIME",), why=TOOTHS_LOST),
    FaultCase("loss 10 %", Faults(frame_loss=0.10), bits=("TOOTH_TIME",), why=TOOTHS_LOST),
    FaultCase("loss 20 %", Faults(frame_loss=0.20), bits=("TOOTH_TIME",), why=TOOTHS_LOST),
    FaultCase("jitter 1 ms", effects=Effects(jitter_s=1e-3),
              why="the ECU's own frames late: the ECU cannot see it; late commands are deadline misses"),
    FaultCase("jitter 2 ms", effects=Effects(jitter_s=2e-3),
              why="the ECU's own frames late: the ECU cannot see it; late commands are deadline misses"),
    FaultCase("jitter 3 ms", effects=Effects(jitter_s=3e-3),
              why="the ECU's own frames late: the ECU cannot see it; late commands are deadline misses"),
    FaultCase("loss 5 % + jitter 2 ms", Faults(frame_loss=0.05), Effects(jitter_s=2e-3), bits=("TOOTH_TIME",),
              why=TOOTHS_LOST),
    FaultCase("missing tooth every 37", Faults(missing_tooth_every=37), bits=("TOOTH_TIME",),
              why="a sensor tooth edge missing: a period of two pitches, the position skipped (TOOTH_TIME)"),
    FaultCase("extra tooth every 41", Faults(extra_tooth_every=41), bits=("TOOTH_TIME",),
              why="a spurious edge halfway between two teeth: rejected as noise (TOOTH_TIME)"),
    FaultCase("cam dead from power-up", Faults(cam_loss=True), expect="lost:never fuelled", bits=("CAM",),
              why="no phase, no fuel: a deliberate, reported stop (CAM, Mode STOPPED) after two cycles"),
    FaultCase("cam dies at 2 s", Faults(cam_fails_at_s=2.0), bits=("CAM",),
              why="limp-home: the phase is kept by counting the gaps (CAM)"),
    FaultCase("bus silence 0.3 s", Faults(silence=(3.0, 3.3)), bits=("TOOTH_TIME",),
              why="no edges for 0.3 s, shorter than a stop and the stall time (no STALL): the frames' count tells the "
                  "edges that went by, modulo 256; where the time fits what the engine can do, the count places the "
                  "next edge, sync and phase kept (TOOTH_TIME; at 600 and 700 r/min); where more went by (from "
                  "1200 r/min) the count is lost (SYNC_LOSS), the search restarts and the count and the time give "
                  "the phase back at its first gap (firmware/src/dg_crank_check.c, T8)"),
    FaultCase("bus silence 1 s", Faults(silence=(3.0, 4.0)), bits=("TOOTH_TIME", "STALL"),
              expect_by_scenario=(("load_step", "lost:stalled"),),
              why="no edges for 1 s: a stall is reported at 0.5 s (STALL), fuel from the start mode after resync; "
                  "on load_step the engine carries 130 % of its propeller load at 3 s and runs down to about "
                  "260 r/min in the second without fuel, below what it recovers from while the decoder finds the "
                  "gap and the cam again: it stalls, reported (STALL, Mode STOPPED)"),
    FaultCase("corruption 5 %", Faults(corrupt=0.05), bits=("TOOTH_TIME",),
              why="refused by the E2E CRC, so a missing frame: " + TOOTHS_LOST),
    FaultCase("corruption 20 %", Faults(corrupt=0.20), bits=("TOOTH_TIME",),
              why="refused by the E2E CRC, so a missing frame: " + TOOTHS_LOST),
    FaultCase("reference lost 3-4.5 s", Faults(reference_loss=(3.0, 4.5)), bits=("REF_TIMEOUT",),
              why="the last valid reference is held (REF_TIMEOUT, live, after 3 cycle times)"),
    FaultCase("reference never heard", Faults(reference_loss=(0.0, 1e9)), bits=("REF_TIMEOUT",),
              default_reference=True,
              why="the ECU governs to its default reference, never 0 r/min (REF_TIMEOUT)"),
    FaultCase("command delay 2 ms", Faults(command_delay_s=2e-3),
              why="the injector commands late on the bus: applied before their start of injection while the delay is "
                  "below the control point's lead (60 deg before TDC: 6.7 ms at rated speed); the ECU cannot see "
                  "it, later ones are deadline misses"),
)
CASE_NAMES = tuple(c.name for c in CASES)


@dataclass(frozen=True)
class FaultRun:
    """The outcome of one case on one scenario with one governor."""

    case: str
    scenario: str
    governor: str
    verdict: str  # the verdict's summary
    expected: str
    verdict_ok: bool
    max_speed_pct: float  # largest true speed, % of rated
    overspeed_ok: bool
    bits_expected: int
    bits_reported: int
    bits_ok: bool
    max_dev_pct: float
    misses: int
    due: int
    error: str | None = None  # the run could not be made (a bench failure)
    off_share: float = float("nan")  # the verdict's share of the counted due firings off the band
    longest_excursion_s: float = 0.0  # the verdict's longest excursion off the band

    @property
    def ok(self) -> bool:
        return self.error is None and self.verdict_ok and self.overspeed_ok and self.bits_ok


def fault_bits(names: tuple[str, ...]) -> int:
    """The mask of DG_FAULT_<name> bits, from the firmware's own header (through the host build)."""
    lib = load("release").lib
    mask = 0
    for n in names:
        mask |= int(getattr(lib, f"DG_FAULT_{n}"))
    return mask


def bit_names(mask: int) -> str:
    """The DG_FAULT_* names of the bits set in ``mask`` (hil.host.ecu.FAULT_NAMES, held to the header by
    its test), comma-separated in name order; "-" for none."""
    return ",".join(sorted(n for bit, n in enumerate(FAULT_NAMES) if mask >> bit & 1)) or "-"


def case_by_name(name: str) -> FaultCase:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(name)


def run_case(case: FaultCase, scenario_name: str, governor: str, seed: int = 0) -> FaultRun:
    """Run one case and check it (see the module docstring)."""
    params = load_engine_params()
    res = run_sil(governor, scenario(scenario_name), seed, params=params, faults=case.faults, effects=case.effects,
                  expect=case.expect_for(scenario_name))
    run = res.run
    if case.default_reference:  # the band the fault allows: the ECU's documented default reference
        default = load_design_params().default_rpm
        run = dataclasses.replace(run, columns={**run.columns, "ref_rpm": np.full_like(run.ref_rpm, default)})
    v = judge(run)
    chance = case.chance_for(scenario_name)
    ok = v.passed or bool(chance and v.outcome == "lost" and set(v.kinds) <= set(chance))
    expected = str(v.expect) + (f" (or lost by chance: {', '.join(chance)})" if chance else "")
    want = fault_bits(case.bits_for(scenario_name))
    got = int(res.extra["faults_reported"])
    max_pct = 100.0 * v.max_speed_rpm / params.rated.speed_rpm if math.isfinite(v.max_speed_rpm) else math.nan
    return FaultRun(case.name, scenario_name, governor, v.summary(), expected, ok, max_pct,
                    "overspeed" not in v.kinds and math.isfinite(max_pct), want, got, (got & want) == want,
                    v.max_dev_pct, v.misses, v.due, None, v.off_share, v.longest_excursion_s)


def _job(args: tuple[FaultCase, str, str, int]) -> FaultRun:
    case, sc, gov, seed = args
    try:
        return run_case(case, sc, gov, seed)
    except Exception as exc:  # a bench failure is a row of its own, never a lost result
        return FaultRun(case.name, sc, gov, "", "", False, math.nan, False, 0, 0, False, math.nan, 0, 0,
                        error=f"{type(exc).__name__}: {exc}")


def run_matrix(cases=CASE_NAMES, scenarios=SCENARIO_NAMES, governors=FIRMWARE_GOVERNORS, *, seed: int = 0,
               jobs: int | None = None, progress: bool = False) -> list[FaultRun]:
    """Every case (a name of :data:`CASES`, or a :class:`FaultCase`: the pairs of
    :mod:`hil.sil.pairs`) x scenario x governor, on ``jobs`` worker processes (default: one per core);
    results in the matrix's order."""
    from tqdm import tqdm

    build("release")  # once, before the workers load it
    cases = [c if isinstance(c, FaultCase) else case_by_name(c) for c in cases]
    work = [(c, s, g, seed) for c in cases for s in scenarios for g in governors]
    jobs = jobs or os.cpu_count() or 1
    out: dict[int, FaultRun] = {}
    bar = tqdm(total=len(work), desc="faults", unit="run", disable=not progress or None)
    try:
        if jobs == 1:
            for i, w in enumerate(work):
                out[i] = _job(w)
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(_job, w): i for i, w in enumerate(work)}
                for f in as_completed(futures):
                    out[futures[f]] = f.result()
                    bar.update()
    finally:
        bar.close()
    return [out[i] for i in range(len(work))]


def table(rows: list[FaultRun]) -> str:
    """The matrix as Markdown: one row per case and governor, the scenarios summarised."""
    lines = ["| fault | governor | runs ok | verdicts | expected | max speed (% rated) | max deviation (%) | "
             "deadline misses | bits expected | bits reported (all runs) | failures |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    keys = []
    for r in rows:
        if (r.case, r.governor) not in keys:
            keys.append((r.case, r.governor))
    for case, gov in keys:
        sel = [r for r in rows if r.case == case and r.governor == gov]
        outcomes = {}
        for r in sel:
            o = r.verdict.split(":")[0] if r.error is None else "bench error"
            outcomes[o] = outcomes.get(o, 0) + 1
        reported = 0
        for r in sel:
            reported |= r.bits_reported
        bad = [f"{r.scenario}: {_why_failed(r)}" for r in sel if not r.ok]
        lines.append(f"| {case} | {gov} | {sum(r.ok for r in sel)}/{len(sel)} | "
                     f"{', '.join(f'{k} {v}' for k, v in outcomes.items())} | {', '.join(dict.fromkeys(r.expected for r in sel if r.expected)) or '-'} | "
                     f"{_finite_max(r.max_speed_pct for r in sel):.1f} | {_finite_max(r.max_dev_pct for r in sel):.1f} | "
                     f"{sum(r.misses for r in sel)} of {sum(r.due for r in sel)} | {bit_names(sel[0].bits_expected)} | "
                     f"{bit_names(reported)} | {'; '.join(bad) or '-'} |")
    return "\n".join(lines) + "\n"


def _finite_max(values) -> float:
    """The largest finite value (NaN when there is none: e.g. every run a bench error)."""
    finite = [v for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def _why_failed(r: FaultRun) -> str:
    if r.error is not None:
        return f"bench error {r.error}"
    out = []
    if not r.verdict_ok:
        out.append(f"verdict {r.verdict} (expected {r.expected})")
    if not r.overspeed_ok:
        out.append(f"speed {r.max_speed_pct:.1f} % of rated")
    if not r.bits_ok:
        out.append(f"bits {bit_names(r.bits_expected & ~r.bits_reported)} not reported")
    return ", ".join(out)


def detail_csv(rows: list[FaultRun]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [f.name for f in dataclasses.fields(FaultRun)] + ["ok"]
    w.writerow(names)
    for r in rows:
        w.writerow([getattr(r, n) for n in names[:-1]] + [r.ok])
    return buf.getvalue()


def describe() -> str:
    """The cases with their reasoning, as Markdown."""
    lines = ["| fault | expectation | bits | why |", "| --- | --- | --- | --- |"]
    for c in CASES:
        special = "".join(f"; {s}: {e}" for s, e in c.expect_by_scenario)
        lines.append(f"| {c.name} | {c.expect or 'governed or degraded'}{special} | {', '.join(c.bits) or '-'} | {c.why} |")
    return "\n".join(lines) + "\n"


def write_report(rows: list[FaultRun], out: Path) -> list[Path]:
    failed = [r for r in rows if not r.ok]
    text = ("# Fault matrix (SIL over the python-can virtual bus)\n\n"
            f"{len(rows)} runs, {len(rows) - len(failed)} pass every check (verdict against its expectation, speed "
            f"below {Limits().overspeed_factor:.2f} x rated, every expected status bit reported on the bus).\n\n"
            + table(rows) + "\n## The cases\n\n" + describe())
    with output_folder(out, owns=("faults.md", "faults.csv")) as tmp:
        write_text(tmp / "faults.md", text)
        write_text(tmp / "faults.csv", detail_csv(rows))
    return [out / "faults.md", out / "faults.csv"]
