"""The control-flow graphs of the PowerPC ELF's functions, for the static bound (:mod:`hil.budget.wcet`):
each function disassembled with capstone into basic blocks and edges, its direct and resolved indirect
calls, a small value analysis of the registers (which addresses a load or store can reach, and the
count a ``mtctr`` loads), and its natural loops.

What the analysis reads from the code and where it stops:

* a block ends at every branch, at every call (``bl``, ``bctrl``: the rest of the block is fetched again
  after the return) and at ``rfi``; it starts at every branch target and jump-table entry;
* ``b`` out of the function is a tail call; ``bctr`` is a jump table (gcc's ``lwzx`` / ``add`` /
  ``mtctr`` / ``bctr`` after a ``cmplwi`` of the index), read from the ELF; ``bctrl`` is a call through
  a table of :data:`INDIRECT_CALLS` (every function address in it); any other indirect jump or call is
  an :class:`AnalysisError` naming the function and the address;
* registers hold a constant, a region (``flash``, ``sram``, ``peripheral``, ``stack``: a constant
  address plus an unknown offset, or ``r1``), or nothing known; the analysis is per function (the
  arguments unknown), the volatile registers unknown after a call.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hil.budget.elf import BudgetError
from hil.budget.timing import _category
from hil.budget.memory import MemoryModel

# the calls through a table the analysis resolves: the function that makes them -> the table (every
# word of it that is a function's address is a possible callee). dg_ivor4: the INTC's IACKR gives an
# entry of the vector table (firmware/port/dg_port_isr.S, dg_port_isr.c); dg_gov_step: the law's step
# function from the generated dispatch table (dg_laws.c, firmware/src/dg_gov.c)
INDIRECT_CALLS = {"dg_ivor4": "dg_port_vectors", "dg_gov_step": "dg_laws"}
VOLATILE = ("r0", *(f"r{i}" for i in range(3, 13)))
ADDRESS_MIN = 0x1_0000  # below the ELF's flash origin a constant is a number, not an address
_MEM = re.compile(r"^(-?(?:0x[0-9a-f]+|\d+))\((r\d+)\)$")
_NO_GPR_WRITE = ("cmp", "b", "mt", "sync", "isync", "eieio", "mbar", "nop", "tw", "dcb", "icb", "wrtee", "rfi")


class AnalysisError(BudgetError):
    """The code cannot be bounded as it is: an unresolved indirect jump or call, irreducible control
    flow, recursion, or a loop without a bound (the message names the function and the address)."""


@dataclass
class Ins:
    """One instruction: its address, mnemonic, operands (capstone's text split at commas), the
    emulator's class (:func:`hil.budget.timing._category`) and what it does to the control flow."""

    addr: int
    mnemonic: str
    ops: list[str]
    cat: str
    flow: str = "plain"  # plain, cond, jump, call, ret, cret, ijump, icall, rfi
    target: int | None = None

    @property
    def regs_moved(self) -> int:
        """lmw/stmw rN: the 32 - N registers it moves (the emulator's count)."""
        try:
            return 32 - int(self.ops[0].lstrip("r"))
        except (ValueError, IndexError):
            return 32


@dataclass
class Block:
    start: int
    ins: list[Ins]
    succs: list[tuple[int, str]] = field(default_factory=list)  # (block start, edge kind: taken, fall)
    exit: str | None = None  # None, "ret" (taken), "cret" (a conditional return: taken), "rfi", "tail"
    tail: str | None = None  # the tail call's function
    calls: list[str] = field(default_factory=list)  # the callees of its last instruction (bl, bctrl)
    accesses: list[tuple[str, str | None, int]] = field(default_factory=list)  # (load/store, region, words)
    ctr: list = field(default_factory=list)  # the value each mtctr of the block loads into CTR
    args: dict = field(default_factory=dict)  # r3..r5 at its call, if it ends in one

    @property
    def end(self) -> int:
        return self.ins[-1].addr + 4


@dataclass
class Loop:
    """A loop: a strongly connected region of the CFG, entered at its heads."""

    heads: set[int]
    body: set[int]
    back: list[tuple[int, int]]  # edges from the body to a head
    entries: list[tuple[int, int]]  # edges from outside into the body
    parent: "Loop | None" = None
    bound: int | None = None  # head executions per entry (what the ILP and the replay check use)
    source: str = ""  # where the bound comes from
    merged: list["Loop"] = field(default_factory=list)  # loops inside that are this source loop, split by gcc
    part_of: "Loop | None" = None  # the loop this one is a part of (its back edges count there)
    line: str = ""  # file:line of its loop statement

    @property
    def header(self) -> int:
        return min(self.heads)

    @property
    def counted(self) -> list[tuple[int, int]]:
        """The edges each of which is one more run of a head within one entry (this loop's back edges
        and those of the loops merged into it)."""
        return self.back + [e for m in self.merged for e in m.back]


@dataclass
class Function:
    name: str
    start: int
    end: int
    blocks: dict[int, Block]
    loops: list[Loop] = field(default_factory=list)
    access_at: dict[int, tuple[str, str | None, int]] = field(default_factory=dict)  # address -> its access

    @property
    def callees(self) -> set[str]:
        out = {c for b in self.blocks.values() for c in b.calls}
        return out | {b.tail for b in self.blocks.values() if b.tail}


def _int(text: str) -> int | None:
    try:
        return int(text, 0)
    except ValueError:
        return None


def _flow(mnemonic: str, ops: list[str]) -> tuple[str, int | None]:
    m = mnemonic.rstrip("+-")
    if m == "rfi":
        return "rfi", None
    if not m.startswith("b"):
        return "plain", None
    target = _int(ops[-1]) if ops else None
    if m == "bl":
        return "call", target
    if m == "b":
        return "jump", target
    if m == "blr":
        return "ret", None
    if m == "bctr":
        return "ijump", None
    if m == "bctrl":
        return "icall", None
    if m.endswith("lr") and target is None:
        return "cret", None
    if m.endswith(("ctr", "ctrl", "lrl", "l", "a", "la")) or target is None:
        return "unknown", None
    return "cond", target


def _disasm(code: bytes, start: int) -> list[Ins]:
    from capstone import CS_ARCH_PPC, CS_MODE_32, CS_MODE_BIG_ENDIAN, Cs

    cs = Cs(CS_ARCH_PPC, CS_MODE_32 | CS_MODE_BIG_ENDIAN)
    out = []
    for off in range(0, len(code) - 3, 4):  # one word at a time: a word capstone cannot read is a "long"
        ins = next(cs.disasm(code[off:off + 4], start + off), None)
        mn, ops = (ins.mnemonic, [o.strip() for o in ins.op_str.split(",") if o.strip()]) if ins else (".long", [])
        flow, target = _flow(mn, ops)
        out.append(Ins(start + off, mn, ops, _category(mn) if ins else "integer", flow, target))
    return out


# --------------------------------------------------------------------------------------- values --

def region_of(addr: int) -> str | None:
    """The memory region of a constant address (None: not an address)."""
    if addr < ADDRESS_MIN:
        return None
    r = MemoryModel.region(addr & 0xFFFFFFFF)
    return r if r in ("flash", "sram", "peripheral") else None


def _join(a, b):
    if a == b:
        return a
    ra = a[1] if a and a[0] == "r" else (region_of(a[1]) if a else None)
    rb = b[1] if b and b[0] == "r" else (region_of(b[1]) if b else None)
    return ("r", ra) if ra is not None and ra == rb else None


def _add(a, b):
    """a + b: constants add; an address (a constant one or a region) plus an offset stays in its region."""
    if a and b and a[0] == "c" and b[0] == "c":
        return ("c", (a[1] + b[1]) & 0xFFFFFFFF)
    ra, rb = _region(a), _region(b)
    if ra and rb:
        return None  # two addresses: nothing known
    return ("r", ra or rb) if (ra or rb) else None


def _offset(value, imm: int):
    """value + an immediate (a displacement, never an address of its own)."""
    if value is None:
        return None
    return ("c", (value[1] + imm) & 0xFFFFFFFF) if value[0] == "c" else value


def _imm(text: str) -> int | None:
    return _int(text)


def _address(ins: Ins, state: dict) -> tuple | None:
    """The address value a load or store reaches: d(rA), or rA + rB (rA = 0: zero)."""
    if len(ins.ops) >= 2:
        m = _MEM.match(ins.ops[1])
        if m:
            base = state.get(m.group(2)) if m.group(2) != "r0" else ("c", 0)
            return _offset(base, int(m.group(1), 0))
        if len(ins.ops) >= 3:
            a = ("c", 0) if ins.ops[1] in ("0", "r0") else state.get(ins.ops[1])
            return _add(a, state.get(ins.ops[2]))
    return None


def _region(value) -> str | None:
    if value is None:
        return None
    return value[1] if value[0] == "r" else region_of(value[1])


def step_values(ins: Ins, state: dict) -> tuple[str, str | None, int] | None:
    """Apply ``ins`` to the register values ``state`` (in place); the data access it makes, if any:
    (``"load"`` or ``"store"``, its region or None, the words it moves)."""
    m, ops = ins.mnemonic.rstrip("."), ins.ops
    access = None
    if ins.cat in ("load", "store", "load_multiple") and m not in ("mtctr", "mfctr"):
        kind = "store" if m.startswith("st") else "load"
        value = _address(ins, state)
        words = ins.regs_moved if ins.cat == "load_multiple" else 1
        access = (kind, "stack" if value == ("r", "stack") else _region(value), words)
    get = state.get
    d = ops[0] if ops else None
    if ins.flow in ("call", "icall"):
        for r in VOLATILE:
            state[r] = None
        state["ctr"] = None
        return access
    if m == "mtctr":
        state["ctr"] = get(ops[0])
        return access
    if m == "lis":
        state[d] = ("c", (_imm(ops[1]) << 16) & 0xFFFFFFFF) if _imm(ops[1]) is not None else None
    elif m == "li":
        state[d] = ("c", _imm(ops[1]) & 0xFFFFFFFF) if _imm(ops[1]) is not None else None
    elif m in ("addi", "addis", "subi"):
        imm = _imm(ops[2]) or 0
        imm = imm << 16 if m == "addis" else (-imm if m == "subi" else imm)
        base = ("c", 0) if ops[1] == "r0" else get(ops[1])
        # a displacement keeps a pointer in its object's region; addis moves it by 64 KB steps: not known
        state[d] = _offset(base, imm) if (m != "addis" or (base and base[0] == "c")) else None
    elif m in ("ori", "oris") and get(ops[1]) and get(ops[1])[0] == "c":
        imm = (_imm(ops[2]) or 0) << (16 if m == "oris" else 0)
        state[d] = ("c", get(ops[1])[1] | imm)
    elif m == "mr":
        state[d] = get(ops[1])
    elif m == "add":
        state[d] = _add(get(ops[1]), get(ops[2]))
    elif m in ("stwu", "stbu", "sthu", "stwux", "stbux", "sthux"):  # the base register is updated
        mm = _MEM.match(ops[1]) if len(ops) > 1 else None
        base = mm.group(2) if mm else (ops[1] if len(ops) > 1 else None)
        if base:
            state[base] = ("r", _region(get(base))) if _region(get(base)) else None
    elif ins.cat == "load_multiple" and m.startswith("lmw"):
        for i in range(32 - ins.regs_moved, 32):
            state[f"r{i}"] = None
    elif m.startswith(_NO_GPR_WRITE) or ins.cat == "store":
        pass
    elif d and d.startswith("r"):
        if ins.cat == "load" and len(ops) > 1 and m.endswith(("u", "ux")):  # load with update
            mm = _MEM.match(ops[1])
            base = mm.group(2) if mm else ops[1]
            state[base] = ("r", _region(get(base))) if _region(get(base)) else None
        state[d] = None
    if "r1" in state and state.get("r1") != ("r", "stack"):
        state["r1"] = ("r", "stack")  # the stack pointer stays on the stack
    return access


# ------------------------------------------------------------------------------------------ CFG --

def _read_word(image, addr: int) -> int | None:
    for base, data in image.sections.values():
        if data is not None and base <= addr and addr + 4 <= base + len(data):
            return int.from_bytes(data[addr - base:addr - base + 4], "big")
    return None


def _jump_table(fn_name: str, code: list[Ins], i: int, image, lo: int, hi: int) -> list[int]:
    """The targets of the ``bctr`` at ``code[i]``: gcc's table of offsets from its own address, its
    length from the ``cmplwi`` that guards the index."""
    where = f"{fn_name} at {code[i].addr:#x}"
    state: dict = {}
    window = code[max(0, i - 16):i]
    regs: dict = {}
    for ins in window:
        if ins.mnemonic == "lwzx" and len(ins.ops) == 3:
            a, b = state.get(ins.ops[1]), state.get(ins.ops[2])
            if a and a[0] == "c" and region_of(a[1]):
                regs = {"table": a, "index": ins.ops[2]}
            elif b and b[0] == "c" and region_of(b[1]):
                regs = {"table": b, "index": ins.ops[1]}
        step_values(ins, state)
    table = regs.get("table")
    if not table or table[0] != "c":
        raise AnalysisError(f"indirect jump (bctr) in {where}: not a jump table the analysis reads "
                            "(lis/addi table, lwzx, add, mtctr)")
    # the index register went through slwi; the guard compares it before: cmplwi rI, N / bgt
    count = None
    shifted = {regs["index"]}
    for ins in reversed(code[max(0, i - 24):i]):
        if ins.mnemonic in ("slwi", "rlwinm") and ins.ops[0] in shifted:
            shifted.add(ins.ops[1])
        if ins.mnemonic == "cmplwi" and ins.ops[-2] in shifted:
            count = (_int(ins.ops[-1]) or 0) + 1
            break
    if count is None:
        raise AnalysisError(f"indirect jump (bctr) in {where}: the jump table's length (a cmplwi of the index) "
                            "is not found")
    targets = []
    for k in range(count):
        word = _read_word(image, table[1] + 4 * k)
        if word is None:
            raise AnalysisError(f"indirect jump (bctr) in {where}: the jump table at {table[1]:#x} is not in the ELF")
        t = (table[1] + (word - (1 << 32) if word & 0x8000_0000 else word)) & 0xFFFFFFFF
        if not lo <= t < hi:
            raise AnalysisError(f"indirect jump (bctr) in {where}: entry {k} of the table at {table[1]:#x} leaves "
                                f"the function ({t:#x})")
        targets.append(t)
    return targets


def table_functions(image, table: str) -> list[str]:
    """The functions a table of :data:`INDIRECT_CALLS` holds (every word that is a function's address)."""
    sym = image.symbols.get(table)
    if sym is None:
        raise AnalysisError(f"the call table {table} is not in the ELF")
    by_addr = {s: n for s, _, n in image.functions}
    words = [_read_word(image, sym.value + k) for k in range(0, sym.size, 4)]
    out = list(dict.fromkeys(by_addr[w] for w in words if w in by_addr))  # each once (a vector table repeats its default)
    if not out:
        raise AnalysisError(f"the call table {table} holds no function address")
    return out


def build_function(image, name: str) -> Function:
    """The CFG of function ``name`` of ``image`` (:func:`codegen.elf.read_elf`)."""
    span = next(((s, e) for s, e, n in image.functions if n == name), None)
    if span is None:
        raise AnalysisError(f"function {name} is not in the ELF (a call to a symbol without a size?)")
    lo, hi = span
    code = _disasm(bytes(b for b in _bytes(image, lo, hi - lo)), lo)
    by_addr = {s: n for s, _, n in image.functions}
    leaders = {lo}
    tables: dict[int, list[int]] = {}
    for i, ins in enumerate(code):
        nxt = ins.addr + 4
        if ins.flow == "unknown":
            raise AnalysisError(f"branch {ins.mnemonic} {','.join(ins.ops)} in {name} at {ins.addr:#x}: a kind the "
                                "analysis does not follow")
        if ins.flow == "ijump":
            tables[ins.addr] = _jump_table(name, code, i, image, lo, hi)
            leaders.update(tables[ins.addr])
        if ins.flow in ("cond", "jump") and ins.target is not None and lo <= ins.target < hi:
            leaders.add(ins.target)
        if ins.flow != "plain" and nxt < hi:
            leaders.add(nxt)
    starts = sorted(leaders)
    blocks: dict[int, Block] = {}
    index = {ins.addr: k for k, ins in enumerate(code)}
    for j, s in enumerate(starts):
        e = starts[j + 1] if j + 1 < len(starts) else hi
        blocks[s] = Block(s, code[index[s]:index[s] + (e - s) // 4])
    for b in blocks.values():
        last = b.ins[-1]
        nxt = last.addr + 4
        fall = [(nxt, "fall")] if nxt < hi else []
        if last.flow == "plain":
            b.succs = fall
        elif last.flow == "cond":
            if not lo <= last.target < hi:
                raise AnalysisError(f"conditional branch out of {name} at {last.addr:#x} (to {last.target:#x})")
            # a branch to the next instruction is one edge, priced as taken (the dearer)
            b.succs = [(last.target, "taken"), *[(a, "fall") for a, _ in fall if a != last.target]]
        elif last.flow == "jump":
            if lo <= last.target < hi:
                b.succs = [(last.target, "taken")]
            elif last.target in by_addr:
                b.exit, b.tail = "tail", by_addr[last.target]
            else:
                raise AnalysisError(f"branch out of {name} at {last.addr:#x} to {last.target:#x}, not a function")
        elif last.flow == "call":
            if last.target not in by_addr:
                raise AnalysisError(f"call in {name} at {last.addr:#x} to {last.target:#x}, not a function")
            b.calls, b.succs = [by_addr[last.target]], fall
        elif last.flow == "icall":
            if name not in INDIRECT_CALLS:
                raise AnalysisError(f"indirect call (bctrl) in {name} at {last.addr:#x}: only the calls through the "
                                    f"tables of hil.budget.cfg.INDIRECT_CALLS ({', '.join(INDIRECT_CALLS)}) are resolved")
            b.calls, b.succs = table_functions(image, INDIRECT_CALLS[name]), fall
        elif last.flow == "ijump":
            b.succs = [(t, "taken") for t in dict.fromkeys(tables[last.addr])]
        elif last.flow == "ret":
            b.exit = "ret"
        elif last.flow == "cret":
            b.exit, b.succs = "cret", fall
        elif last.flow == "rfi":
            b.exit = "rfi"
        if not b.succs and b.exit is None:
            raise AnalysisError(f"{name} runs off its end at {last.addr:#x}")
    fn = Function(name, lo, hi, blocks)
    _values(fn)
    return fn


def _bytes(image, addr: int, size: int) -> bytes:
    for base, data in image.sections.values():
        if data is not None and base <= addr and addr + size <= base + len(data):
            return data[addr - base:addr - base + size]
    raise AnalysisError(f"{addr:#x}+{size} is not in a loaded section of the ELF")


def _values(fn: Function) -> None:
    """The value analysis to its fixed point: each block's accesses and the CTR count at each mtctr."""
    entry = {"r1": ("r", "stack")}
    ins_state: dict[int, dict] = {fn.start: entry}
    work = [fn.start]
    preds: dict[int, list[int]] = {s: [] for s in fn.blocks}
    for b in fn.blocks.values():
        for s, _ in b.succs:
            preds[s].append(b.start)
    out: dict[int, dict] = {}
    while work:
        s = work.pop()
        state = dict(ins_state[s])
        for ins in fn.blocks[s].ins:
            step_values(ins, state)
        if out.get(s) == state:
            continue
        out[s] = state
        for t, _ in fn.blocks[s].succs:
            new = state if t not in ins_state else {r: _join(ins_state[t].get(r), state.get(r))
                                                    for r in set(ins_state[t]) & set(state)}
            if ins_state.get(t) != new or t not in out:
                ins_state[t] = new
                work.append(t)
    for s, b in fn.blocks.items():
        state = dict(ins_state.get(s, entry))
        b.accesses = []
        b.ctr = []
        for ins in b.ins:
            if ins.mnemonic == "mtctr":
                b.ctr.append(state.get(ins.ops[0]))
            if ins.flow in ("call", "icall", "jump"):
                b.args = {r: state.get(r) for r in ("r3", "r4", "r5")}
            a = step_values(ins, state)
            if a is not None:
                b.accesses.append(a)
                fn.access_at[ins.addr] = a
