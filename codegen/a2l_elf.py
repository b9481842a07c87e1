"""The build's ELF checked against the render context before the A2L describes it (split from
:mod:`codegen.a2l`): every symbol the A2L names present with the context's size, and the reference
page (flash) holding the context's values, so that an A2L never describes a stale build.
"""

from __future__ import annotations

import re
import struct

from .elf import REMAKE, ElfImage


def _check_symbols(ctx: dict, elf: ElfImage) -> dict[str, int]:
    """Every symbol the A2L names, present in the ELF with the size the context gives it; returns
    {symbol: size}. Raises A2lError naming the command that rebuilds the ELF."""
    from .a2l import DATATYPES, A2lError  # noqa: F401  (a2l imports this module)

    cal = ctx["calibration"]
    sizes = {}
    for s in cal["symbols"]:
        sizes[s["symbol"]] = sizes[s["symbol"] + "_ref"] = int(s["size"])
    sizes[cal["axis"]["symbol"]] = 4 * int(cal["axis"]["count"])
    sizes["dg_meas"] = int(cal["meas_size"])
    how = f"rebuild it from the generated folder ({REMAKE[elf.kind]}; `make generate` first if the design changed)"
    for name, size in sizes.items():
        sym = elf.symbols.get(name)
        if sym is None:
            raise A2lError(f"{elf.path} has no symbol {name}: not a build of this firmware, or stripped; {how}")
        if sym.size != size:
            raise A2lError(f"{elf.path}: {name} is {sym.size} bytes, the render context lays it out in {size}: "
                           f"the ELF is stale against the generated folder; {how}")
        if not 0 <= sym.value - elf.base < 2**32:
            raise A2lError(f"{elf.path}: {name} at 0x{sym.value:X} is outside XCP's 32-bit address space")
    return sizes


def _context_value(ctx: dict, obj: dict):
    """The raw value(s) the context gives a calibration object (None where it holds none)."""
    root = {"dg_tables": ctx["tables"], "dg_cal": ctx["cal"],
            "dg_pid_sched": (ctx.get("pid_schedule") or {}).get("rows")}[obj["symbol"]]
    node = root
    for index, key in re.findall(r"\[(\d+)\]|\.(\w+)", obj["member"]):
        try:
            node = node[int(index)] if index else node[key]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _decode(raw: bytes, datatype: str, count: int, little: bool) -> list[int]:
    from .a2l import DATATYPES, A2lError  # noqa: F401  (a2l imports this module)

    fmt = ("<" if little else ">") + DATATYPES[datatype][2] * count
    return list(struct.unpack(fmt, raw))


def _check_reference_page(ctx: dict, elf: ElfImage) -> int:
    """The reference page (flash) of the ELF holds the context's values: the ELF was built from this
    generation (the same formats, so the same conversions). Returns how many objects were compared."""
    from .a2l import DATATYPES, A2lError  # noqa: F401  (a2l imports this module)

    compared = 0
    for o in ctx["calibration"]["objects"]:
        want = _context_value(ctx, o)
        raw = elf.read(o["symbol"] + "_ref", int(o["offset"]), int(o["size"]) * int(o["count"]))
        if want is None or raw is None:
            continue
        got = _decode(raw, o["a2l_type"], int(o["count"]), elf.little_endian)
        if got != (list(want) if isinstance(want, list) else [want]):
            raise A2lError(f"{elf.path}: {o['name']} on the reference page is {got[:4]}, the render context has "
                           f"{want if not isinstance(want, list) else want[:4]}: the ELF was built from another "
                           f"generation; rebuild it ({REMAKE[elf.kind]})")
        compared += 1
    axis = ctx["calibration"]["axis"]
    raw = elf.read(axis["symbol"], 0, 4 * int(axis["count"]))
    if raw is not None and _decode(raw, "SLONG", int(axis["count"]), elf.little_endian) != list(axis["values"]):
        raise A2lError(f"{elf.path}: {axis['symbol']} is not the context's reference speeds: rebuild it "
                       f"({REMAKE[elf.kind]})")
    return compared
