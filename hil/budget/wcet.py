"""A static worst-case bound of each interrupt handler of the PowerPC budget ELF, beside the replays'
measured worst (``dieselgov wcet``).

The bound of a function is the longest path through its CFG (:mod:`hil.budget.cfg`) by IPET: an
integer linear program over the edges' execution counts (flow conservation, one entry, each loop's
heads at most its bound per entry, :mod:`hil.budget.loops`), maximising the cycles; a call costs its
callee's bound (context-insensitive; recursion is an error). A handler's bound is that of
``dg_ivor4`` (the IVOR4 code, plus the core's entry at the timing table's price) with its ``bctrl`` resolved to the
handler's entry of ``dg_port_vectors``, and the law dispatch of ``dg_gov_step`` to the law in force
(or to every law of ``dg_laws``).

Prices, the same the measurement uses:

* each instruction's own cycles: the emulator's class (:func:`hil.budget.timing._category`) and the
  timing file's ``[cycles]``; a branch's on its edges (taken / untaken, as the emulator settles it);
* instruction fetch: always a miss, each cache line a block's code spans once per run of the block,
  at the memory model's price of a fetch into an invalidated memory system (the flash's array access
  and the beats), but for the lines the port locks (:func:`hil.budget.isr.locked_lines`): 0;
* loads and stores: the memory model's price of a cold access to the region the value analysis finds
  for the address (flash, SRAM, a peripheral; the stack: SRAM); an address it cannot place is priced
  at the dearest region's (a peripheral's read: the port's transmit path reads the buffers' CS at a
  computed address).

Each of these assumptions is checked on the replays (:func:`hil.budget.wcet_check.check_replay`): every loop's head runs
per entry, every access's region and every fetch's price are compared with what the bound assumed,
and a measured handler above its bound is an error (the analysis is wrong).
"""

from __future__ import annotations

import dataclasses

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hil.budget.cfg import AnalysisError, Function, INDIRECT_CALLS, build_function, table_functions
from hil.budget.loops import SourceLines, base_name, bound_loops, preorder

# loop bounds from the source: "file: text" (the loop whose statement's line holds the text, wherever gcc
# inlined it) or a function (gcc's clone suffixes dropped) -> (N iterations of the loop's body at most per
# entry, the reason[, "one": the function's loops are one source loop])
LOOP_BOUNDS: dict[str, tuple] = {
    "dg_isr_crank": (70, "the drain takes one captured edge per iteration; at most 63 teeth and 7 cam edges "
                         "wait (ring_fill modulo the rings' 64 and 8 words, firmware/port/dg_port_isr.c)", "one"),
    "dg_port_isr.c: for (i = 0U; i < n; i++)": (11, "can_tx's frames: n is what dg_comm_step/rx/background "
                                                    "returned, at most DG_COMM_TX_FRAMES = 3 + 8 "
                                                    "(firmware/include/dg_comm.h)"),
    "dg_port_isr.c: for (tries = 0U;": (24, "can_tx's search for a free transmit buffer: tries < DG_CAN_MBS - "
                                           "DG_CAN_MB_TX = 32 - 8 (firmware/port/dg_port_hw.h)"),
    "e2e_crc": (7, "dg_crc8_j1850 over the 2 ID bytes, then bytes 1..7 (firmware/src/dg_comm.c)"),
    "dg_fixed.h: q1 -= 1U;": (2, "dg_udiv64_u32's first digit: Knuth's algorithm D, the estimate exceeds the "
                                 "digit by at most 2 (TAOCP vol. 2, 4.3.1, Theorem B)"),
    "dg_fixed.h: q0 -= 1U;": (2, "dg_udiv64_u32's second digit: as the first (Theorem B)"),
    "dg_fixed.h: while ((s * s) > tt)": (2, "dg_isqrt64: s >= floor(sqrt(tt)) and within 2 after the two Newton "
                                            "steps (firmware/include/dg_fixed.h, firmware/README.md P7)"),
    "dg_fixed.h: while ((r * r) > t)": (2, "dg_isqrt64: r is floor(sqrt(t)) + 0..2 after the Newton step on the "
                                           "whole value (firmware/README.md P7)"),
    "dg_crank_count_phase": (65, "k <= kmax, and kmax > DG_CRANK_ALIAS_MAX = 64 returns before the loop "
                                 "(firmware/src/dg_crank_check.c)"),
    "dg_crank_classify_synced": (2, "held_noise (inlined): i < hold_n <= DG_CRANK_HINT_TEETH = 2 (hold_n grows "
                                    "only below it, firmware/src/dg_crank_check.c)"),
    "dg_crank_take_position": (719, "skip_positions (inlined): i <= n and from + n < 2 teeth <= 2 "
                                    "DG_CRANK_MAX_TEETH = 720 (firmware/src/dg_crank_track.c)"),
    "dg_crank_fit": (511, "j <= lost + 1 with lost_edges <= 2 x 255 (DG_CRANK_MAX_LOST added to the frame "
                          "counts taken, firmware/src/dg_crank_check.c)"),
    # DOLMPC's horizons (firmware/src/dg_law_dolmpc.c; DG_P and DG_M from the generated headers)
    "dg_law_dolmpc.c: for (i = 0U; i < DG_P; i++)": ("DG_P", "i < DG_P"),
    "dg_law_dolmpc.c: for (i = 1U; i <= DG_P; i++)": ("DG_P", "1 <= i <= DG_P"),
    "dg_law_dolmpc.c: for (k = 0U; k < DG_M; k++)": ("DG_M", "k < DG_M"),
    "dg_law_dolmpc.c: for (j = 0U; (j + k + delay) < DG_P; j++)": ("DG_P", "j < DG_P - k - delay"),
    "dg_law_dolmpc.c: for (j = 0U; (j + DG_M + delay) < DG_P; j++)": ("DG_P", "j < DG_P - DG_M - delay"),
    "dg_law_dolmpc.c: for (; (j + k + delay) < DG_P; j++)": ("DG_P", "j < DG_P - k - delay"),
    "dg_law_dolmpc.c: for (l = 0U; l <= k; l++)": ("DG_M", "l <= k < DG_M"),
    "dg_law_dolmpc.c: for (n = DG_M - 1U; n > 0U; n--)": ("DG_M", "n from DG_M - 1 down to 1"),
    "dg_law_dolmpc.c: for (k = 0U; k < n; k++)": ("DG_M", "k < n < DG_M"),
    "dg_law_dolmpc.c: top |= dolmpc_mag(v);": ("DG_M", "the l loop around it (line 284: l <= k < DG_M)"),
}
# without an XCP tool attached (the default): the calls that are not made, and the XCP slave's loops over a
# session's state (no session: none of them iterates); both checked on the replays (which run without one)
NO_TOOL_CALLS = {
    "dg_comm_xcp_rx": "XCP command frames come from a tool",
    "dg_xcp_stage_pending": "dg_xcp_tick calls it only while connected",
    "dg_xcp_stage_abandon": "dg_xcp_tick calls it only while connected",
    "dg_cal_derive": "commit calls it only when dg_xcp_commit switched a staged calibration: nothing is staged",
    **{f: "dg_xcp_commit calls it only past its return at n_runs == 0 (nothing staged); its other callers are "
          "the command path's and dg_xcp_stage_abandon's" for f in ("dg_xcp_obj_find", "dg_xcp_rule_holds",
                                                                    "obj_whole", "run_remove")},
}
NO_TOOL_LOOPS = {
    "dg_xcp_commit": (0, "no tool: returns at n_runs == 0 (nothing staged) before its loops"),
    "dg_xcp_event": (0, "no tool: returns at connected == 0 before its loops"),
    "dg_comm_xcp_step": (0, "no tool: n = dg_xcp_event(...) = 0"),
}
# functions whose byte count is the third argument (r5): each call priced with its own count, a constant at the
# call site or the caller's bound here
SIZE_ARGUMENT = ("memset", "memcpy")
SIZE_BOUNDS: dict[str, tuple[int, str]] = {
    "dg_comm_xcp_step": (8, "dto_len[i] <= DG_XCP_MAX_DTO = 8 (firmware/src/dg_xcp.h)"),
    "dg_xcp_event": (7, "odt_packet (inlined): k + e->size <= DG_XCP_MAX_DTO = 8 with k >= 1"),
}
NO_TOOL_SIZES: dict[str, tuple[int, str]] = {
    "dg_xcp_commit": (0, "no tool: past its return at n_runs == 0"),
}
# the interrupt's entry: the IVOR4 code (the emulator enters it as the core does; the core's own entry is added
# at the timing table's exception_entry, as the emulator charges it)
ROOTS = ("dg_ivor4",)
VECTORS = "dg_port_vectors"
LAWS = "dg_laws"


@dataclass(frozen=True)
class Prices:
    """What the bound charges: the timing table, the fetch of a line and a cold access by region."""

    timing: dict
    fetch: dict  # region -> cycles of a line fill (flash, sram)
    load: dict  # region -> stall cycles of a cold load (flash, sram, peripheral, stack)
    store: dict
    locked: frozenset = frozenset()  # line numbers the port locks
    shift: int = 5

    @property
    def load_unknown(self) -> int:  # an address the value analysis cannot place: the dearest region
        return max(self.load.values())

    @property
    def store_unknown(self) -> int:
        return max(self.store.values())


def prices(timing_path: Path | None = None, *, memory: bool = True, locked=frozenset()) -> Prices:
    """The prices of the timing file (default the e200z4's): ``[cycles]`` and, with ``memory``, the
    ``[memory]`` model's costs of a cold fetch and a cold access per region (a fresh model, invalidated)."""
    from hil.budget.emulator import load_timing
    from hil.budget.memory import FLASH, PERIPHERAL, SRAM, MemoryModel, load_memory

    timing = load_timing(timing_path)
    regions = ("flash", "sram", "peripheral", "stack")
    if not memory:
        zero = {r: 0 for r in regions}
        return Prices(timing, zero, zero, zero)
    cfg = load_memory(timing_path)
    probe = {"flash": FLASH[0] + 0x1_0000, "sram": SRAM[0], "peripheral": PERIPHERAL + 0x3FF4_8000, "stack": SRAM[0]}

    def cold(op: str, region: str) -> int:
        m = MemoryModel(cfg)
        m.invalidate()
        return getattr(m, op)(probe[region])

    return Prices(timing, {r: cold("fetch", r) for r in ("flash", "sram")},
                  {r: cold("load", r) for r in regions}, {r: cold("store", r) for r in regions},
                  frozenset(locked), cfg.line_bytes.bit_length() - 1)


@dataclass
class Bound:
    """A function's bound: cycles and the instructions of the worst path, the blocks' counts on it."""

    name: str
    cycles: int
    instructions: int
    counts: dict = field(default_factory=dict)  # block start -> executions on the worst path
    callees: dict = field(default_factory=dict)  # block start -> the bound of the call (or tail call) it makes


def by_function(b: Bound, _memo: dict | None = None) -> dict[str, int]:
    """The cycles of a bound's worst path by the function they are spent in (its own code, not its
    callees'), largest first: where the bound goes."""
    memo = {} if _memo is None else _memo
    if id(b) in memo:
        return memo[id(b)]
    out: dict[str, int] = {}
    own = b.cycles
    for blk, cb in b.callees.items():
        n = b.counts.get(blk, 0)
        if n and cb.name:
            own -= n * cb.cycles
            for k, v in by_function(cb, memo).items():
                out[k] = out.get(k, 0) + n * v
    out[b.name] = out.get(b.name, 0) + own
    memo[id(b)] = dict(sorted(out.items(), key=lambda kv: -kv[1]))
    return memo[id(b)]


class Analysis:
    """The bound of the ELF's functions.

    Parameters
    ----------
    elf : Path
        The PowerPC ELF (:func:`hil.budget.elf.build_elf`).
    prices : Prices
        What an instruction, a fetch and an access cost (:func:`prices`).
    loop_bounds : dict, optional
        The loop bounds from the source (default :data:`LOOP_BOUNDS`).
    """

    def __init__(self, elf: Path, prices: Prices, loop_bounds: dict | None = None, *, xcp_tool: bool = False):
        from codegen.elf import read_elf
        from hil.host.build import FIRMWARE, GENERATED

        self.elf = Path(elf)
        self.image = read_elf(self.elf)
        self.prices = prices
        self.table = {k: _resolve(v, GENERATED) for k, v in (LOOP_BOUNDS if loop_bounds is None else loop_bounds).items()}
        self.excluded: dict[str, str] = {}
        self.sizes = dict(SIZE_BOUNDS)
        if not xcp_tool:
            self.table.update(NO_TOOL_LOOPS)
            self.excluded = dict(NO_TOOL_CALLS)
            self.sizes.update(NO_TOOL_SIZES)
        self.functions: dict[str, Function] = {}
        self.lines = SourceLines(self.elf, self.image.addresses,
                                 [FIRMWARE / "src", FIRMWARE / "port", FIRMWARE / "include", GENERATED])
        self._memo: dict[tuple, Bound] = {}

    @property
    def root(self) -> str:
        """The interrupt's entry in this ELF (:data:`ROOTS`)."""
        root = next((r for r in ROOTS if r in self.image.addresses), None)
        if root is None:
            raise AnalysisError(f"{self.elf} has none of the interrupt entries {', '.join(ROOTS)}")
        return root

    def function(self, name: str) -> Function:
        if name not in self.functions:
            self.functions[name] = build_function(self.image, name)
        return self.functions[name]

    def callees(self, name: str, resolve: dict | None = None) -> set[str]:
        """What ``name`` calls (its table calls narrowed by ``resolve``), less the excluded calls."""
        fn = self.function(name)
        out = set()
        for b in fn.blocks.values():
            narrow = resolve and name in resolve and b.ins[-1].flow == "icall"
            calls = [c for c in b.calls if not narrow or c in resolve[name]]
            out.update(calls + ([b.tail] if b.tail else []))
        return {c for c in out if c not in self.excluded}

    def reachable(self, root: str, resolve: dict | None = None) -> list[str]:
        """Every function ``root`` calls, directly or through the resolved tables, itself included."""
        return preorder(root, lambda n: sorted(self.callees(n, resolve), reverse=True))

    def prepare(self, root: str, resolve: dict | None = None) -> None:
        """Build and bound the loops of every function ``root`` reaches.

        Raises
        ------
        AnalysisError
            Loops without a bound, or calls of memset/memcpy without a byte count (all of them named).
        """
        names = self.reachable(root, resolve)
        missing = []
        for n in names:
            fn = self.function(n)
            if not getattr(fn, "_bounded", False):
                fn._unbounded = bound_loops(fn, self.table, self.lines)
                fn._bounded = True
            if base_name(n) not in SIZE_ARGUMENT:
                missing += [f"{n} at {lp.header:#x} ({lp.line or 'no line'})" for lp in fn._unbounded]
            for b in fn.blocks.values():
                for c in b.calls + ([b.tail] if b.tail else []):
                    if base_name(c) in SIZE_ARGUMENT and self._size(n, b) is None:
                        missing.append(f"{c} called from {n} at {b.ins[-1].addr:#x} with a byte count that is not "
                                       "a constant (an entry of hil.budget.wcet.SIZE_BOUNDS)")
        if missing:
            raise AnalysisError(f"{len(missing)} loop(s) reached from {root} without a bound: " + "; ".join(missing)
                                + " (a constant count in CTR, or an entry of hil.budget.wcet.LOOP_BOUNDS with its "
                                "reason)")

    def _size(self, caller: str, b) -> int | None:
        v = b.args.get("r5")
        if v and v[0] == "c":
            return v[1]
        entry = self.sizes.get(base_name(caller))
        return entry[0] if entry else None

    def bound(self, name: str, resolve: dict[str, tuple[str, ...]] | None = None, size: int | None = None,
              _stack=()) -> Bound:
        """The bound of function ``name``; ``resolve`` narrows a table call (function -> its callees);
        ``size``: memset/memcpy's byte count."""
        resolve = resolve or {}
        key = (name, tuple(sorted((k, v) for k, v in resolve.items())), size)
        if key in self._memo:
            return self._memo[key]
        if name in _stack:
            raise AnalysisError(f"recursion: {' -> '.join((*_stack, name))}")
        fn = self.function(name)
        if not getattr(fn, "_bounded", False):
            raise AnalysisError(f"{name}: loops not bounded (Analysis.prepare first)")
        stack = (*_stack, name)

        def cost(b, names: list[str]) -> Bound:
            worst = Bound("", 0, 0)
            for c in names:
                if c in self.excluded:
                    continue
                sz = self._size(name, b) if base_name(c) in SIZE_ARGUMENT else None
                x = self.bound(c, resolve, sz, stack)
                if x.cycles > worst.cycles:
                    worst = x
            return worst

        def call_cost(b) -> Bound:
            narrow = name in resolve and b.ins[-1].flow == "icall"
            names = [c for c in b.calls if not narrow or c in resolve[name]] or b.calls
            return cost(b, names)

        out = _ipet(fn, self.prices, call_cost, lambda b: cost(b, [b.tail]), size)
        self._memo[key] = out
        return out


def _resolve(entry: tuple, generated: Path) -> tuple:
    """A loop-bound entry whose N names a macro of the generated headers or firmware/include (a design's
    horizons): N as the number, the macro's value added to the reason."""
    import re

    n = entry[0]
    if isinstance(n, int):
        return entry
    from hil.host.build import FIRMWARE

    for folder in (Path(generated), FIRMWARE / "include", FIRMWARE / "src"):
        for h in sorted(folder.glob("*.h")):
            m = re.search(rf"^#define {re.escape(n)} +(\d+)U?\b", h.read_text(), re.M)
            if m:
                return (int(m.group(1)), f"{entry[1]} ({n} = {m.group(1)}, {h.name})", *entry[2:])
    raise AnalysisError(f"loop bound {n}: no #define of it in {generated} or firmware/include")


def _block_cost(b, p: Prices) -> tuple[int, int]:
    """(cycles, instructions) of a block's own instructions, fetches and accesses, its branch excluded."""
    t = p.timing
    own = 0
    for ins in b.ins:
        if ins.cat == "branch":
            continue
        own += t[ins.cat] * ins.regs_moved + 1 if ins.cat == "load_multiple" else t[ins.cat]
    lines = {ins.addr >> p.shift for ins in b.ins}
    from hil.budget.memory import MemoryModel

    fetch = sum(p.fetch.get(MemoryModel.region(ln << p.shift), 0) for ln in lines if ln not in p.locked)
    data = 0
    for kind, region, words in b.accesses:
        table, unknown = (p.load, p.load_unknown) if kind == "load" else (p.store, p.store_unknown)
        data += words * (unknown if region is None else table[region])
    return own + fetch + data, len(b.ins)


def _ipet(fn: Function, p: Prices, call_cost, tail_cost, size: int | None = None) -> Bound:
    """The IPET program of ``fn``: ``call_cost(block)`` / ``tail_cost(block)`` the bound of a block's call
    or tail call; ``size``: every loop without a bound runs its body at most that many times."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    t = p.timing
    taken, untaken = t["branch_taken"], t["branch_untaken"]
    starts = sorted(fn.blocks)
    edges: list[tuple] = [(None, fn.start, 0, 0)]  # (from, to or None = exit, cycles, instructions)
    bcost: dict[int, tuple[int, int]] = {}
    chosen: dict[int, Bound] = {}
    for s in starts:
        b = fn.blocks[s]
        c, n = _block_cost(b, p)
        if b.calls:
            worst = chosen[s] = call_cost(b)
            c, n = c + taken + worst.cycles, n + worst.instructions
        bcost[s] = (c, n)
        cond = b.ins[-1].flow in ("cond", "cret")
        for dst, kind in b.succs:
            edges.append((s, dst, (taken if kind == "taken" else (untaken if cond else 0)), 0))
        if b.exit in ("ret", "cret"):
            edges.append((s, None, taken, 0))
        elif b.exit == "rfi":
            edges.append((s, None, 0, 0))
        elif b.exit == "tail":
            tb = chosen[s] = tail_cost(b)
            edges.append((s, None, taken + tb.cycles, tb.instructions))
    col = {s: i for i, s in enumerate(starts)}
    ne, nb = len(edges), len(starts)
    # variables: the edges' counts, then the blocks' counts
    nv = ne + nb
    rows, lo, hi = [], [], []

    def row():
        r = np.zeros(nv)
        rows.append(r)
        return r

    for s in starts:  # in = count = out
        r_in, r_out = row(), row()
        r_in[ne + col[s]] = r_out[ne + col[s]] = -1
        for k, (a, d, _, _) in enumerate(edges):
            if d == s:
                r_in[k] += 1
            if a == s:
                r_out[k] += 1
        lo += [0, 0]
        hi += [0, 0]
    r = row()
    r[0] = 1
    lo.append(1)
    hi.append(1)
    index = {(a, d): k for k, (a, d, _, _) in enumerate(edges) if d is not None}
    for lp in fn.loops:  # the counted edges <= (bound - 1) x the entries
        if lp.part_of is not None:
            continue
        bound = lp.bound if lp.bound is not None else (size + 1 if size is not None else None)
        if bound is None:
            raise AnalysisError(f"loop at {lp.header:#x} in {fn.name} has no bound")
        r = row()
        for e in lp.counted:
            r[index[e]] += 1
        for e in lp.entries + ([(None, fn.start)] if fn.start in lp.heads else []):
            r[index[e]] -= bound - 1
        lo.append(-np.inf)
        hi.append(0)
    cost = np.array([c for _, _, c, _ in edges] + [bcost[s][0] for s in starts], dtype=float)
    res = milp(-cost, constraints=LinearConstraint(np.array(rows), lo, hi), integrality=np.ones(nv),
               bounds=Bounds(0, np.inf))
    if res.status != 0 or res.x is None:
        raise AnalysisError(f"{fn.name}: the longest-path program has no finite solution ({res.message})")
    x = np.round(res.x).astype(int)
    counts = {s: int(x[ne + col[s]]) for s in starts}
    ins = sum(bcost[s][1] * counts[s] for s in starts) + sum(int(x[k]) * e[3] for k, e in enumerate(edges))
    return Bound(fn.name, int(round(-res.fun)), int(ins), counts, chosen)


def handler_bounds(a: Analysis, *, law: str | None = None) -> dict[str, Bound]:
    """The bound of each vector of ``dg_port_vectors`` entered through ``dg_ivor4`` (by handler name);
    ``law``: the law dispatch narrowed to that step function (None: every law of ``dg_laws``)."""
    out = {}
    for h in table_functions(a.image, VECTORS):
        resolve = {"dg_ivor4": (h,)}
        if law is not None:
            resolve["dg_gov_step"] = (law,)
        a.prepare(a.root, resolve)
        b = a.bound(a.root, resolve)
        # the core's own entry before the IVOR4 code, as the emulator prices it
        b = dataclasses.replace(b, cycles=b.cycles + a.prices.timing.get("exception_entry", 0))
        out[h] = b
    return out


def law_function(a: Analysis, code: int) -> str:
    """The step function of law ``code`` (its entry of ``dg_laws``)."""
    laws = table_functions(a.image, LAWS)
    if not 0 <= code < len(laws):
        raise AnalysisError(f"law code {code} is not an entry of {LAWS} ({len(laws)} laws)")
    return laws[code]


__all__ = ["Analysis", "AnalysisError", "Bound", "by_function", "INDIRECT_CALLS", "LOOP_BOUNDS", "NO_TOOL_CALLS", "NO_TOOL_LOOPS",
           "Prices", "SIZE_BOUNDS", "base_name", "handler_bounds", "law_function", "prices"]
