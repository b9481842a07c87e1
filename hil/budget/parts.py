"""The budget's breakdown by source part: each executed address of the PowerPC ELF by the source file
its DWARF line says (inlined code counts where it was written), the port's C file by function."""

from __future__ import annotations

from pathlib import Path

from hil.budget.elf import BudgetError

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
