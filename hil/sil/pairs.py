"""The fault matrix in pairs (``dieselgov faults --pairs``, ``make faults PAIRS=1``): every two faults of
the matrix (:data:`hil.sil.matrix.CASES`) of different kinds at once, on every scenario with both firmware
governors, each run checked as the single cases are (verdict, overspeed, status bits).

A pair is documented the way a single case is: both faults' bits must be reported, and its expectation
is what the firmware documents for the two together -- governed or degraded unless one of them is an
expected loss on its own (a cam dead from power-up: never fuelled; a long silence on the load step:
stalled), or the two together are one (:data:`PAIR_LOSSES`, each with its reason).

``--pairs ci`` (:data:`CI_CASES`): one case per kind, the form CI runs on three scenarios.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import fields

from plant.scenarios import scenario as make_scenario

from hil.files import output_folder, write_text
from hil.host.build import load
from hil.loop.verdict import Limits, parse_expect

from hil.sil.effects import Effects, Faults
from hil.sil.matrix import CASES, FaultCase, _finite_max, _why_failed, bit_names, case_by_name, describe, detail_csv

# which fields of Faults / Effects make each kind of fault
KIND_FIELDS = {
    "loss": ("frame_loss",), "jitter": ("jitter_s",), "missing teeth": ("missing_tooth_every",),
    "extra teeth": ("extra_tooth_every",), "cam": ("cam_loss", "cam_fails_at_s"), "silence": ("silence",),
    "corruption": ("corrupt",), "reference": ("reference_loss",), "command delay": ("command_delay_s",),
}
# one case of each kind: the pairs CI runs (make test: tests/hil/sil/test_pairs.py)
CI_CASES = ("loss 5 %", "jitter 2 ms", "missing tooth every 37", "extra tooth every 41", "cam dies at 2 s",
            "bus silence 0.3 s", "corruption 5 %", "reference lost 3-4.5 s", "command delay 2 ms")
CI_SCENARIOS = ("start", "load_step", "steady")


def kinds_of(case: FaultCase) -> frozenset[str]:
    """The kinds of fault a case injects (one for every case of the matrix but its ready-made pair)."""
    changed = {f.name for f in fields(Faults) if f.name != "expect" and getattr(case.faults, f.name) != f.default}
    changed |= {f.name for f in fields(Effects) if getattr(case.effects, f.name) != f.default}
    return frozenset(k for k, names in KIND_FIELDS.items() if changed & set(names))


def _silence_outlasts_a_stop(case: FaultCase, scenario_name: str) -> bool:
    """Is the case's bus silence longer than the decoder takes for a stop ((missing + 2) x its slowest
    tooth period: the firmware's calibration), so that it keeps no count across it?"""
    span = case.faults.silence
    if span is None:
        return False

    crank = load("release").lib.dg_cal.crank
    return (span[1] - span[0]) * 1e6 > (crank.missing + 2) * crank.max_period_us


def _silence_at_idle_under_a_step(a: FaultCase, b: FaultCase, scenario_name: str) -> bool:
    """Is the reference never heard (the ECU governs to its default, the lowest telegraph speed) while a
    silence falls where the scenario's step load is on?"""
    idle = a.default_reference or b.default_reference
    span = a.faults.silence or b.faults.silence
    if not idle or span is None:
        return False
    on = 0.0
    for t, frac in make_scenario(scenario_name).load.steps:
        if t > span[0]:
            break
        on = frac
    return on > 0.0


@dataclasses.dataclass(frozen=True)
class PairLoss:
    """Two kinds of fault that lose the engine together, though neither does alone. The run must also
    report both faults' bits."""

    kinds: frozenset[str]
    applies: object  # (a, b, scenario name) -> bool
    when: str  # when, in words
    why: str
    expect: str = "lost"


PAIR_LOSSES = (
    PairLoss(
        frozenset({"cam", "silence"}),
        lambda a, b, s: _silence_outlasts_a_stop(a, s) or _silence_outlasts_a_stop(b, s),
        "the silence is longer than a stop to the decoder ((missing + 2) x the slowest tooth period: 600 ms)",
        "the decoder takes the first edge after the silence as a new start and keeps no count across it, so the "
        "sync comes back without the phase, and the dead cam cannot give it: no fuel, a deliberate stop (CAM, "
        "SYNC_LOSS; Mode STOPPED). Shorter silences keep the count: the phase comes back with the sync at the "
        "first gap, whatever the speed (firmware/src/dg_crank_check.c, T8): degraded"),
    PairLoss(
        frozenset({"reference", "silence"}), _silence_at_idle_under_a_step,
        "the reference is never heard and the silence falls while a step load is on (load_step: +30 % rated "
        "torque from 2 s)",
        "the ECU governs to its default reference, 600 r/min, where the step sized for 1200 r/min already takes "
        "the fuel limit (about 135 mg, the engine near 540 r/min); with a quarter of the kinetic energy of "
        "1200 r/min and no fuel for the silence it runs down and stops, "
        "reported (SYNC_LOSS, Mode STOPPED). Either alone is "
        "governed: the silence at 1200 r/min, the default reference without a silence",
        expect="lost:stalled"),
)


def _cam_dies_in_a_start(a: FaultCase, b: FaultCase, scenario_name: str) -> bool:
    """Does the cam die within the first 2 s of a start from rest?"""
    dies = a.faults.cam_fails_at_s if a.faults.cam_fails_at_s is not None else b.faults.cam_fails_at_s
    return dies is not None and dies <= 2.0 and make_scenario(scenario_name).start_from_rest


def _corrupted_search_after_a_stop(a: FaultCase, b: FaultCase, scenario_name: str) -> bool:
    return _silence_outlasts_a_stop(a, scenario_name) or _silence_outlasts_a_stop(b, scenario_name)


@dataclasses.dataclass(frozen=True)
class PairChance:
    """Two kinds of fault whose run the seed may lose (which frames the bus corrupts), though it is
    governed or degraded on most: a lost verdict passes only with causes among ``causes`` and both
    faults' bits reported. ``measured``: how often, on which runs."""

    kinds: frozenset[str]
    applies: object  # (a, b, scenario name) -> bool
    when: str
    why: str
    causes: tuple[str, ...]
    measured: str


PAIR_CHANCES = (
    PairChance(
        frozenset({"silence", "corruption"}), _corrupted_search_after_a_stop,
        "the silence is longer than a stop to the decoder (600 ms)",
        "after the silence the decoder searches anew on an engine running down without fuel; it syncs on the "
        "first gap whose frame and the frame before it both arrive (at 20 % corruption 64 % of the gaps, "
        "independent of each other). A gap with a lost frame beside it cannot be placed -- the lost edge may "
        "be the last tooth or tooth 0 -- so each costs a revolution, and an unlucky run of them lets the "
        "engine fall further before fuel comes back: the recovery's excursion can outlast the verdict's 5 s. "
        "Never a stall or an overspeed",
        ("off band", "deadline misses"),
        "bus silence 1 s + corruption 20 %, steady: seeds 0-33, both governors (68 runs): one lost (PID, seed "
        "0: 5.05 s excursion, the frame before 5 of 6 gaps corrupted); the others 3.6-4.5 s; periodic_load and "
        "accel_decel (seeds 10-26): at most 1.5 s"),
    PairChance(
        frozenset({"cam", "corruption"}), _cam_dies_in_a_start,
        "the cam dies within the first 2 s of a start from rest",
        "the phase comes from a cam edge; while the starter turns the engine (the sync at about 0.8 s) only "
        "two or three come before 2 s, and where the bus corrupts each of them the cam is dead before the "
        "phase was ever known: no fuel, the documented stop of a dead cam (CAM, Mode STOPPED)",
        ("never fuelled", "off band", "deadline misses"),
        "cam dies at 2 s + corruption 20 %, start: seeds 0-9, both governors (20 runs): lost on seed 5 "
        "(both governors: the bus's corruption does not depend on the governor)"),
)


@dataclasses.dataclass(frozen=True)
class PairCase(FaultCase):
    """Two cases of the matrix at once; its expectation per scenario is :func:`pair_expect`'s."""

    a: FaultCase | None = None
    b: FaultCase | None = None

    def expect_for(self, scenario_name: str) -> str | None:
        return pair_expect(self.a, self.b, scenario_name)

    def chance_for(self, scenario_name: str) -> tuple[str, ...]:
        """The causes a documented chance admits (:data:`PAIR_CHANCES`); none where the pair is an
        expected loss anyway."""
        e = parse_expect(self.expect_for(scenario_name))
        if e is not None and e.outcome == "lost":
            return ()
        kinds = kinds_of(self)
        return tuple(dict.fromkeys(c for p in PAIR_CHANCES if p.kinds <= kinds and p.applies(self.a, self.b, scenario_name)
                                   for c in p.causes))

    def bits_for(self, scenario_name: str) -> tuple[str, ...]:
        """Both faults' bits; where one fault loses the engine alone, only the bits of its documented
        reaction (the other may come after the engine has stopped, or never reach it: a silence or a
        lost reference after a stall, a dead cam's never fuelled engine). A documented pair loss:
        both, as PAIR_LOSSES says."""
        bits = {"never fuelled": ("CAM",), "stalled": ("STALL",)}
        for case in (self.a, self.b):
            e = case.expect_for(scenario_name)
            if e is not None and parse_expect(e).outcome == "lost":
                causes = parse_expect(e).causes
                return tuple(dict.fromkeys(b for c in causes for b in bits.get(c, case.bits))) or case.bits
        return self.bits


def _expect_alone(case: FaultCase, scenario_name: str) -> str | None:
    return case.expect_for(scenario_name)


def pair_expect(a: FaultCase, b: FaultCase, scenario_name: str) -> str | None:
    """The documented outcome of the pair on a scenario (see the module docstring)."""
    alone = [e for e in (_expect_alone(a, scenario_name), _expect_alone(b, scenario_name)) if e is not None]
    lost = [parse_expect(e) for e in alone if parse_expect(e).outcome == "lost"]
    if lost:
        # a fault that loses the engine alone still does: its cause (never fuelled dominates a stall: an engine
        # that was never fuelled stalls too)
        causes = [c for e in lost for c in e.causes]
        return "lost:never fuelled" if "never fuelled" in causes else str(lost[0])
    kinds = kinds_of(a) | kinds_of(b)
    for loss in PAIR_LOSSES:
        if loss.kinds <= kinds and loss.applies(a, b, scenario_name):
            return loss.expect
    return alone[0] if alone else None


def combine(a: FaultCase, b: FaultCase) -> PairCase:
    """The two cases injected at once, with the pair's documented expectation (:func:`pair_expect`)."""
    f = {x.name: getattr(a.faults, x.name) if getattr(a.faults, x.name) != x.default else getattr(b.faults, x.name)
         for x in fields(Faults) if x.name != "expect"}
    e = {x.name: getattr(a.effects, x.name) if getattr(a.effects, x.name) != x.default else getattr(b.effects, x.name)
         for x in fields(Effects)}
    kinds = kinds_of(a) | kinds_of(b)
    why = [f"{a.name}: {a.why}", f"{b.name}: {b.why}"] + [f"together: {p.why}" for p in PAIR_LOSSES + PAIR_CHANCES if p.kinds <= kinds]
    return PairCase(f"{a.name} + {b.name}", Faults(**f), Effects(**e), bits=tuple(dict.fromkeys(a.bits + b.bits)),
                    default_reference=a.default_reference or b.default_reference, why=" | ".join(why), a=a, b=b)


def pair_cases(names: tuple[str, ...] | None = None) -> list[PairCase]:
    """Every pair of the named cases (default: the whole matrix) whose kinds differ and that are single
    faults each."""
    cases = [case_by_name(n) for n in names] if names is not None else list(CASES)
    single = [c for c in cases if len(kinds_of(c)) == 1]
    return [combine(a, b) for a, b in itertools.combinations(single, 2) if kinds_of(a) != kinds_of(b)]


def pair_table(rows) -> str:
    """The pairs as Markdown, one row per pair and governor: runs, outcomes, expected losses with their
    reasons, max speed, the longest excursion and worst share off the band, the bits reported."""
    lines = ["| pair | governor | runs ok | governed / degraded / lost | expected | max speed (% rated) | "
             "longest excursion (s) | worst share off band (%) | bits reported (all runs) | failures |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    keys = list(dict.fromkeys((r.case, r.governor) for r in rows))
    for case, gov in keys:
        sel = [r for r in rows if r.case == case and r.governor == gov]
        count = {o: sum(1 for r in sel if r.error is None and r.verdict.split(":")[0] == o)
                 for o in ("governed", "degraded", "lost")}
        reported = 0
        for r in sel:
            reported |= r.bits_reported
        lost_exp = sorted({r.scenario for r in sel if r.expected.startswith("lost")})
        chance = sorted({r.scenario for r in sel if "by chance" in r.expected})
        exp = "lost on " + ", ".join(lost_exp) if lost_exp else "governed or degraded"
        if chance:
            exp += "; lost by chance allowed on " + ", ".join(chance)
        bad = [f"{r.scenario}: {_why_failed(r)}" for r in sel if not r.ok]
        lines.append(f"| {case} | {gov} | {sum(r.ok for r in sel)}/{len(sel)} | {count['governed']} / "
                     f"{count['degraded']} / {count['lost']} | {exp} | {_finite_max(r.max_speed_pct for r in sel):.1f} | "
                     f"{_finite_max(r.longest_excursion_s for r in sel):.2f} | "
                     f"{100 * _finite_max(r.off_share for r in sel):.0f} | {bit_names(reported)} | "
                     f"{'; '.join(bad) or '-'} |")
    return "\n".join(lines) + "\n"


def describe_pair_losses() -> str:
    """The pairs documented to lose the engine together, with their reasons, as Markdown."""
    lines = ["| faults together | lost when | why |", "| --- | --- | --- |"]
    for p in PAIR_LOSSES:
        lines.append(f"| {' + '.join(sorted(p.kinds))} | {p.when} | {p.why} |")
    lines.append("| a cam dead from power-up + any | always | never fuelled, as alone (the phase never known) |")
    lines += ["", "Pairs the seed may lose (a lost run passes only by these causes, with both faults' bits):", "",
              "| faults together | when | lost only by | why | measured |", "| --- | --- | --- | --- | --- |"]
    for p in PAIR_CHANCES:
        lines.append(f"| {' + '.join(sorted(p.kinds))} | {p.when} | {', '.join(p.causes)} | {p.why} | {p.measured} |")
    return "\n".join(lines) + "\n"


def write_pairs_report(rows, out) -> list:
    """``pairs.md`` (the table, the documented losses, the cases' reasoning) and ``pairs.csv`` (every run)
    into ``out`` (beside ``faults.md``: the single cases' report is kept)."""
    from pathlib import Path

    out = Path(out)
    failed = [r for r in rows if not r.ok]
    lost = [r for r in rows if r.error is None and r.verdict.startswith("lost")]
    by_chance = [r for r in lost if not r.expected.startswith("lost")]
    text = ("# Fault matrix in pairs (SIL over the python-can virtual bus)\n\n"
            f"{len(rows)} runs of {len({r.case for r in rows})} pairs, {len(rows) - len(failed)} pass every check (verdict "
            f"against its expectation, speed below {Limits().overspeed_factor:.2f} x rated, both faults' status bits "
            f"reported on the bus); {len(lost)} lost, each an expected loss where it passes ({len(by_chance)} of them "
            "by a documented chance, listed below).\n\n"
            + pair_table(rows)
            + ("\n## Runs lost by a documented chance\n\n" + "".join(
                f"- {r.case}, {r.scenario}, {r.governor}: {r.verdict}\n" for r in by_chance) if by_chance else "")
            + "\n## Pairs documented to lose the engine\n\n" + describe_pair_losses()
            + "\n## The single cases\n\n" + describe())
    with output_folder(out, owns=("pairs.md", "pairs.csv")) as tmp:
        write_text(tmp / "pairs.md", text)
        write_text(tmp / "pairs.csv", detail_csv(rows))
    return [out / "pairs.md", out / "pairs.csv"]
