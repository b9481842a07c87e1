"""The type test's report: ``typetest.md`` (the pass/fail table per criterion and class, the largest
single step per class, the rejection rise, the readings and the sources) and per event a PNG of
speed against time with the requested class's tolerance envelope."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hil.files import write_text
from hil.study.figures import plt, save_figure

from hil.typetest.criteria import READINGS
from hil.typetest.limits import LIMIT_KEYS
from hil.typetest.overspeed import CutResult
from hil.typetest.runner import EventResult, TypeTestResult

TYPETEST_FILES = ("typetest.md", "typetest_*.png")
CUT_READING = ("the rated load is rejected and an external driving torque (a negative load torque, the "
               "alternator motored) pushes the shaft past the cut with no fuel at all; it passes when no firing "
               "decided above the cut speed, nor any until the measured speed first falls below the resume speed, "
               "gets fuel; the governor reports the cut (float: its cut state; firmware: Mode OVERSPEED in its "
               "mode and, on the bus, in its EcuMode frames, and DG_FAULT_OVERSPEED in its fault word); it fuels "
               "again below the resume speed, leaves the cut and is back within 1 % of rated speed over the last "
               "2 s. The speed the cut reads is the measured per-firing speed (dg_gov.c's x). Far above its "
               "reference a governor commands no fuel of its own, so the fuel alone cannot tell the cut from the "
               "control law: the reported cut state is what shows that the cut acted.")


def _fmt(v: float) -> str:
    return "inf" if math.isinf(v) else f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}"


def _cell(c) -> str:
    if c.ok is None:
        return "not judged (no source)"
    return f"{'pass' if c.ok else '**FAIL**'} (≤ {c.limit:g})" if c.criterion != "overspeed" else \
        f"{'pass' if c.ok else '**FAIL**'} (< {c.limit:g})"


def figure(res: EventResult, r: TypeTestResult, cls: str, out: Path) -> Path:
    """Speed against time for one event, with ``cls``'s envelope: the transient limit from the event,
    the recovery band around the final speed from the event plus the recovery time on, and on a
    rejection the overspeed limit."""
    c = r.classes[cls]
    e, rated = res.event, res.rated_rpm
    fig, ax = plt.subplots(figsize=(9, 4.8))
    ax.plot(res.t_s, res.firing_rpm, lw=0.6, color="0.7", label="measured per firing")
    ax.plot(res.t_s, res.speed_rpm, lw=1.5, color="k", label="cycle mean (criteria)")
    x0, t_end = res.initial_rpm(), float(res.t_s[-1])
    tkey = "transient_application_pct" if e.kind == "application" else "transient_rejection_pct"
    lim = c.limit(tkey)
    if lim is not None:
        sign = -1.0 if e.kind == "application" else 1.0
        ax.hlines(x0 + sign * lim / 100 * rated, e.t_event_s, t_end, colors="tab:red", linestyles="--",
                  label=f"{cls} transient limit {lim:g} %")
    if c.recovery_band_pct is not None and c.recovery_s is not None and res.complete:
        xf, b = res.final_rpm(), c.recovery_band_pct / 100 * rated
        ax.fill_between([e.t_event_s + c.recovery_s, t_end], xf - b, xf + b, color="tab:green", alpha=0.2,
                        label=f"{cls} band ±{c.recovery_band_pct:g} % of final speed after {c.recovery_s:g} s")
    if e.kind == "rejection":
        ax.axhline(r.overspeed_factor * rated, color="tab:purple", ls=":", label=f"overspeed {r.overspeed_factor:g} x rated")
    ax.axvline(e.t_event_s, color="0.5", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (r/min)")
    ax.set_title(f"{r.governor} ({r.transport}): {e.label}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return save_figure(fig, out)


def figure_cut(c: CutResult, out: Path) -> Path:
    """The forced overspeed: speed (measured, what the cut reads, and true) with the cut and resume
    speeds, and the fuel applied to each firing, the firings the governor had its cut on shaded."""
    fig, (ax, axu) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    ax.plot(c.t_s, c.true_rpm, lw=0.6, color="0.6", label="true per firing")
    ax.plot(c.t_s, c.speed_rpm, lw=1.2, color="k", label="measured per firing (the cut reads it)")
    ax.axhline(c.cut_rpm, color="tab:purple", ls=":", label=f"cut {c.cut_rpm / c.rated_rpm:g} x rated")
    ax.axhline(c.resume_rpm, color="tab:green", ls=":", label=f"resume {c.resume_rpm / c.rated_rpm:g} x rated")
    axu.step(c.t_s, c.u_mg, where="post", lw=1.0, color="tab:red", label="fuel applied")
    for a in (ax, axu):
        a.fill_between(c.t_s, 0, 1, where=c.cut_on, step="post", color="tab:purple", alpha=0.12,
                       transform=a.get_xaxis_transform(), label="cut on (governor)" if a is ax else None)
        a.axvline(c.forced.t_event_s, color="0.5", lw=0.8)
        a.axvline(c.forced.t_event_s + c.forced.hold_s, color="0.5", lw=0.8, ls="--")
        a.grid(alpha=0.3)
    if c.resume is not None:
        axu.plot([c.resume[0]], [c.u_mg[np.searchsorted(c.t_s, c.resume[0])]], "o", color="tab:green",
                 label=f"fuel again at {c.resume[1]:.0f} r/min")
    ax.set_ylabel("speed (r/min)")
    axu.set_ylabel("fuel (mg per injection)")
    axu.set_xlabel("time (s)")
    ax.set_title(f"{c.governor} ({c.transport}): {c.forced.label}", fontsize=9)
    ax.legend(loc="best", fontsize=7)
    axu.legend(loc="best", fontsize=7)
    return save_figure(fig, out)


def cut_summary(c: CutResult) -> str:
    """One line: the peak, the fuel above the cut and through the hysteresis, where the fuel came back."""
    res = (f"fuel again at {c.resume[0]:.2f} s, {c.resume[1]:.0f} r/min ({c.resume[1] / c.rated_rpm:.3f} x rated)"
           if c.resume is not None else "no fuel again")
    said = "cut reported" if c.cut_reported else "cut NOT reported"
    if c.transport != "float":
        said += f" (Mode OVERSPEED; faults {', '.join(c.faults) or 'none'})"
    return (f"peak true speed {c.peak_ratio:.3f} x rated; fuel above the cut {c.fuel_above_cut_mg:.2f} mg, "
            f"through the hysteresis {c.fuel_in_hysteresis_mg:.2f} mg; {said}; {res}; final {c.final_rpm:.0f} r/min")


def markdown(r: TypeTestResult, requested: str) -> str:
    names = list(r.classes)
    seq = r.sequence
    lines = [f"# Type test: {r.governor} ({r.transport})", "",
             f"Seed {r.seed}; rated speed {r.rated_rpm:g} r/min; bmep at rated power {r.bmep_bar:.2f} bar "
             "(4 pi T / V_d, four-stroke). Requested class: " + requested + ".", "",
             "Load steps (% of rated power): " + " + ".join(f"{s:g}" for s in seq.steps_pct) +
             " (levels " + " -> ".join(f"{v:g}" for v in seq.levels_pct) + "). Source: " + seq.source + ".", "",
             "The load is the generator set's electrical load (the alternator on the shaft, the propeller "
             "disengaged), switched in kW as % of the rated electrical power, torque P / (eta omega) at the present "
             "speed, from a warm start at the initial load (`hil.typetest.events.event_scenario`).", "",
             "## Verdict per class", "",
             "| class | verdict | largest single step from no load | bisection runs |", "|---|---|---|---|"]
    for n in names:
        o = r.outcomes[n]
        step = f"{o.max_step_pct:g} %" + (f" (fails at {o.first_fail_pct:g} %)" if o.first_fail_pct is not None else "")
        lines.append(f"| {n} | {o.verdict} | {step} | {o.runs} |")
    rej = r.rejection
    lines += ["", f"Rejection of rated load: speed rise {rej.transient_pct():.2f} % of rated "
              f"(peak true speed {rej.peak_ratio():.3f} x rated; the overspeed cut is at {r.overspeed_factor:g} x).", "",
              "## Criteria per event and class", "",
              "| event | criterion | measured | " + " | ".join(names) + " |",
              "|---|---|---|" + "---|" * len(names)]
    for res in r.events:
        per = {n: r.checks(res, n) for n in names}
        for i, c in enumerate(per[names[0]]):
            val = f"{_fmt(c.value)} {c.unit}" if c.criterion != "recovery" else \
                "; ".join(sorted({f"{_fmt(per[n][i].value)} s" for n in names if r.classes[n].recovery_band_pct is not None}))
            lines.append(f"| {res.event.name} ({res.event.initial_pct:g} -> {res.event.final_pct:g} %) | {c.criterion} | "
                         f"{val} | " + " | ".join(_cell(per[n][i]) for n in names) + " |")
    c = r.forced
    if c is not None:
        cell = "pass" if c.ok else "**FAIL** (" + "; ".join(c.failures()) + ")"
        lines.append(f"| {c.forced.name} (100 -> 0 %, drive {c.forced.drive_pct:g} % for {c.forced.hold_s:g} s) | "
                     f"overspeed cut | {cut_summary(c)} | " + " | ".join(cell for _ in names) + " |")
    lines += ["", f"Run verdicts (the loop's): " + ", ".join(f"{x.event.name} {x.outcome}" for x in r.events), "",
              "## Readings", ""]
    lines += [f"- **{k}**: {v}" for k, v in READINGS.items()]
    if c is not None:
        lines += [f"- **overspeed cut** (class-independent, the same in every class's column): {CUT_READING} "
                  f"Here: cut at {c.cut_rpm:.0f} r/min, resume below {c.resume_rpm:.0f} r/min "
                  "(limits.overspeed_factor and overspeed_resume_factor of the design). Figure: "
                  f"`typetest_{c.forced.name}.png`."]
    lines += ["- **class verdict**: every judged criterion of every step of the sequence and of the rejection passes, "
              "and the forced overspeed cut acts; "
              "'incomplete' where a limit has no source. The largest single step: bisection from no load on "
              "transient, recovery and steady band (at most 7 closed loops per class, 0.5 % resolution).", "",
              "## Class limits and sources (hil/typetest/classes.toml)", ""]
    for n in names:
        c = r.classes[n]
        lines.append(f"- **{n}** — {c.description}")
        for k, (_lo, _hi, unit) in LIMIT_KEYS.items():
            v = c.limit(k)
            lines.append(f"  - {k} = {v:g} {unit}: {c.sources[k]}" if v is not None else
                         f"  - {k}: **not found** — {c.not_found[k]}")
    return "\n".join(lines) + "\n"


def write_report(r: TypeTestResult, out: Path, requested: str) -> list[Path]:
    """Write ``typetest.md`` and one PNG per event into the folder ``out``.

    Parameters
    ----------
    r : TypeTestResult
        The type test.
    out : Path
        The folder.
    requested : str
        The class the command asked for (named first in the report).

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out)
    written = [figure(res, r, requested, out / f"typetest_{res.event.name}.png") for res in r.events]
    if r.forced is not None:
        written.append(figure_cut(r.forced, out / f"typetest_{r.forced.forced.name}.png"))
    written.insert(0, write_text(out / "typetest.md", markdown(r, requested)))
    return written
