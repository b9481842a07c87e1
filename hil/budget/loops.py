"""The loops of a function's CFG (:mod:`hil.budget.cfg`) and their bounds, for the static bound
(:mod:`hil.budget.wcet`).

A loop is a strongly connected region of the CFG (Havlak's nesting: its heads are the blocks entered
from outside, its back edges the edges from inside to a head; without them the region splits into
the loops nested in it). A reducible loop has one head, its natural loop's header; gcc's jump
threading makes some loops with two (the drain loop of dg_isr_crank), which this handles alike.

Each loop's bound is the most times its heads run per entry into the loop, from one of:

* the count register: one head, every back edge a ``bdnz`` and the loop neither writes CTR nor calls; the
  ``mtctr`` of a block outside the loop that dominates the header, with nothing on the way that
  writes CTR or calls, loads a constant N: the header runs at most N times per run of that block;
* the table :data:`hil.budget.wcet.LOOP_BOUNDS`: ``"file: text"`` (a loop whose statement's line, as the
  DWARF line table gives it for a head's or a back edge's branch, holds that text: the loops of an
  inline helper wherever it is inlined) or a function's name -> (N, its reason from the source): the
  loop (each loop of the function) runs its body at most N times per entry, so
  its heads at most N + 1 times (a loop that tests at its top runs the test once more than its body);
  with ``one`` the function's loops are one source loop split by the compiler (gcc's jump threading
  of dg_isr_crank's drain loop): the back edges of the loops nested in the outermost count against its
  bound, not one bound each.

A loop with neither is unbounded: :func:`bound_loops` returns it (the caller names them all in one
:class:`hil.budget.cfg.AnalysisError`: function, head address, source line).
"""

from __future__ import annotations

import bisect
from pathlib import Path

from hil.budget.cfg import Function, Loop

def dominators(fn: Function) -> dict[int, set[int]]:
    """Each block's dominators (the iterative data-flow algorithm), over the blocks reachable from the entry."""
    preds = predecessors(fn)
    order = reachable(fn)
    dom = {b: set(order) for b in order}
    dom[fn.start] = {fn.start}
    changed = True
    while changed:
        changed = False
        for b in order[1:]:
            ps = [p for p in preds[b] if p in dom]
            new = set.intersection(*(dom[p] for p in ps)) | {b} if ps else {b}
            if new != dom[b]:
                dom[b], changed = new, True
    return dom


def predecessors(fn: Function) -> dict[int, list[int]]:
    preds: dict[int, list[int]] = {s: [] for s in fn.blocks}
    for b in fn.blocks.values():
        for s, _ in b.succs:
            preds[s].append(b.start)
    return preds


def preorder(root, successors) -> list:
    """Every node reachable from ``root`` in depth-first preorder; ``successors(n)`` lists n's, the
    first visited first."""
    seen, order, stack = set(), [], [root]
    while stack:
        n = stack.pop()
        if n in seen:
            continue
        seen.add(n)
        order.append(n)
        stack.extend(reversed(successors(n)))
    return order


def reachable(fn: Function) -> list[int]:
    """The blocks reachable from the entry, in depth-first preorder."""
    return preorder(fn.start, lambda b: [s for s, _ in fn.blocks[b].succs])


def _sccs(nodes: set[int], succ) -> list[set[int]]:
    """Tarjan's strongly connected components of ``nodes`` under ``succ`` (iterative)."""
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on, stack, out = set(), [], []
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(succ(root)))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in nodes:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(succ(w))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.add(x)
                    if x == v:
                        break
                out.append(comp)
    return out


def find_loops(fn: Function) -> list:
    """The loops of ``fn`` (reachable blocks only), outermost first."""
    nodes = set(reachable(fn))
    edges = {(b, s) for b in nodes for s, _ in fn.blocks[b].succs}
    loops = []

    def decompose(region: set[int], live: set[tuple[int, int]], parent) -> None:
        for comp in _sccs(region, lambda v: [t for (a, t) in live if a == v]):
            if len(comp) == 1 and (next(iter(comp)),) * 2 not in live:
                continue
            entries = [(a, t) for (a, t) in edges if t in comp and a not in comp]
            heads = {t for _, t in entries} or {min(comp)}
            if fn.start in comp:
                heads.add(fn.start)
            back = sorted((a, t) for (a, t) in live if a in comp and t in heads)
            lp = Loop(heads, comp, back, sorted(entries), parent)
            loops.append(lp)
            decompose(comp, {e for e in live if e[0] in comp and e[1] in comp} - set(back), lp)

    decompose(nodes, edges, None)
    return loops


class SourceLines:
    """Address -> (file, line) from the ELF's DWARF line table, and a line's text from the sources
    (the firmware's folders and the generated folder)."""

    def __init__(self, elf: Path, symbols: dict[str, int], folders=()):
        from hil.budget.parts import _source_parts

        parts = _source_parts(elf, symbols)
        self.addrs, self.rows = parts.addrs, parts.rows
        self.paths: dict[str, Path] = {}
        for folder in folders:
            for path in sorted(Path(folder).glob("*.[ch]")):
                self.paths.setdefault(path.name, path)
        self._text: dict[str, list[str]] = {}

    def line(self, addr: int) -> tuple[str, int]:
        i = bisect.bisect_right(self.addrs, addr) - 1
        return (self.rows[i][1], self.rows[i][2]) if i >= 0 else ("", 0)

    def text(self, file: str, line: int) -> str:
        if file not in self._text:
            path = self.paths.get(file)
            self._text[file] = path.read_text(errors="replace").splitlines() if path else []
        lines = self._text[file]
        return lines[line - 1] if 0 < line <= len(lines) else ""


def base_name(name: str) -> str:
    """A function's name without gcc's clone suffixes (``can_tx.constprop.0`` -> ``can_tx``)."""
    return name.split(".", 1)[0]


def bound_loops(fn: Function, table: dict, lines: SourceLines | None = None) -> list:
    """Find ``fn``'s loops and give each its bound (:attr:`Loop.bound`, :attr:`Loop.source`).

    Parameters
    ----------
    fn : Function
        The function.
    table : dict
        Function name -> (N, reason) or (N, reason, "one") (:data:`hil.budget.wcet.LOOP_BOUNDS`).
    lines : SourceLines, optional
        The DWARF line table (the loops' source lines, for the messages).

    Returns
    -------
    list of Loop
        The loops without a bound (empty when every loop has one).
    """
    loops = find_loops(fn)
    dom = dominators(fn)
    by_function = table.get(base_name(fn.name))
    by_line = [(k.split(":", 1)[0].strip(), k.split(":", 1)[1].strip(), v) for k, v in table.items() if ":" in k]
    unbounded = []
    for lp in loops:  # outermost first
        blocks = fn.blocks
        closing = [blocks[h].ins[-1].addr for h in sorted(lp.heads)] + [blocks[a].ins[-1].addr for a, _ in lp.back]
        where = sorted({lines.line(a) for a in closing}) if lines else []
        lp.line = next((f"{f}:{ln}" for f, ln in where if f), "")
        n = _ctr_bound(fn, lp, dom)
        if n is not None:
            lp.bound, lp.source = n, f"count register: mtctr {n} at {lp.ctr_block:#x}"
            continue
        entry = next((v for f, ln in where for bf, text, v in by_line if f == bf and text in lines.text(f, ln)),
                     by_function)
        if entry is None:
            unbounded.append(lp)
            continue
        if len(entry) > 2 and entry[2] == "one" and lp.parent is not None:
            outer = lp.parent
            while outer.parent is not None:
                outer = outer.parent
            lp.part_of = outer
            outer.merged.append(lp)
            continue
        lp.bound, lp.source = entry[0] + 1, f"{entry[0]} iterations: {entry[1]}"
    fn.loops = loops
    return unbounded


def _inside(inner, outer) -> bool:
    p = inner.parent
    while p is not None:
        if p is outer:
            return True
        p = p.parent
    return False


def _ctr_bound(fn: Function, lp: Loop, dom: dict[int, set[int]]) -> int | None:
    """N when ``lp`` is a count-register loop whose count is the constant N (else None)."""
    blocks = fn.blocks
    if len(lp.heads) != 1:
        return None
    for s, _ in lp.back:
        last = blocks[s].ins[-1]
        if last.mnemonic.rstrip("+-") != "bdnz" or last.target != lp.header:
            return None
    for b in lp.body:
        if blocks[b].calls or any(i.mnemonic == "mtctr" for i in blocks[b].ins):
            return None
    # the nearest dominator outside the loop that sets CTR, with nothing between that writes it or calls
    chain = sorted((d for d in dom[lp.header] if d not in lp.body), key=lambda d: -len(dom[d]))
    for d in chain:
        blk = blocks[d]
        if blk.ctr:
            after = blk.ins[max(i for i, x in enumerate(blk.ins) if x.mnemonic == "mtctr") + 1:]
            value = blk.ctr[-1]
            if blk.calls or any(x.flow in ("call", "icall") for x in after):
                return None
            if not _clean_between(fn, d, lp):
                return None
            if value and value[0] == "c" and 0 < value[1] < 2**31:
                lp.ctr_block = d
                return value[1]
            return None
        if blk.calls:
            return None
    return None


def _clean_between(fn: Function, d: int, lp: Loop) -> bool:
    """No block on a path from ``d`` to the loop's header (neither included) writes CTR or calls."""
    seen, stack = set(), [s for s, _ in fn.blocks[d].succs]
    while stack:
        x = stack.pop()
        if x in seen or x == lp.header or x == d:
            continue
        seen.add(x)
        blk = fn.blocks[x]
        if blk.calls or blk.tail or any(i.mnemonic == "mtctr" for i in blk.ins):
            if _reaches(fn, x, lp.header, d):
                return False
        stack.extend(s for s, _ in blk.succs)
    return True


def _reaches(fn: Function, a: int, target: int, avoid: int) -> bool:
    seen, stack = set(), [a]
    while stack:
        x = stack.pop()
        if x == target:
            return True
        if x in seen or x == avoid:
            continue
        seen.add(x)
        stack.extend(s for s, _ in fn.blocks[x].succs)
    return False
