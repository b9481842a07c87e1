"""The PowerPC ELF in unicorn (CPU model e500: unicorn's e200z5 model aborts at creation), every
executed instruction classified with capstone and costed by the e200z4 timing table
(``hil/e200z4_timing.toml``)."""

from __future__ import annotations

from pathlib import Path

from hil.budget.elf import ELF, SECTIONS, BudgetError
from hil.budget.parts import _source_parts
from hil.budget.timing import DEFAULT_TIMING, _category, load_timing  # noqa: F401 (re-exported)

RET_ADDR = 0x00008000  # a mapped page the called functions return to
STACK_TOP = 0x50010000  # the harness's own stack for Emulator.call (the booted firmware has its own in SRAM)
STACK_BASE = STACK_TOP - 0x10000
SRAM_PAGES = (0x40000000, 0x40030000)  # the MPC5644A's 192 KB, all of it mapped (the start-up writes every word)
BOOT_BLOCK = 0x00010000  # the flash boot block the BAM finds the RCHW in (the ELF's flash origin)
RCHW_BOOT_ID = 0x5A
MSR_EE = 0x8000
# what the core clears in MSR on an external input interrupt (Book E: EE, PR, FP, FE0, FE1, IS, DS;
# CE, ME and DE kept)
MSR_CLEARED_ON_ENTRY = 0x8000 | 0x4000 | 0x2000 | 0x0800 | 0x0100 | 0x0020 | 0x0010
STUB_ADDR = RET_ADDR + 0x100  # the emulator's own two instructions that write SRR0 and SRR1 (uncounted)
STUB_CODE = bytes.fromhex("7c7a03a6" "7c9b03a6")  # mtsrr0 r3; mtsrr1 r4
SPR_IVPR, SPR_IVOR0, SPR_L1CSR1 = 63, 400, 1011
L1CSR1_ICE = 0x1
CAN_MCR, CAN_MCR_BUSY = 0xFFFC0000, (1 << 25) | (1 << 27)  # SOFTRST, NOTRDY: the module finishes at once
# the peripheral pages the port layer touches (firmware/port/dg_port_hw.h): STM, eDMA (2 pages), INTC,
# FlexCAN A, eTPU registers and shared data memory, PIT
PERIPHERAL_PAGES = (0xFFF3C000, 0xFFF44000, 0xFFF45000, 0xFFF48000, 0xFFFC0000, 0xC3FC0000, 0xC3FC8000,
                    0xC3FF0000)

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
        self._map(SRAM_PAGES[0], SRAM_PAGES[1] - SRAM_PAGES[0])
        for vaddr, memsz, data in image.segments:
            base = vaddr & ~0xFFF
            self._map(base, ((vaddr + memsz + 0xFFF) & ~0xFFF) - base)
            self.uc.mem_write(vaddr, data)  # the harness's calls find .data initialised (boot() redoes it from flash)
        self.load_images = _load_images(elf)  # (flash address, bytes) of every segment stored in flash
        for paddr, data in self.load_images:
            base = paddr & ~0xFFF
            self._map(base, ((paddr + len(data) + 0xFFF) & ~0xFFF) - base)
            self.uc.mem_write(paddr, data)
        self.sections = {name: size for name, size in image.section_sizes.items() if name in SECTIONS}
        self.symbols = dict(image.addresses)
        self._map(RET_ADDR, 0x1000)
        self.uc.mem_write(STUB_ADDR, STUB_CODE)
        self._map(STACK_BASE, 0x10000)
        for page in PERIPHERAL_PAGES:
            self._map(page, 0x1000)
        self._decoded: dict[int, tuple[str, int, str]] = {}
        self._actions: dict[int, tuple[str, int, int]] = {}  # address -> the core-register effect the emulator follows
        self.memory = memory
        self.booted = False
        self.booting = False  # the start-up is running (boot())
        self.icache_on = True  # the harness's calls run with the cache on; boot() starts with it off
        self.ivpr = 0
        self.ivor: dict[int, int] = {}
        self.stack_range = (STACK_BASE, STACK_TOP)
        self.quiet = False  # the emulator's own instructions (the entry's SRR writes): not counted
        self.boot_cycles = 0
        self.boot_instructions = 0
        self._parts = _source_parts(elf, self.symbols) if breakdown else None
        self.reset_counts()
        self.uc.hook_add(UC_HOOK_CODE, self._hook)
        from unicorn import UC_HOOK_MEM_READ, UC_HOOK_MEM_WRITE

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
        """Cycles of the core's own work no instruction stands for (e.g. the exception entry).

        Parameters
        ----------
        part : str
            The budget's part to charge them to (with breakdown=True).
        cycles : int
            The cycles.
        """
        self.cycles += cycles
        if self._parts is not None:
            self.by_part[part] = self.by_part.get(part, 0) + cycles

    def _read(self, uc, access, address: int, size: int, value: int, _user) -> None:
        if address == CAN_MCR:  # FlexCAN's soft reset and its leaving freeze complete before the next read
            mcr = self.read_u32(CAN_MCR)
            if mcr & CAN_MCR_BUSY:
                self.write_u32(CAN_MCR, mcr & ~CAN_MCR_BUSY)
        if self.memory is not None and not self.quiet:
            self._stall(self.memory.load(address))

    def _write(self, uc, access, address: int, size: int, value: int, _user) -> None:
        lo, hi = self.stack_range
        if (lo <= address < hi or STACK_BASE <= address < STACK_TOP) and address < self.stack_low:
            self.stack_low = address
        if self.memory is not None and not self.quiet:  # the harness's stack too: it stands for the port's in SRAM
            self._stall(self.memory.store(address))

    def _act(self, uc, address: int) -> None:
        """What the firmware does to the core that the emulator must follow: the vector registers it
        writes (the interrupt entry's target), the cache it enables and the lines it locks."""
        kind, a, b = self._actions[address]
        P = self.P
        if kind == "mtspr":  # a = the SPR, b = the source register
            v = uc.reg_read(P.UC_PPC_REG_0 + b)
            if a == SPR_IVPR:
                self.ivpr = v
            elif SPR_IVOR0 <= a < SPR_IVOR0 + 16:
                self.ivor[a - SPR_IVOR0] = v
            elif a == SPR_L1CSR1:
                self.icache_on = bool(v & L1CSR1_ICE)
        elif kind == "icbtls":  # EA = (rA|0) + rB; unicorn's e500 model raises on it: done here, stepped over
            ea = (uc.reg_read(P.UC_PPC_REG_0 + a) if a else 0) + uc.reg_read(P.UC_PPC_REG_0 + b)
            if self.memory is not None:
                self.memory.lock(self.memory.locked | {(ea & 0xFFFFFFFF) >> self.memory.shift})
            uc.reg_write(P.UC_PPC_REG_PC, address + 4)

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
        if address == RET_ADDR or self.quiet:
            return
        if self.memory is not None:
            line = address >> self.memory.shift
            if line != self._line:  # a new line: the cache decides (the rest of a line is a hit)
                self._line = line
                if not self.icache_on:  # the cache off (the start-up before it enables it): every line a miss
                    self.memory.invalidate()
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
                action = _core_action(ins.mnemonic, ins.op_str)
                if action is not None:
                    self._actions[address] = action
            dec = (*dec[:2], parts.part(address) if parts is not None else "")
            self._decoded[address] = dec
        if address in self._actions:
            self._act(uc, address)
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
        saved = self._registers() if self.booted else None  # a booted CPU stays where it idles
        for i, a in enumerate(args):
            uc.reg_write(P.UC_PPC_REG_3 + i, int(a) & 0xFFFFFFFF)
        uc.reg_write(P.UC_PPC_REG_1, STACK_TOP - 0x100)
        uc.reg_write(P.UC_PPC_REG_LR, RET_ADDR)
        self._run(self.symbols[name], RET_ADDR)
        result = uc.reg_read(P.UC_PPC_REG_3)
        if saved is not None:
            self._restore(saved)
        return result

    def _run(self, begin: int, until: int) -> None:
        """Execute from ``begin`` until the PC reaches ``until``, counting; the last branch (the blr or
        rfi that got there) settled as taken."""
        self._line = -1  # the first fetch goes to the cache (the memory model may have been invalidated since)
        self.uc.emu_start(begin, until, timeout=0, count=50_000_000)
        if self._prev_branch is not None:
            self.cycles += self.timing["branch_taken"]
            self.by_category["branch_taken"] = self.by_category.get("branch_taken", 0) + 1
            if self._parts is not None:
                self._charge(self._prev_branch[1], self._prev_branch[0], self.timing["branch_taken"])
            self._prev_branch = None

    _REGS = ("CR", "CTR", "LR", "XER", "MSR", "PC")

    def _registers(self) -> tuple[list[int], list[int]]:
        P, uc = self.P, self.uc
        return ([uc.reg_read(P.UC_PPC_REG_0 + i) for i in range(32)],
                [uc.reg_read(getattr(P, f"UC_PPC_REG_{r}")) for r in self._REGS])

    def _restore(self, saved: tuple[list[int], list[int]]) -> None:
        P, uc = self.P, self.uc
        gprs, special = saved
        for i, v in enumerate(gprs):
            uc.reg_write(P.UC_PPC_REG_0 + i, v)
        for r, v in zip(self._REGS, special):
            uc.reg_write(getattr(P, f"UC_PPC_REG_{r}"), v)

    def boot(self, *, boot_law: int = 0, lock_lines=()) -> int:
        """Run the firmware from reset to its idle loop, as the chip does after power-up.

        The flashing tool's part first: the law the ECU starts with (``dg_port_boot_law``) and the
        code lines it locks (``dg_port_lock_table``) into the flash image. Then the SRAM is filled
        with a pattern (what the firmware reads it must have written: its .data copy, its .bss
        clear) and the BAM's part: the RCHW at the boot block checked, the reset vector after it
        taken with MSR[EE] = 0. The firmware does everything else (dg_port_start.S, dg_port_start.c);
        the emulator follows the vectors it sets, the cache it enables and the lines it locks.

        Parameters
        ----------
        boot_law : int
            The law's firmware code (a DG_GOV_* selection).
        lock_lines : iterable of int
            Line numbers (address >> log2(line)) to lock; at most the table's 128.

        Returns
        -------
        int
            The cycles from reset to the idle loop (memory stalls included).

        Raises
        ------
        BudgetError
            The ELF is not the port built from reset (no RCHW, no idle loop), the lock list is too
            long, or the start-up ends without interrupts enabled.
        """
        P, uc, sym = self.P, self.uc, self.symbols
        missing = [n for n in ("dg_rchw", "dg_port_idle", "dg_port_lock_table", "dg_port_boot_law",
                               "__dg_stack_base", "__dg_stack_top") if n not in sym]
        if missing:
            raise BudgetError(f"the ELF has no {', '.join(missing)}: it is not the port that runs from reset "
                              f"(rebuild it: make build/ppc/dg_ecu.elf)")
        lines = sorted(lock_lines)
        if len(lines) > 128:
            raise BudgetError(f"{len(lines)} lines to lock: the flash's lock table holds 128 (4 KB)")
        shift = self.memory.shift if self.memory is not None else 5
        table = b"".join(((ln << shift) & 0xFFFFFFFF).to_bytes(4, "big") for ln in lines)
        uc.mem_write(sym["dg_port_lock_table"], table + bytes(4 * 128 - len(table)))
        uc.mem_write(sym["dg_port_boot_law"], bytes([boot_law & 0xFF]))
        uc.mem_write(SRAM_PAGES[0], b"\xA5" * (SRAM_PAGES[1] - SRAM_PAGES[0]))
        rchw, vector = self.read_u32(BOOT_BLOCK), self.read_u32(BOOT_BLOCK + 4)
        if (rchw >> 16) & 0xFF != RCHW_BOOT_ID:
            raise BudgetError(f"no RCHW at 0x{BOOT_BLOCK:08X} (0x{rchw:08X}): the BAM would not boot this ELF")
        self.stack_range = (sym["__dg_stack_base"], sym["__dg_stack_top"])
        self.idle = sym["dg_port_idle"]
        if self.memory is not None:
            self.memory.lock(())
        self.icache_on, self.ivpr, self.ivor = False, 0, {}
        uc.reg_write(P.UC_PPC_REG_MSR, uc.reg_read(P.UC_PPC_REG_MSR) & ~MSR_CLEARED_ON_ENTRY)
        c0, i0 = self.total_cycles, self.instructions
        self.booting = True
        try:
            self._run(vector, self.idle)
        finally:
            self.booting = False
        self.boot_cycles, self.boot_instructions = self.total_cycles - c0, self.instructions - i0
        if not uc.reg_read(P.UC_PPC_REG_MSR) & MSR_EE:
            raise BudgetError("the start-up reached the idle loop with MSR[EE] = 0: no interrupt would ever come")
        if 4 not in self.ivor:
            raise BudgetError("the start-up never set IVOR4: the external input interrupt has no handler")
        self.idle_sp = uc.reg_read(P.UC_PPC_REG_1)
        self.booted = True
        return self.boot_cycles

    def interrupt(self) -> None:
        """An external input interrupt taken at the idle loop, as the core takes it.

        SRR0 the idle loop, SRR1 the MSR, MSR[EE] (and the rest of :data:`MSR_CLEARED_ON_ENTRY`)
        cleared, the fetch at IVPR | IVOR4 (the firmware's); it runs until its rfi returns to the
        idle loop. The entry costs the timing table's ``exception_entry``; the INTC's IACKR is the
        caller's to set.

        Raises
        ------
        BudgetError
            Not booted, or interrupts masked at the idle loop.
        """
        if not self.booted:
            raise BudgetError("interrupt() before boot(): the firmware has not set its vectors")
        P, uc = self.P, self.uc
        msr = uc.reg_read(P.UC_PPC_REG_MSR)
        if not msr & MSR_EE:
            raise BudgetError("an interrupt at the idle loop with MSR[EE] = 0: the firmware left interrupts masked")
        saved = self._registers()
        uc.reg_write(P.UC_PPC_REG_3, self.idle)
        uc.reg_write(P.UC_PPC_REG_4, msr)
        self.quiet = True
        try:
            uc.emu_start(STUB_ADDR, STUB_ADDR + len(STUB_CODE), timeout=0, count=len(STUB_CODE) // 4)
        finally:
            self.quiet = False
        self._restore(saved)
        uc.reg_write(P.UC_PPC_REG_MSR, msr & ~MSR_CLEARED_ON_ENTRY)
        entry = self.timing.get("exception_entry", 0)
        self.add_cycles("interrupt entry and exit", entry)
        if self._parts is not None:
            self.by_function["(the core's entry)"] = self.by_function.get("(the core's entry)", 0) + entry
        self._run((self.ivpr & 0xFFFF0000) | (self.ivor[4] & 0xFFF0), self.idle)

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


def _core_action(mnemonic: str, op_str: str) -> tuple[str, int, int] | None:
    """The core-register effect of an instruction the emulator follows (:meth:`Emulator._act`):
    ("mtspr", spr, source register) for IVPR, IVOR0-15 and L1CSR1, ("icbtls", rA, rB); None else."""
    ops = [o.strip() for o in op_str.split(",")]
    try:
        if mnemonic == "mtspr" and len(ops) == 2:
            spr = int(ops[0], 0)
            if spr in (SPR_IVPR, SPR_L1CSR1) or SPR_IVOR0 <= spr < SPR_IVOR0 + 16:
                return ("mtspr", spr, int(ops[1].lstrip("r")))
        elif mnemonic == "icbtls" and len(ops) == 3:
            return ("icbtls", int(ops[1].lstrip("r")), int(ops[2].lstrip("r")))
    except ValueError:
        return None
    return None


def _load_images(elf: Path) -> list[tuple[int, bytes]]:
    """(physical address, bytes) of every loaded segment whose image the flash holds (its load
    address differs from its run address: .data's initial values), as a flashing tool writes them."""
    from elftools.elf.elffile import ELFFile

    out = []
    with open(elf, "rb") as f:
        for seg in ELFFile(f).iter_segments():
            if seg["p_type"] == "PT_LOAD" and seg["p_filesz"] and seg["p_paddr"] != seg["p_vaddr"]:
                out.append((int(seg["p_paddr"]), seg.data()[:seg["p_filesz"]]))
    return out
