"""The static bound (:mod:`hil.budget.wcet`) checked on a replay: each handler's bound beside its
measured worst, every bounded loop's head runs per entry and every call the bound leaves out counted
in the emulator (unicorn code hooks), and the report (``dieselgov wcet``, ``build/budget/wcet.md``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hil.budget.cfg import table_functions
from hil.budget.loops import bound_loops
from hil.budget.wcet import (VECTORS, Analysis, AnalysisError, Bound, by_function, handler_bounds, law_function,
                             prices)


class LoopCounter:
    """Counts, in the emulator, how often each bounded loop's heads run per entry (unicorn code hooks on
    the heads and on the last instruction of every block that leads to one); :attr:`worst` is the
    most seen per loop, keyed by (function, head address)."""

    def __init__(self, emu, a: Analysis, names: list[str]):
        from unicorn import UC_HOOK_CODE

        self.loops: dict[tuple[str, int], object] = {}
        self.worst: dict[tuple[str, int], int] = {}
        self._state: dict[tuple[str, int], list] = {}
        self.excluded_runs: dict[str, int] = {}  # the calls the bound leaves out: how often they ran
        for n in a.excluded:
            addr = a.image.addresses.get(n)
            if addr is not None:
                self.excluded_runs[n] = 0
                emu.uc.hook_add(UC_HOOK_CODE, self._excluded, n, addr, addr)
        for n in names:
            fn = a.function(n)
            for lp in fn.loops:
                if lp.part_of is not None or lp.bound is None:
                    continue
                key = (n, lp.header)
                self.loops[key], self.worst[key] = lp, 0
                st = self._state[key] = [None, 0]  # the last predecessor seen, the count in this entry
                heads = set(lp.heads) | {h for m in lp.merged for h in m.heads}
                entries, counted = set(lp.entries), set(lp.counted)
                preds = {b for b in fn.blocks for d, _ in fn.blocks[b].succs if d in heads}
                for b in preds:
                    last = fn.blocks[b].ins[-1].addr
                    emu.uc.hook_add(UC_HOOK_CODE, self._pred, (st, b), last, last)
                for h in heads:
                    emu.uc.hook_add(UC_HOOK_CODE, self._head, (key, st, h, entries, counted), h, h)

    def _excluded(self, uc, address, size, name) -> None:
        self.excluded_runs[name] += 1

    @staticmethod
    def _pred(uc, address, size, user) -> None:
        user[0][0] = user[1]

    def _head(self, uc, address, size, user) -> None:
        key, st, h, entries, counted = user
        edge = (st[0], h)
        if edge in counted:
            st[1] += 1
        elif edge in entries or st[0] is None:
            st[1] = 1
        st[0] = None
        if st[1] > self.worst[key]:
            self.worst[key] = st[1]


class AccessCheck:
    """Wraps the emulator's memory model: each fetch's and each data access's stall, as the measurement
    charges it, against what the bound assumed for that line or that instruction (its region's cold
    price; an address the analysis could not place at the dearest region's)."""

    def __init__(self, emu, a: Analysis, names: list[str]):
        from unicorn.ppc_const import UC_PPC_REG_PC

        self.emu, self.uc, self.pc, self.p = emu, emu.uc, UC_PPC_REG_PC, a.prices
        self.assumed: dict[int, tuple] = {}
        self.code: set[int] = set()  # the instructions of the bounded functions
        for n in names:
            fn = a.function(n)
            self.assumed.update(fn.access_at)
            self.code.update(i.addr for b in fn.blocks.values() for i in b.ins)
        self.checked = 0
        self.unplaced = 0  # accesses by an instruction of a bounded function the analysis saw none at
        self.over: list[str] = []
        mem = emu.memory
        self._fetch, self._load, self._store = mem.fetch, mem.load, mem.store
        mem.fetch, mem.load, mem.store = self.fetch, self.load, self.store

    def _note(self, what: str) -> None:
        if len(self.over) < 10:
            self.over.append(what)

    def fetch(self, addr: int) -> int:
        from hil.budget.memory import MemoryModel

        cost = self._fetch(addr)
        if self.emu.booting:  # the start-up (the cache off, the lines not yet locked): no handler runs
            return cost
        line = addr >> self.p.shift
        allowed = 0 if line in self.p.locked else self.p.fetch.get(MemoryModel.region(addr), 0)
        self.checked += 1
        if cost > allowed:
            self._note(f"fetch of {addr:#x}: {cost} stall cycles > {allowed} assumed")
        return cost

    def _data(self, kind: str, addr: int, cost: int) -> int:
        pc = self.uc.reg_read(self.pc)
        a = self.assumed.get(pc)
        if a is None:  # the harness's set-up (dg_b_init), outside every handler; or an access the analysis missed
            self.unplaced += pc in self.code
            return cost
        self.checked += 1
        region = a[1]
        table = self.p.load if kind == "load" else self.p.store
        unknown = self.p.load_unknown if kind == "load" else self.p.store_unknown
        allowed = unknown if region is None else table[region]
        if cost > allowed:
            self._note(f"{kind} of {addr:#x} at {pc:#x}: {cost} stall cycles > {allowed} assumed ({region or 'unplaced'})")
        return cost

    def load(self, addr: int) -> int:
        return self._data("load", addr, self._load(addr))

    def store(self, addr: int) -> int:
        return self._data("store", addr, self._store(addr))


@dataclass
class HandlerRow:
    """One handler: its bound (None: loops without one), the measured worst, the events measured."""

    handler: str
    kind: str
    bound: Bound | None
    measured: int
    events: int

    @property
    def ratio(self) -> float | None:
        return self.bound.cycles / self.measured if self.bound and self.measured else None


@dataclass
class WcetReport:
    rows: list[HandlerRow]
    loops: list[tuple[str, int, int, int, str]]  # (function, head, bound, observed, source)
    unbounded: str  # the analysis' message for the loops without a bound ("" when none)
    law: str | None
    scenario: str
    excluded: dict = field(default_factory=dict)  # call left out of the bound -> (its reason, runs in the replay)
    xcp_tool: bool = False
    access_over: list = field(default_factory=list)  # accesses that stalled more than the bound assumed
    accesses: tuple[int, int] = (0, 0)  # (checked, by an instruction outside the bounded functions)

    @property
    def violations(self) -> list[str]:
        """Measured handlers above their bound, loops above theirs: the analysis is wrong."""
        out = [f"{r.handler}: measured {r.measured} cycles > bound {r.bound.cycles}" for r in self.rows
               if r.bound is not None and r.measured > r.bound.cycles]
        out += [f"loop at {h:#x} in {f}: {seen} head runs in one entry > its bound {b} ({src})"
                for f, h, b, seen, src in self.loops if seen > b]
        out += [f"{n} ran {runs} times, which the bound leaves out ({why})"
                for n, (why, runs) in self.excluded.items() if runs]
        out += self.access_over
        if self.accesses[1]:
            out.append(f"{self.accesses[1]} accesses by instructions of the bounded functions the analysis saw none at")
        return out


def check_replay(controller: str, scenario, *, timing_path: Path | None = None, law_all: bool = False,
                 inputs=None, elf: Path | None = None, xcp_tool: bool = False,
                 loop_bounds: dict | None = None, teeth=None) -> WcetReport:
    """The handlers' bounds beside a replay's measured worst, and every bounded loop's head runs per
    entry counted in the same replay (:func:`hil.budget.isr.measure_isr`, cold, locked lines as there).

    Parameters
    ----------
    controller : str
        The firmware law the replay runs (its step function is the law in force for the bound).
    scenario : Scenario
        The replayed operating condition (a short one: the replay runs in unicorn).
    timing_path : Path, optional
        The timing file (the bound and the measurement price alike).
    law_all : bool
        Bound the law dispatch over every law of ``dg_laws`` instead of the law in force.
    xcp_tool : bool
        Bound with an XCP tool attached (not without :data:`NO_TOOL_CALLS` and :data:`NO_TOOL_LOOPS`;
        its loops are not all bounded yet).
    loop_bounds : dict, optional
        Another loop-bound table (default :data:`LOOP_BOUNDS`).
    teeth : callable, optional
        The captured tooth pattern (:class:`hil.budget.isr.RandomTeeth`), as :func:`measure_isr` takes it.
    inputs : tuple, optional
        The recorded inputs (:func:`hil.budget.replay.record_inputs`), recorded when None.
    elf : Path, optional
        The ELF (default :func:`hil.budget.elf.build_elf`).

    Returns
    -------
    WcetReport
    """
    from controllers.registry import firmware_code
    from hil.budget.elf import build_elf
    from hil.budget.emulator import Emulator
    from hil.budget.isr import KINDS, locked_lines, measure_isr
    from hil.budget.memory import MemoryModel, load_memory
    from hil.host.build import load

    elf = elf or build_elf()
    cfg = load_memory(timing_path)
    locked = locked_lines(controller, timing_path) if cfg.icache_locked_bytes else frozenset()
    a = Analysis(elf, prices(timing_path, locked=locked), loop_bounds, xcp_tool=xcp_tool)
    law = None if law_all else law_function(a, firmware_code(controller, load("release").lib))
    handlers = table_functions(a.image, VECTORS)
    unbounded = ""
    bounds: dict[str, Bound | None] = {h: None for h in handlers}
    try:
        bounds.update(handler_bounds(a, law=law))
    except AnalysisError as exc:
        unbounded = str(exc)
    names = a.reachable(a.root, {} if law is None else {"dg_gov_step": (law,)})
    for n in names:  # the loops that have a bound, for the count (prepare stops at the first failure's report)
        fn = a.function(n)
        if not getattr(fn, "_bounded", False):
            bound_loops(fn, a.table, a.lines)
            fn._bounded = True
    emu = Emulator(elf, memory=MemoryModel(cfg))
    counter = LoopCounter(emu, a, names)
    access = AccessCheck(emu, a, names)
    b = measure_isr(controller, scenario, inputs=inputs, emulator=emu, timing_path=timing_path, teeth=teeth)
    rows = []
    sources = vector_sources(a.image)
    for h in handlers:
        v = sources.get(h)
        evs = [e.cycles for e in b.events if e.kind == v]
        rows.append(HandlerRow(h, KINDS.get(v, "spurious" if v is None else str(v)), bounds[h], max(evs, default=0),
                               len(evs)))
    loops = sorted((f, hd, lp.bound, counter.worst[(f, hd)], lp.source) for (f, hd), lp in counter.loops.items())
    excluded = {n: (why, counter.excluded_runs.get(n, 0)) for n, why in a.excluded.items()}
    return WcetReport(rows, loops, unbounded, law, scenario.name, excluded, xcp_tool, access.over,
                      (access.checked, access.unplaced))


def render(r: WcetReport) -> str:
    """The report as Markdown: the handlers' bounds beside their measured worst, the loops."""
    law = f"the law in force ({r.law})" if r.law else "every law of dg_laws"
    lines = ["## Static bound per handler (hil/budget/wcet.py)\n",
             f"IPET over each function's CFG from the ELF, always-miss instruction fetch but the locked lines, cold "
             f"accesses by region, the law dispatch resolved to {law}; measured: the replay of {r.scenario} "
             "(cold at each control point, as the budget).\n",
             "| handler | interrupt | bound (cycles) | instructions on the worst path | measured worst | calls | "
             "bound / measured |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for h in r.rows:
        b = h.bound
        lines.append(f"| {h.handler} | {h.kind} | {b.cycles if b else 'not bounded'} | "
                     f"{b.instructions if b else ''} | {h.measured} | {h.events} | "
                     f"{f'{h.ratio:.2f}' if h.ratio else ''} |")
    for h in r.rows:
        if h.bound is not None:
            top = list(by_function(h.bound).items())[:6]
            lines.append(f"\nWhere {h.handler}'s bound goes (cycles on its worst path by function, own code): "
                         + ", ".join(f"{k} {v}" for k, v in top) + ".")
    if r.unbounded:
        lines += ["", f"Not bounded: {r.unbounded}"]
    if not r.xcp_tool:
        lines += ["", "Without an XCP tool attached: the bound leaves out " + "; ".join(
            f"{n} ({why}; ran {runs} times in the replay)" for n, (why, runs) in r.excluded.items())
            + ", and the XCP slave's loops over a session's state run no iteration (hil.budget.wcet.NO_TOOL_LOOPS)."]
    lines += ["", "### Loop bounds (head runs per entry) and the most the replay ran\n",
              "| function | head | bound | seen | from |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {f} | {h:#x} | {b} | {seen} | {src} |" for f, h, b, seen, src in r.loops]
    lines += ["", f"Memory: {r.accesses[0]} fetches and accesses of the replay checked against the prices the bound "
                  f"assumed; {len(r.access_over)} above."]
    bad = r.violations
    if bad:
        lines += ["", "**The analysis is wrong:** " + "; ".join(bad)]
    return "\n".join(lines) + "\n"


def worst_by_kind(b) -> dict[str, int]:
    """The most cycles one interrupt of each kind took in a replay (:class:`hil.budget.isr.IsrBudget`)."""
    from hil.budget.isr import KINDS

    out: dict[str, int] = {}
    for e in b.events:
        k = KINDS.get(e.kind, str(e.kind))
        out[k] = max(out.get(k, 0), e.cycles)
    return out


def budget_bounds(controller: str, elf: Path, timing_path: Path | None = None) -> tuple[dict, str]:
    """Each interrupt kind's static bound for the budget report (the law in force, no XCP tool, the locked
    lines free): ({kind: Bound or None}, the analysis' message when a handler has none)."""
    from controllers.registry import firmware_code
    from hil.budget.isr import KINDS, locked_lines
    from hil.budget.memory import load_memory
    from hil.host.build import load

    locked = locked_lines(controller, timing_path) if load_memory(timing_path).icache_locked_bytes else frozenset()
    a = Analysis(elf, prices(timing_path, locked=locked))
    handlers = table_functions(a.image, VECTORS)
    try:
        bounds = handler_bounds(a, law=law_function(a, firmware_code(controller, load("release").lib)))
    except AnalysisError as exc:
        return {k: None for k in KINDS.values()}, str(exc)
    sources = vector_sources(a.image)
    return {KINDS[sources[h]]: bounds[h] for h in handlers if sources.get(h) in KINDS}, ""


def vector_sources(image) -> dict[str, int]:
    """Each handler of the INTC's vector table by the source it serves: the table's entry at each source
    of :data:`hil.budget.isr.KINDS` (the port's three; the rest of the table is the spurious handler)."""
    from hil.budget.cfg import _read_word
    from hil.budget.isr import KINDS

    base = image.symbols[VECTORS].value
    by_addr = {s: n for s, _, n in image.functions}
    return {by_addr[w]: v for v in KINDS if (w := _read_word(image, base + 4 * v)) in by_addr}


def budget_over(report) -> list[str]:
    """The interrupt kinds whose measured worst over every run of a budget report exceeds its bound."""
    bounds, _ = report.wcet or ({}, "")
    out = []
    for kind, b in bounds.items():
        worst = max((r.worst_kind.get(kind, 0) for r in report.honest or ()), default=0)
        if b is not None and worst > b.cycles:
            out.append(f"{kind}: measured {worst} cycles > its static bound {b.cycles}")
    return out


def budget_section(report) -> str:
    """The budget report's table of the static bound per interrupt beside the worst over every run."""
    bounds, message = report.wcet
    lines = ["## Static bound per interrupt (hil/budget/wcet.py, `dieselgov wcet`)\n",
             "The handler's bound (IPET, always-miss fetch but the locked lines, cold accesses, the law in force, "
             "no XCP tool) beside the most cycles one interrupt of that kind took in any run above.\n",
             "| interrupt | bound | measured worst | bound / measured |", "| --- | --- | --- | --- |"]
    for kind, b in bounds.items():
        worst = max((r.worst_kind.get(kind, 0) for r in report.honest or ()), default=0)
        ratio = f"{b.cycles / worst:.2f}" if b is not None and worst else ""
        lines.append(f"| {kind} | {b.cycles if b is not None else 'not bounded'} | {worst} | {ratio} |")
    if message:
        lines += ["", f"Not bounded: {message}"]
    over = budget_over(report)
    if over:
        lines += ["", "**The analysis is wrong:** " + "; ".join(over)]
    return "\n".join(lines) + "\n"
