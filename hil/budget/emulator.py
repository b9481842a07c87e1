"""The PowerPC ELF in unicorn (CPU model e500: unicorn's e200z5 model aborts at creation), every
executed instruction classified with capstone and costed by the e200z4 timing table
(``hil/e200z4_timing.toml``)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from hil.budget.elf import ELF, SECTIONS, BudgetError

RET_ADDR = 0x00008000  # a mapped page the called functions return to
STACK_TOP = 0x50010000
STACK_BASE = STACK_TOP - 0x10000
# the peripheral pages the port layer touches (firmware/port/dg_port_hw.h): STM, eDMA (2 pages), INTC,
# FlexCAN A, eTPU registers and shared data memory, PIT
PERIPHERAL_PAGES = (0xFFF3C000, 0xFFF44000, 0xFFF45000, 0xFFF48000, 0xFFFC0000, 0xC3FC0000, 0xC3FC8000,
                    0xC3FF0000)

# the budget's breakdown: each executed address by its source file (the DWARF line table; inlined
# code counts where it was written), the port's file by function
SOURCE_PARTS = {
    "dg_port_isr.S": "interrupt entry and exit", "dg_crank.c": "decoder", "dg_crank_fast.c": "decoder",
    "dg_crank_init.c": "decoder", "dg_crank_int.h": "decoder", "dg_ecu.h": "decoder",
    "dg_observer.c": "observer", "dg_fhan.h": "observer", "dg_laws.c": "law",  # and every dg_law_*: "law"
    "dg_gov.c": "governor: reference, limiter, modes", "dg_gov_int.h": "governor: reference, limiter, modes",
    "dg_ecu.c": "ECU application", "dg_comm.c": "CAN layer", "dg_can.c": "CAN layer", "dg_can.h": "CAN layer",
    "dg_fixed.h": "fixed-point helpers", "dg_crank.h": "decoder", "dg_gov.h": "governor: reference, limiter, modes", "dg_budget_main.c": "harness", "dg_port.c": "libc (memset, memcpy)",
    # XCP: the slave, and at each step the switch check, dg_meas and the DAQ event
    "dg_xcp.c": "XCP slave", "dg_xcp_cal.c": "XCP slave", "dg_xcp_daq.c": "XCP slave", "dg_xcp_int.h": "XCP slave",
    "dg_comm_xcp.c": "XCP slave", "dg_meas.c": "XCP slave", "dg_cal.c": "XCP slave",
}
PORT_FUNCTIONS = {"output": "output: injector, next control point, status frames", "can_tx": "output: injector, next control point, status frames",
                  "extend": "port: capture drain", "ring_fill": "port: capture drain", "dg_isr_crank": "port: capture drain",
                  "dg_isr_can": "port: CAN receive, timer", "dg_isr_pit": "port: CAN receive, timer"}
DEFAULT_TIMING = Path(__file__).resolve().parents[1] / "e200z4_timing.toml"
# code that stands in for the core's own work in the emulator and is not counted: dg_b_irq does the
# exception entry's SRR0/SRR1 in software; its cost is the timing table's exception_entry instead
STAND_INS = ("dg_b_irq",)


def load_timing(path: Path | None = None) -> dict[str, int]:
    """The [cycles] table of a timing file.

    Parameters
    ----------
    path : Path, optional
        The timing file (default: the e200z4 one, ``hil/e200z4_timing.toml``); another file must give
        whole cycles >= 0 for exactly the default's instruction classes.

    Returns
    -------
    dict of str to int
        Cycles by instruction class.

    Raises
    ------
    BudgetError
        The file cannot be read, or its classes or cycles are not the default's kind.
    """
    path = path or DEFAULT_TIMING
    try:
        timing = dict(tomllib.loads(path.read_text())["cycles"])
    except (OSError, KeyError, ValueError) as exc:
        raise BudgetError(f"timing table {path}: {exc}") from None
    if path != DEFAULT_TIMING:
        want = set(load_timing())
        if set(timing) != want:
            raise BudgetError(f"timing table {path} must give cycles for exactly {', '.join(sorted(want))} "
                              f"(it has {', '.join(sorted(timing)) or 'none'})")
        bad = [k for k, v in timing.items() if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0)]
        if bad:
            raise BudgetError(f"timing table {path}: {', '.join(bad)} must be whole cycles >= 0")
    return timing


def _category(mnemonic: str) -> str:
    m = mnemonic.rstrip(".")
    if m in ("rfi", "rfci", "rfdi", "rfmci"):
        return "rfi"
    if m in ("mbar", "msync", "eieio"):  # capstone shows mbar 0 as eieio (the same encoding)
        return "mbar"
    if m.startswith(("lmw", "stmw")):
        return "load_multiple"
    if m.startswith(("divw", "divd")):
        return "divide"
    if m.startswith(("mull", "mulh")):
        return "multiply"
    if m[0] == "b":
        return "branch"
    if m.startswith(("lbz", "lhz", "lha", "lwz", "lwa", "lhbr", "lwbr", "lbzu", "lwzu", "lhzu")) or \
            (m.startswith("l") and m[:2] in ("lb", "lh", "lw")):
        return "load"
    if m.startswith(("stb", "sth", "stw")):
        return "store"
    if m.startswith(("mfspr", "mtspr", "mfmsr", "mtmsr", "sync", "isync", "mfcr", "mtcr", "mtctr", "mfctr",
                     "mtlr", "mflr", "twi", "tw", "sc")):
        return "system" if m.startswith(("mfspr", "mtspr", "mfmsr", "mtmsr", "sync", "isync", "sc", "tw")) \
            else "integer"
    return "integer"


class Emulator:
    """The PowerPC ELF in unicorn; functions called by name; every instruction counted.

    Parameters
    ----------
    elf : Path
        The firmware's PowerPC ELF (default ``build/ppc/dg_ecu.elf``).
    timing : dict of str to int, optional
        Cycles by instruction class (default :func:`load_timing`).
    memory : MemoryModel, optional
        The memory system (:class:`hil.budget.memory.MemoryModel`); None: every access at the
        [cycles] cost.
    breakdown : bool
        Count the cycles by source part and function as well (slower).
    """

    def __init__(self, elf: Path = ELF, timing: dict[str, int] | None = None, memory=None,
                 breakdown: bool = False):
        from capstone import CS_ARCH_PPC, CS_MODE_32, CS_MODE_BIG_ENDIAN, Cs

        from codegen.elf import read_elf
        from unicorn import UC_ARCH_PPC, UC_HOOK_CODE, UC_MODE_32, UC_MODE_BIG_ENDIAN, Uc
        from unicorn import ppc_const as P

        self.P = P
        self.timing = timing or load_timing()
        self.uc = Uc(UC_ARCH_PPC, UC_MODE_32 | UC_MODE_BIG_ENDIAN)
        # unicorn 2.1's e200z5/e200z6 models abort at creation (QEMU registers SPR 574 twice), so
        # the e500 model is used: the same 32-bit Book E integer instruction set the firmware uses
        # (the timing comes from the e200z4 table, not from the emulator)
        self.uc.ctl_set_cpu_model(P.UC_CPU_PPC32_E500V2_V22)
        self.cs = Cs(CS_ARCH_PPC, CS_MODE_32 | CS_MODE_BIG_ENDIAN)
        self.symbols: dict[str, int] = {}
        self.sections: dict[str, int] = {}
        image = read_elf(elf)
        for vaddr, memsz, data in image.segments:
            base = vaddr & ~0xFFF
            self._map(base, ((vaddr + memsz + 0xFFF) & ~0xFFF) - base)
            self.uc.mem_write(vaddr, data)
        self.sections = {name: size for name, size in image.section_sizes.items() if name in SECTIONS}
        self.symbols = dict(image.addresses)
        self._free = _stand_in_ranges(elf, STAND_INS)
        self._map(RET_ADDR, 0x1000)
        self._map(STACK_BASE, 0x10000)
        for page in PERIPHERAL_PAGES:
            self._map(page, 0x1000)
        self._decoded: dict[int, tuple[str, int, str]] = {}
        self.memory = memory
        self._parts = _source_parts(elf, self.symbols) if breakdown else None
        self.reset_counts()
        self.uc.hook_add(UC_HOOK_CODE, self._hook)
        from unicorn import UC_HOOK_MEM_READ, UC_HOOK_MEM_WRITE

        if memory is not None:
            self.uc.hook_add(UC_HOOK_MEM_READ, self._read)
        self.uc.hook_add(UC_HOOK_MEM_WRITE, self._write)

    def _map(self, base: int, size: int) -> None:
        try:
            self.uc.mem_map(base, size)
        except Exception:  # overlapping segments in one page: already mapped
            for page in range(base, base + size, 0x1000):
                try:
                    self.uc.mem_map(page, 0x1000)
                except Exception:
                    pass

    def call_uncounted(self, name: str, *args: int) -> int:
        """Call ``name`` without counting it (bench set-up, e.g. the warm start's takeover).

        Parameters
        ----------
        name : str
            The function's symbol.
        *args : int
            Its arguments (r3 ..).

        Returns
        -------
        int
            Its result (r3).
        """
        saved = (self.instructions, self.cycles, dict(self.by_category), self._prev_branch, self.mem_cycles,
                 dict(self.by_part), self.stack_low, dict(self.by_function))
        try:
            return self.call(name, *args)
        finally:
            (self.instructions, self.cycles, self.by_category, self._prev_branch, self.mem_cycles, self.by_part,
             self.stack_low, self.by_function) = saved

    def reset_counts(self) -> None:
        """Every count (instructions, cycles, stalls, by category, part and function) back to zero."""
        self.instructions = 0
        self.cycles = 0  # the instructions' own cycles ([cycles]), memory stalls not included
        self.mem_cycles = 0  # the memory system's stalls (0 without a memory model)
        self.by_category: dict[str, int] = {}
        self.by_part: dict[str, int] = {}  # cycles (own + stalls) by source part, with breakdown=True
        self.by_function: dict[str, int] = {}  # own cycles by function (inlined code in its caller)
        self._prev_branch: tuple[int, str] | None = None
        self._line = -1
        self.stack_low = STACK_TOP  # the lowest stack address written since the last reset

    @property
    def total_cycles(self) -> int:
        """Own cycles and memory stalls."""
        return self.cycles + self.mem_cycles

    def _stall(self, cycles: int) -> None:
        """Memory-system stall cycles (counted apart from the instructions' own)."""
        if cycles:
            self.mem_cycles += cycles
            if self._parts is not None:
                self.by_part["memory stalls"] = self.by_part.get("memory stalls", 0) + cycles

    def _charge(self, part: str, address: int, cycles: int) -> None:
        """An instruction's own cycles to its source part and function (breakdown=True only)."""
        self.by_part[part] = self.by_part.get(part, 0) + cycles
        fn = self._parts.function(address)
        self.by_function[fn] = self.by_function.get(fn, 0) + cycles

    def add_cycles(self, part: str, cycles: int) -> None:
        """Cycles of the core's own work no instruction stands for (e.g. the exception entry), to ``part``."""
        self.cycles += cycles
        if self._parts is not None:
            self.by_part[part] = self.by_part.get(part, 0) + cycles

    def _read(self, uc, access, address: int, size: int, value: int, _user) -> None:
        self._stall(self.memory.load(address))

    def _write(self, uc, access, address: int, size: int, value: int, _user) -> None:
        if STACK_BASE <= address < STACK_TOP and address < self.stack_low:
            self.stack_low = address
        if self.memory is not None:  # the stack too: it stands for the port's stack in SRAM
            self._stall(self.memory.store(address))

    def _hook(self, uc, address: int, size: int, _user) -> None:
        t = self.timing
        parts = self._parts
        if self._prev_branch is not None:  # settle the previous branch: taken if we did not fall through
            prev, part = self._prev_branch
            taken = address != prev + 4
            key = "branch_taken" if taken else "branch_untaken"
            self.cycles += t[key]
            self.by_category[key] = self.by_category.get(key, 0) + 1
            if parts is not None:
                self._charge(part, prev, t[key])
            self._prev_branch = None
        if address == RET_ADDR:
            return
        for lo, hi in self._free:
            if lo <= address < hi:
                return
        if self.memory is not None:
            line = address >> self.memory.shift
            if line != self._line:  # a new line: the cache decides (the rest of a line is a hit)
                self._line = line
                self._stall(self.memory.fetch(address))
        dec = self._decoded.get(address)
        if dec is None:
            code = bytes(uc.mem_read(address, 4))
            ins = next(self.cs.disasm(code, address), None)
            if ins is None:
                dec = ("integer", 0, "")
            else:
                cat = _category(ins.mnemonic)
                extra = 0
                if cat == "load_multiple":  # lmw/stmw rN, ...: 32 - N registers
                    try:
                        extra = 32 - int(ins.op_str.split(",")[0].strip().lstrip("r"))
                    except ValueError:
                        extra = 32
                dec = (cat, extra)
            dec = (*dec[:2], parts.part(address) if parts is not None else "")
            self._decoded[address] = dec
        cat, extra, part = dec
        self.instructions += 1
        if cat == "branch":
            self._prev_branch = (address, part)
            return
        self.by_category[cat] = self.by_category.get(cat, 0) + 1
        own = t[cat] * (extra if cat == "load_multiple" else 1) + (1 if cat == "load_multiple" else 0)
        self.cycles += own
        if parts is not None:
            self._charge(part, address, own)

    def write(self, name: str, data: bytes, offset: int = 0) -> None:
        """Write ``data`` into the firmware's memory at symbol ``name`` plus ``offset``.

        Parameters
        ----------
        name : str
            A symbol of the ELF.
        data : bytes
            The bytes, in the target's order.
        offset : int
            Bytes past the symbol.
        """
        self.uc.mem_write(self.symbols[name] + offset, data)

    def read_u32(self, addr: int) -> int:
        """The big-endian 32-bit word at ``addr``.

        Parameters
        ----------
        addr : int
            A mapped address.

        Returns
        -------
        int
            The word, unsigned.
        """
        return int.from_bytes(bytes(self.uc.mem_read(addr, 4)), "big")

    def call(self, name: str, *args: int) -> int:
        """Call ``name(args)``, counting every instruction (PowerPC SysV: r3.. arguments, r3 result).

        Parameters
        ----------
        name : str
            The function's symbol.
        *args : int
            Its arguments, as 32-bit words.

        Returns
        -------
        int
            Its result (r3), unsigned.
        """
        P = self.P
        uc = self.uc
        for i, a in enumerate(args):
            uc.reg_write(P.UC_PPC_REG_3 + i, int(a) & 0xFFFFFFFF)
        uc.reg_write(P.UC_PPC_REG_1, STACK_TOP - 0x100)
        uc.reg_write(P.UC_PPC_REG_LR, RET_ADDR)
        self._line = -1  # the first fetch goes to the cache (the memory model may have been invalidated since)
        uc.emu_start(self.symbols[name], RET_ADDR, timeout=0, count=5_000_000)
        if self._prev_branch is not None:  # the final blr (or rfi)
            self.cycles += self.timing["branch_taken"]
            self.by_category["branch_taken"] = self.by_category.get("branch_taken", 0) + 1
            if self._parts is not None:
                self._charge(self._prev_branch[1], self._prev_branch[0], self.timing["branch_taken"])
            self._prev_branch = None
        return uc.reg_read(P.UC_PPC_REG_3)

    def write_u32(self, addr: int, value: int) -> None:
        """Write ``value`` as a big-endian 32-bit word at ``addr``.

        Parameters
        ----------
        addr : int
            A mapped address (RAM or a peripheral register).
        value : int
            The word (taken modulo 2^32).
        """
        self.uc.mem_write(addr, (int(value) & 0xFFFFFFFF).to_bytes(4, "big"))


class _SourceParts:
    """Address -> the budget's part: the DWARF line table's file for the address; the port layer's
    C file by the function its line lies in (inlined functions included), :data:`PORT_FUNCTIONS`."""

    def __init__(self, rows: list[tuple[int, str, int]], port_functions: list[tuple[int, str]],
                 functions: list[tuple[int, str]] | None = None):
        import bisect

        self._bisect = bisect
        self.funcs = sorted(functions or [])
        self.faddrs = [a for a, _ in self.funcs]
        self._fcache: dict[int, str] = {}
        self.rows = sorted(rows)
        self.addrs = [a for a, _, _ in self.rows]
        self.port = sorted(port_functions)
        self.port_lines = [ln for ln, _ in self.port]

    def function(self, address: int) -> str:
        """The function symbol ``address`` lies in (an inlined function counts in its caller)."""
        fn = self._fcache.get(address)
        if fn is None:
            j = self._bisect.bisect_right(self.faddrs, address) - 1
            fn = self._fcache[address] = self.funcs[j][1] if j >= 0 else "?"
        return fn

    def part(self, address: int) -> str:
        i = self._bisect.bisect_right(self.addrs, address) - 1
        name, line = (self.rows[i][1], self.rows[i][2]) if i >= 0 else ("", 0)
        if name == "dg_port_isr.c":
            j = self._bisect.bisect_right(self.port_lines, line) - 1
            return PORT_FUNCTIONS.get(self.port[j][1] if j >= 0 else "", "port: capture drain")
        if name in SOURCE_PARTS:
            return SOURCE_PARTS[name]
        if name.startswith("dg_law_"):  # a governor law's unit (firmware/src/dg_law_<name>.c, its header)
            return "law"
        return "libgcc" if not name else f"other ({name})"


def _port_functions() -> list[tuple[int, str]]:
    """(first line, name) of each function defined in firmware/port/dg_port_isr.c."""
    import re

    from hil.host.build import FIRMWARE

    out = []
    lines = (FIRMWARE / "port" / "dg_port_isr.c").read_text().splitlines()
    for n, text in enumerate(lines, 1):
        m = re.match(r"^(?:static )?[a-z_0-9]+ \*?([a-z_0-9]+)\(.*\)$", text)
        if m and n < len(lines) and lines[n].strip() == "{":
            out.append((n, m.group(1)))
    return out


def _stand_in_ranges(elf: Path, names) -> list[tuple[int, int]]:
    """[start, end) of each symbol of ``names`` the ELF has (by its st_size)."""
    from elftools.elf.elffile import ELFFile

    out = []
    with open(elf, "rb") as f:
        symtab = ELFFile(f).get_section_by_name(".symtab")
        for name in names:
            syms = symtab.get_symbol_by_name(name) if symtab is not None else None
            for sym in syms or ():
                if sym["st_size"]:
                    out.append((sym["st_value"], sym["st_value"] + sym["st_size"]))
    return out


def _source_parts(elf: Path, symbols: dict[str, int]) -> _SourceParts:
    from elftools.elf.elffile import ELFFile

    rows: list[tuple[int, str, int]] = []
    with open(elf, "rb") as f:
        e = ELFFile(f)
        if not e.has_dwarf_info():
            raise BudgetError(f"{elf} has no debug information: the breakdown needs the -g build")
        dwarf = e.get_dwarf_info()
        for cu in dwarf.iter_CUs():
            lp = dwarf.line_program_for_CU(cu)
            if lp is None:
                continue
            files = lp["file_entry"]
            v5 = lp.header["version"] >= 5
            for entry in lp.get_entries():
                st = entry.state
                if st is None or st.end_sequence:
                    if st is not None:
                        rows.append((st.address, "", 0))
                    continue
                idx = st.file if v5 else st.file - 1
                name = files[idx].name.decode() if 0 <= idx < len(files) else ""
                rows.append((st.address, Path(name).name, st.line))
        symtab = e.get_section_by_name(".symtab")
        functions = [(sym["st_value"], sym.name) for sym in symtab.iter_symbols()
                     if sym.name and sym["st_info"]["type"] == "STT_FUNC"]
    return _SourceParts(rows, _port_functions(), functions)
