"""The cycle budget report: every scenario measured (governor and whole CAN frame handlers), the
computation comparison of the firmware's governors against the host float times, the ELF's sizes;
rendered as Markdown (``budget.md``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from controllers.registry import CONTROLLER_NAMES, FIRMWARE_NAMES

from hil.budget.elf import FLASH_BYTES, RAM_BYTES, BudgetError, memory_use, section_sizes
from hil.budget.emulator import Emulator
from hil.budget.replay import measure, summary, task_cycles

# the comparison table's rows: the registry's study set, the PID (the labelled reference) last, as the
# study's benchmark (hil.study.bench.COMPARED; those not on the ECU get host times only), then the
# firmware's tuned PIDs outside the study set (PID-GS, PID-W: the baselines DOLMMPC is held to)
COMPARED = (tuple(sorted(CONTROLLER_NAMES, key=lambda n: n == "PID"))
            + tuple(n for n in FIRMWARE_NAMES if n not in CONTROLLER_NAMES))


@dataclass
class ScenarioBudget:
    """One scenario's two summaries (``replay.summary``).

    Parameters
    ----------
    scenario : str
        The scenario's name.
    governor : dict
        The speed governor's entry points alone.
    frames : dict
        The whole CAN frame handlers around them.
    """

    scenario: str
    governor: dict
    frames: dict


# the fault runs the budget replays beside the catalog (hil/sil/matrix.py's cases), on FAULT_SCENARIO,
# and the random tooth patterns (hil.budget.isr.RandomTeeth)
FAULT_RUNS = ("missing tooth every 37", "extra tooth every 41", "jitter 2 ms", "bus silence 0.3 s", "cam dies at 2 s",
              "loss 5 %", "random teeth")
FAULT_SCENARIO = "load_step"
XCP_GOAL_CYCLES = 3000.0  # a 120 deg window with an XCP tool attached (a DAQ list of 4 signals at the control step)
MASKED_GOAL_US = 10.0  # the longest interrupt-masked stretch
XCP_LABEL = " + XCP tool (DAQ 4 signals)"


@dataclass
class IsrRow:
    """One replay through the port layer (hil.budget.isr): a scenario, or a fault run on one."""

    label: str
    summary: dict  # hil.budget.isr.summary
    breakdown: dict[str, int]  # the worst window's cycles by part
    path: list[tuple[str, int]]  # the worst window's functions by own cycles
    stack: dict[str, int]  # the deepest stack per interrupt kind, bytes
    worst_kind: dict[str, int] = field(default_factory=dict)  # the most cycles of one interrupt, per kind
    latency: object = None  # hil.budget.latency.Latency of the run
    goal_cycles: float = 0.0  # the window goal this run is held to


def measure_honest(controller: str, scenario_name: str, *, fault: str | None = None, elf: Path, timing, timing_path,
                   warm: bool, goal_cycles: float, seed: int = 0, inputs=None, xcp: bool = False) -> IsrRow:
    """The honest measure of one scenario or fault run: interrupts, port layer, memory system,
    every 120 deg window (hil/budget/isr.py); with ``xcp`` an XCP tool attached (its session's
    commands as receive interrupts, a DAQ list of 4 signals at every control step), held to
    :data:`XCP_GOAL_CYCLES` instead of ``goal_cycles``."""
    from plant.scenarios import scenario

    from hil.budget.isr import RandomTeeth, measure_isr, summary as isr_summary, worst_breakdown, worst_functions
    from hil.budget.memory import MemoryModel, load_memory
    from hil.budget.replay import record_inputs

    sc = scenario(scenario_name)
    teeth = None
    faults = effects = None
    if fault == "random teeth":
        teeth = RandomTeeth(seed + 1)
    elif fault is not None:
        from hil.sil.matrix import case_by_name

        case = case_by_name(fault)
        faults, effects = case.faults, case.effects
    if inputs is None or fault is not None:  # a fault run is a recording of its own
        inputs = record_inputs(controller, sc, seed, faults=faults, effects=effects)
    from hil.budget.isr import KINDS
    from hil.budget.latency import latency

    emu = Emulator(elf, timing, memory=MemoryModel(load_memory(timing_path)), breakdown=True)
    label = (scenario_name if fault is None else f"{scenario_name} + {fault}") + (XCP_LABEL if xcp else "")
    master = None
    if xcp:
        from hil.budget.xcp import XcpMaster
        from hil.host.build import GENERATED

        master = XcpMaster(GENERATED / "dg_context.json", elf)  # as measure_xcp in collect
        goal_cycles = XCP_GOAL_CYCLES
    b = measure_isr(controller, sc, inputs=inputs, emulator=emu, warm=warm, timing_path=timing_path, teeth=teeth,
                    label=label[len(scenario_name):], xcp=master)
    if master is not None and not master.daq_running:
        raise BudgetError(f"{label}: the replay ended before the XCP tool's session started its DAQ list "
                          f"({len(master.sent)} of {len(master.session)} commands sent): use a longer scenario")
    summ = isr_summary(b, goal_cycles)
    if master is not None:
        summ = _after_session(b, summ, master.session_end_us, goal_cycles)
    from hil.budget.wcet_check import worst_by_kind

    # the static bounds are without an XCP tool (hil/budget/wcet.py): only the runs without one are held to them
    return IsrRow(label, summ, worst_breakdown(b), worst_functions(b), b.stack_by_kind(),
                  worst_by_kind(b) if master is None else {}, latency(b.events, KINDS, emu.timing), goal_cycles)


def _after_session(b, summ: dict, t_end_us: int, goal_cycles: float) -> dict:
    """The summary of an XCP run as the goal reads it: the windows once the DAQ list runs (those that
    start after the session's last command); the worst while the session connects kept apart."""
    import numpy as np

    keep = np.array([b.events[int(i)].t_us > t_end_us for i in b.starts])
    if not keep.any():
        raise BudgetError(f"{b.scenario}: no window after the XCP session's last command: use a longer scenario")
    from hil.budget.isr import describe

    w = b.windows[keep]
    worst = float(w.max())
    i = int(np.flatnonzero(keep)[int(np.argmax(w))])
    evs = b.events[int(b.starts[i]):int(b.ends[i])]
    return {**summ, "worst_with_session": summ["worst"], "worst": worst, "p99": float(np.percentile(w, 99)),
            "mean": float(w.mean()), "within_goal": bool(worst <= goal_cycles), "worst_events": describe(evs),
            "worst_misses": int(sum(e.misses for e in evs))}


@dataclass
class BudgetReport:
    """Everything the budget report shows (:func:`collect`, :func:`render`).

    Parameters
    ----------
    controller : str
        The ECU's law the report is of.
    timing : Path or None
        The timing file given, None for the e200z4 table.
    share : float
        The speed governor's budget, a fraction of 150 MHz x h(k).
    goal_cycles : float
        The goal for the tooth handler calls with the governor task.
    scenarios : list of ScenarioBudget
        The entry points called directly, per scenario.
    tasks : dict
        ``replay.task_cycles`` per firmware law, on the first scenario.
    host : dict
        Controller name -> ``hil.study.bench.ControllerBench`` (host float step times).
    sections : dict of str to int
        ELF section sizes (bytes).
    honest : list of IsrRow, optional
        The replays through the port layer (scenarios, then fault runs).
    warm : bool
        The caches stayed warm between control points.
    ratios : dict of str to float, optional
        DOLMPC / DOLMMPC task cycles per scenario.
    stack_static : dict of str to int, optional
        -fstack-usage: the largest frames.
    locked_bytes : int
        Code the port locks in the instruction cache.
    xcp : list, optional
        ``hil.budget.xcp.FrameCycles``: the XCP slave per frame.
    """

    controller: str
    timing: Path | None  # the timing file given, None for the e200z4 table
    share: float  # the speed governor's budget, a fraction of 150 MHz x h(k)
    goal_cycles: float  # the goal for the tooth handler calls with the governor task
    scenarios: list[ScenarioBudget]
    tasks: dict[str, dict]  # ``replay.task_cycles`` per firmware governor, on the first scenario
    host: dict  # controller name -> ``hil.study.bench.ControllerBench`` (host float step times)
    sections: dict[str, int]  # ELF section sizes (bytes)
    honest: list[IsrRow] | None = None  # the replays through the port layer (scenarios, then fault runs)
    warm: bool = False
    ratios: dict[str, float] | None = None  # DOLMPC / DOLMMPC task cycles per scenario
    stack_static: dict[str, int] | None = None  # -fstack-usage: the largest frames
    locked_bytes: int = 0  # code the port locks in the instruction cache
    xcp: list | None = None  # hil.budget.xcp.FrameCycles: the XCP slave per frame
    wcet: tuple | None = None  # hil.budget.wcet_check.budget_bounds: (bounds by kind, the analysis' message)

    @property
    def over_goal(self) -> bool:
        """Some window of all CPU work exceeds the goal (the honest measure)."""
        return any(not r.summary["within_goal"] for r in self.honest or ())

    @property
    def over(self) -> bool:
        """The speed governor exceeds its share of an interval in some scenario (the entry points called
        directly), or all CPU work in a 120 deg window exceeds it (the honest measure)."""
        return any(not s.governor["within"] for s in self.scenarios) or \
            any(r.summary["worst_share_pct"] > self.share * 100 for r in self.honest or ())


def collect(controller: str, scenarios: list[str], *, elf: Path, timing: dict[str, int], timing_path: Path | None,
            share: float, goal_cycles: float, design_path: Path,
            progress: Callable[[Iterable[str]], Iterable[str]] = iter, faults: tuple[str, ...] = FAULT_RUNS,
            warm: bool = False, xcp: bool = True) -> BudgetReport:
    """Measure everything the report shows.

    Minutes: each scenario is one SIL run, recorded once and replayed in the emulator for each measure
    and firmware law; each fault run a SIL run of its own; a float closed loop per controller.

    Parameters
    ----------
    controller, scenarios
        The ECU's law; the scenarios' names.
    elf : Path
        The PowerPC ELF (:func:`hil.budget.elf.build_elf`).
    timing, timing_path
        Cycles by instruction class (:func:`hil.budget.emulator.load_timing`); the file given (None:
        the e200z4 table).
    share, goal_cycles : float
        The speed governor's budget (a fraction of 150 MHz x h(k)); the goal of a 120 deg window.
    design_path : Path
        The design file (the float controllers' host step times).
    progress : callable
        Wraps the scenario loop (e.g. a tqdm bar).
    faults, warm
        The fault runs (:data:`FAULT_RUNS`); keep the caches warm between control points.
    xcp : bool
        Every scenario and fault run once more with an XCP tool attached (a DAQ list of 4 signals at the
        control step, the session's commands inside the windows), against :data:`XCP_GOAL_CYCLES`.

    Returns
    -------
    BudgetReport
    """
    from controllers.design_file import load_design
    from controllers.registry import FIRMWARE_NAMES
    from plant.params import load_engine_params
    from plant.scenarios import scenario

    from hil.study.bench import bench_controllers

    from hil.budget.replay import record_inputs

    recorded: dict[tuple[str, str], tuple] = {}  # one SIL recording per governor and scenario, replayed by all

    def inputs(ctrl: str, s: str):
        if (ctrl, s) not in recorded:
            recorded[ctrl, s] = record_inputs(ctrl, scenario(s), 0)
        return recorded[ctrl, s]

    rows = []
    for s in progress(scenarios):
        gov = summary(measure(controller, scenario(s), emulator=Emulator(elf, timing), inputs=inputs(controller, s)),
                      share)
        frm = summary(measure(controller, scenario(s), emulator=Emulator(elf, timing), frames=True,
                              inputs=inputs(controller, s)), share)
        rows.append(ScenarioBudget(s, gov, frm))
    by_scenario: dict[str, dict[str, dict]] = {}  # the governor task's cycles, on DOLMMPC's recording
    for s in scenarios:
        names = FIRMWARE_NAMES if s == scenarios[0] else ("DOLMPC", "DOLMMPC")
        by_scenario[s] = {n: task_cycles(n, scenario(s), emulator=Emulator(elf, timing), inputs=inputs("DOLMMPC", s))
                          for n in names}
    tasks = by_scenario[scenarios[0]]
    host = {b.controller: b for b in bench_controllers(load_design(design_path), load_engine_params(),
                                                       scenario_name=scenarios[0], controllers=COMPARED)}
    runs = [(s, None, False) for s in scenarios] + [(FAULT_SCENARIO, f, False) for f in faults]
    runs += [(s, f, True) for s, f, _ in runs] if xcp else []
    honest = [measure_honest(controller, s, fault=f, elf=elf, timing=timing, timing_path=timing_path, warm=warm,
                             goal_cycles=goal_cycles, inputs=None if f else inputs(controller, s), xcp=x)
              for s, f, x in progress(runs)]
    ratios = {s: t["DOLMPC"]["task_mean"] / t["DOLMMPC"]["task_mean"] for s, t in by_scenario.items()}
    from hil.budget.isr import locked_lines
    from hil.budget.memory import load_memory

    mem = load_memory(timing_path)
    locked = len(locked_lines(controller, timing_path)) * mem.line_bytes if mem.icache_locked_bytes else 0
    from hil.budget.xcp import measure_xcp
    from hil.host.build import GENERATED

    xcp = measure_xcp(elf=elf, timing_path=timing_path, context=GENERATED / "dg_context.json")
    from hil.budget.wcet_check import budget_bounds

    return BudgetReport(controller, timing_path, share, goal_cycles, rows, tasks, host, section_sizes(elf), honest,
                        warm, ratios, static_stack(elf), locked, xcp, budget_bounds(controller, elf, timing_path))


def static_stack(elf: Path) -> dict[str, int]:
    """The compiler's frame size per function (-fstack-usage, the .su files beside the ELF), largest first."""
    out: dict[str, int] = {}
    for su in elf.parent.glob("*.su"):
        for line in su.read_text().splitlines():
            parts = line.split("\t")
            if len(parts) >= 2 and parts[1].strip().isdigit():
                out[parts[0].rsplit(":", 1)[-1]] = int(parts[1])
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _scenario_row(r: ScenarioBudget, goal_cycles: float) -> str:
    gov, frm = r.governor, r.frames
    return (f"| {r.scenario} | {gov['intervals']} ({gov['without_step']}) | {gov['tooth_worst_cycles']:.0f} | "
            f"{gov['tooth_p99_cycles']:.0f} | {gov['tooth_mean_cycles']:.0f} | "
            f"{'yes' if gov['tooth_worst_cycles'] <= goal_cycles else 'NO'} | "
            f"{gov['worst_cycles']:.0f} | {gov['p99_cycles']:.0f} | "
            f"{gov['mean_cycles']:.0f} | {gov['worst_share_pct']:.3f} | {frm['worst_cycles']:.0f} | "
            f"{frm['mean_cycles']:.0f} | {frm['worst_share_pct']:.3f} |")


def _comparison(report: BudgetReport) -> str:
    comp, host = report.tasks, report.host
    ratio = comp["DOLMPC"]["task_mean"] / comp["DOLMMPC"]["task_mean"]

    def row(name: str) -> str:
        h = host[name]
        c = comp.get(name)
        target = (f"{c['task_mean']:.0f} | {c['task_max']:.0f} | {c['task_mean'] / 150.0:.1f}" if c
                  else "(not on the ECU) | | ")
        label = "PID (SIMC, textbook reference)" if name == "PID" else name
        return f"| {label} | {target} | {h.mean_us:.1f} | {h.median_us:.1f} |"

    return ("\n\n## The computation comparison (governor task per control step, " + report.scenarios[0].scenario
            + ")\n\n"
            "| controller | e200z4 cycles mean | max | us at 150 MHz | host float mean (us) | median (us) |\n"
            "| --- | --- | --- | --- | --- | --- |\n"
            + "\n".join(row(n) for n in COMPARED)
            + f"\n\nDOLMPC / DOLMMPC cycle ratio on the target: {ratio:.2f}; host float ratio: "
            f"{host['DOLMPC'].mean_us / host['DOLMMPC'].mean_us:.2f}. Plain tooth handler: "
            f"{comp['DOLMMPC']['tooth_plain']:.0f} cycles (mean of every call without a governor step, the gap "
            f"included: {comp['DOLMMPC']['tooth_mean']:.0f}). Host float: Python and numpy on this machine, closed loop "
            "over the same scenario (DONMPC: scipy SLSQP, warm-started).\n")


def _honest(report: BudgetReport) -> str:
    rows = report.honest or []
    if not rows:
        return ""
    g = report.goal_cycles
    cache = "warm (kept between interrupts)" if report.warm else "cold at every interrupt (whatever its source)"
    if report.locked_bytes:
        cache += (f" but for the {report.locked_bytes} B of the governor's hottest code lines the port locks in it "
                  "(a profile of a fault-free run)")
    lines = [
        "## All CPU work per 120 deg window (interrupts, port layer, memory system)\n",
        f"Every interrupt entered through the port layer's IVOR4 code (firmware/port/dg_port_isr.S), the work split of "
        f"firmware/port/dg_port_hw.h (eTPU capture and eDMA into RAM, one control-point interrupt per 120 deg, "
        f"FlexCAN receive, PIT background every 10 ms), the memory system of hil/e200z4_timing.toml [memory] with the instruction "
        f"cache {cache}; windows of 120 deg of crank angle starting at every interrupt. Goal: worst <= {g:.0f} cycles "
        f"with the memory system; the runs \"{XCP_LABEL.strip(' +')}\" with an XCP tool attached (its session's commands "
        f"as receive interrupts, one a ms from the start, then a poll every 10 ms; the DAQ list of 4 signals at every "
        f"control step): worst <= {XCP_GOAL_CYCLES:.0f} once the DAQ list runs (the windows after the session's last "
        f"command; in brackets the worst while the session connects). Control point: the control-point interrupt's worst.\n",
        "| run | windows | worst | p99 | mean | control point | worst without memory | p99 | mean | "
        "worst share of 150 MHz x h (%) | within goal | misses in worst | worst window holds |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        s = r.summary
        label = r.label + (f" (while the session connects: {s['worst_with_session']:.0f})"
                           if "worst_with_session" in s else "")
        lines.append(f"| {label} | {s['windows']} | {s['worst']:.0f} | {s['p99']:.0f} | {s['mean']:.0f} | "
                     f"{s.get('control_worst', 0):.0f} | "
                     f"{s['worst_own']:.0f} | {s['p99_own']:.0f} | {s['mean_own']:.0f} | {s['worst_share_pct']:.3f} | "
                     f"{'yes' if s['within_goal'] else 'NO'} | {s['worst_misses']} | {s['worst_events']} |")
    worst = max(rows, key=lambda r: r.summary["worst"])
    total = sum(worst.breakdown.values())
    lines += ["", f"### The worst window ({worst.label}: {worst.summary['worst']:.0f} cycles, at "
                  f"{worst.summary['worst_at_s']:.3f} s on the ECU's timer)\n",
              "| part | cycles | share |", "| --- | --- | --- |"]
    lines += [f"| {k} | {v} | {v / total:.0%} |" for k, v in worst.breakdown.items()]
    lines += ["", "Its path, the functions it ran by their own cycles (memory stalls not included; inlined code in "
                  "its caller): " + ", ".join(f"{k} {v}" for k, v in worst.path) + "."]
    fault_free = [r for r in rows if " + " not in r.label]
    lat = [(r.label, r.latency) for r in rows if r.latency is not None]
    if lat:
        from hil.budget.latency import latency_section

        lines += ["", latency_section(lat, MASKED_GOAL_US)]
    if fault_free:
        ff = max(fault_free, key=lambda r: r.summary["worst"])
        lines += ["", f"The worst fault-free window ({ff.label}: {ff.summary['worst']:.0f} cycles): "
                      + ", ".join(f"{k} {v}" for k, v in ff.breakdown.items()) + "; path: "
                      + ", ".join(f"{k} {v}" for k, v in ff.path) + "."]
    boots = [r for r in rows if r.summary.get("boot_cycles")]
    if boots:
        lines += ["", "### From reset (firmware/port/dg_port_start.S, dg_port_start.c)\n",
                  "The firmware runs from the RCHW's reset vector: the SRAM's ECC initialised, .data copied and .bss "
                  "cleared, the core's vectors, the cache on and its lines locked, INTC, STM, PIT, eDMA, eTPU and "
                  "FlexCAN set up, the ECU initialised, interrupts on. The emulator sets none of it up.\n",
                  "| run | cycles from reset to the idle loop | ms at 150 MHz | first control point with a step (cycles) |",
                  "| --- | --- | --- | --- |"]
        lines += [f"| {r.label} | {r.summary['boot_cycles']} | {r.summary['boot_cycles'] / 150e3:.2f} | "
                  f"{r.summary['first_step_cycles']} |" for r in boots]
    stack: dict[str, int] = {}
    for r in rows:
        for k, v in r.stack.items():
            stack[k] = max(stack.get(k, 0), v)
    lines += ["", "### Stack per interrupt (deepest measured in the emulator over every run, bytes)\n",
              "| entry | deepest stack |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in stack.items()]
    if report.stack_static:
        top = ", ".join(f"{k} {v}" for k, v in list(report.stack_static.items())[:6])
        lines.append(f"\nLargest frames (-fstack-usage): {top} bytes.")
    if report.ratios:
        lines += ["", "### DOLMPC / DOLMMPC (governor task cycles, mean per step)\n",
                  "| scenario | ratio |", "| --- | --- |"]
        lines += [f"| {k} | {v:.2f} |" for k, v in report.ratios.items()]
    return "\n".join(lines) + "\n\n"


def deepest_stack(report: BudgetReport) -> int:
    return max((v for r in report.honest or () for v in r.stack.values()), default=0)


def render(report: BudgetReport) -> str:
    """The report as Markdown.

    Parameters
    ----------
    report : BudgetReport
        The measures (:func:`collect`).

    Returns
    -------
    str
        The Markdown text.
    """
    sec = report.sections
    flash, ram = memory_use(sec)
    stack = deepest_stack(report)
    timing = "e200z4 timing" if report.timing is None else f"timing {report.timing}"
    return (f"# Cycle budget ({report.controller} firmware, {timing}, 150 MHz)\n\n" + _honest(report) +
            "## The entry points called directly (no interrupts, no memory system)\n\n"
            f"Per 120 deg interval (in brackets: intervals without a governor step, i.e. before the first step "
            f"after sync or while stopped, cut at one interval's teeth). Teeth + task = the tooth handler calls "
            f"with the governor task, against the goal of {report.goal_cycles:.0f} cycles; speed governor = those "
            f"plus the cam, boost, telegraph and background handlers, against the budget of {report.share:.0%} of "
            f"150 MHz x h(k); CAN = the whole frame handlers (E2E, unpacking, packing) around them.\n\n"
            "| scenario | intervals | teeth + task worst | p99 | mean | within goal | governor worst | p99 | mean | "
            "worst share (%) | with CAN worst | mean | worst share (%) |\n"
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
            + "\n".join(_scenario_row(r, report.goal_cycles) for r in report.scenarios) +
            f"\n\nELF: .text {sec.get('.text', 0)} B, .rodata {sec.get('.rodata', 0)} B, .data {sec.get('.data', 0)} B, "
            f".bss {sec.get('.bss', 0)} B: flash {flash} B of {FLASH_BYTES} ({flash / FLASH_BYTES:.2%}), "
            f"RAM {ram + stack} B of {RAM_BYTES} ({(ram + stack) / RAM_BYTES:.2%}) with the deepest interrupt stack "
            f"({stack} B; {ram} B without).\n" + _comparison(report) + _xcp(report))


def _xcp(report: BudgetReport) -> str:
    from hil.budget.xcp import xcp_section

    return ("\n" + xcp_section(report.xcp) if report.xcp else "") + _wcet(report)


def _wcet(report: BudgetReport) -> str:
    from hil.budget.wcet_check import budget_section

    return "\n" + budget_section(report) if report.wcet else ""


def write_report(report: BudgetReport, out: Path) -> str:
    """Write ``out/budget.md``.

    Parameters
    ----------
    report : BudgetReport
        The measures (:func:`collect`).
    out : Path
        The output folder.

    Returns
    -------
    str
        The text written.
    """
    from hil.files import write_text

    text = render(report)
    write_text(out / "budget.md", text)
    return text
