"""The ECU's A2L (ASAM MCD-2 MC 1.7): what a calibration tool (an XCP master) needs to read and
write the governor's calibration and watch its measurements, rendered from the render context
(``dg_context.json``, its ``calibration`` part made by :mod:`codegen.calpage`) and the symbols of
one build's ELF (the host's cffi module or the PowerPC ELF); re-imported with pya2ldb to check it.

Pipeline, as for the C: :func:`a2l_context` computes every number and name (addresses from the ELF's
``.symtab``, conversions from the Q formats, limits from the proven write ranges, the XCP on CAN IDs
from the DBC) into plain data, the template ``templates/dg_ecu.a2l.j2`` only lays it out
(:func:`render_a2l`), the caller writes the string (:func:`write_a2l`). ``validate_a2l``
(``codegen/a2l_check.py``, also reachable here) imports the file with pya2ldb, fails on any warning or error it reports, and reads every object back
against the context.

Addresses are XCP addresses, what the firmware's XCP slave takes: the symbol's link address plus the
object's offset. For the PowerPC ELF (an executable) that is the absolute address; for the host's
shared object, the address relative to the object's ELF header, ``(uintptr_t)&sym -
(uintptr_t)&__ehdr_start``, which is the symbol's ``st_value`` (the header is at link address 0).

Conversions: raw = round(physical x 2^frac) for every fixed-point value. ASAP2's RAT_FUNC maps
physical to internal, int = (a p^2 + b p + c) / (d p^2 + e p + f), so COEFFS 0 2^frac 0 0 0 1; a
value without a fraction (frac 0) is IDENTICAL. The mode and the governor law read as words
(COMPU_VTAB of ``DG_MODE_*``, firmware/include/dg_gov.h, and ``DG_GOV_*``, codegen/laws.py), each ``DG_FAULT_*`` bit
of the status word as a measurement of its own (BIT_MASK, firmware/include/dg_status.h).
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import struct
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

from jinja2 import Environment, FileSystemLoader, StrictUndefined

from .generate import DBC_PATH, TEMPLATES, context_json

if TYPE_CHECKING:
    from .a2l_check import A2lReport

__all__ = ["A2lError", "ElfImage", "a2l_context", "read_elf", "render_a2l", "render_a2l_context", "write_a2l"]

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE_INCLUDE = ROOT / "firmware" / "include"
TEMPLATE = "dg_ecu.a2l.j2"
ASAP2_VERSION = (1, 71)
NAME = "dieselgov"

# The XCP slave's protocol parameters, as the firmware implements them (firmware/include/dg_xcp.h:
# DG_XCP_MAX_CTO, _MAX_DTO, _MAX_BS, _DAQ_LISTS, _ODT_PAYLOAD, _TS_BYTES, its commands; a change there
# is a change here): XCP 1.0 on classic CAN, one packet per frame, dynamic DAQ lists sampled at one
# event, the control step.
XCP_SLAVE = {
    "version": 0x0100,
    "timeouts_ms": (1000, 2000, 0, 0, 0, 0, 0),  # T1 (commands), T2 (DOWNLOAD_NEXT block), T3..T7 unused
    "max_cto": 8,
    "max_dto": 8,
    # DOWNLOAD and DOWNLOAD_NEXT blocks of at most MAX_BS frames (6 data bytes each, the stage's 256
    # bytes), no minimum separation
    "max_bs": 42, "min_st": 0,
    "optional_cmds": ("GET_COMM_MODE_INFO", "GET_ID", "GET_SEED", "UNLOCK", "SET_MTA", "UPLOAD", "SHORT_UPLOAD",
                      "DOWNLOAD", "DOWNLOAD_NEXT", "SET_DAQ_PTR", "WRITE_DAQ", "SET_DAQ_LIST_MODE",
                      "START_STOP_DAQ_LIST", "START_STOP_SYNCH", "GET_DAQ_PROCESSOR_INFO", "GET_DAQ_RESOLUTION_INFO",
                      "GET_DAQ_EVENT_INFO", "FREE_DAQ", "ALLOC_DAQ", "ALLOC_ODT", "ALLOC_ODT_ENTRY"),
    "daq_lists": 4,            # MAX_DAQ (all dynamic)
    "max_odt_entry_size": 7,   # MAX_DTO - 1 PID byte
    "timestamp_bytes": 4,      # 1 us per tick
}
# the DAQ event channels: (name, short name, number)
EVENTS = (("control step", "ctrl", 0),)
CONTROL_STEP_EVENT = 0
XCP_FRAMES = ("XcpCmd", "XcpRes")  # the DBC's master -> slave and slave -> master frames

# ASAP2 datatype -> (size, signed, struct format)
DATATYPES = {"UBYTE": (1, False, "B"), "SBYTE": (1, True, "b"), "UWORD": (2, False, "H"), "SWORD": (2, True, "h"),
             "ULONG": (4, False, "I"), "SLONG": (4, True, "i"), "A_UINT64": (8, False, "Q"), "A_INT64": (8, True, "q")}
# one alignment for the types both targets' ABIs align naturally (x86-64 System V, 32-bit PowerPC
# EABI: int64 on 8 bytes in both); the layouts of codegen/calpage.py assume it
ALIGNMENTS = (("ALIGNMENT_BYTE", 1), ("ALIGNMENT_WORD", 2), ("ALIGNMENT_LONG", 4), ("ALIGNMENT_INT64", 8),
              ("ALIGNMENT_FLOAT16_IEEE", 2), ("ALIGNMENT_FLOAT32_IEEE", 4), ("ALIGNMENT_FLOAT64_IEEE", 8))
# the commands that make each kind of ELF, for error messages
REMAKE = {"host": "`make build`", "ppc": "`make build/ppc/dg_ecu.elf`"}
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_.\[\]]*")


class A2lError(ValueError):
    """The A2L cannot be made (a stale or foreign ELF, a missing symbol) or pya2ldb refused it;
    the message names the file, the object and the command that fixes it."""


# ------------------------------------------------------------------------------------- ELF --
@dataclass(frozen=True)
class ElfSymbol:
    value: int  # st_value: the link address
    size: int
    section: int  # st_shndx (an int for a defined symbol)


@dataclass(frozen=True)
class ElfImage:
    """What the A2L takes from an ELF: its byte order, its symbols, and the bytes of its loaded sections."""

    path: Path
    sha256: str
    little_endian: bool
    shared: bool  # ET_DYN (the host's cffi module): XCP addresses relative to the ELF header
    base: int  # link address of the ELF header (ET_DYN) or 0 (ET_EXEC: absolute addresses)
    machine: str
    symbols: dict[str, ElfSymbol]
    sections: dict[int, tuple[int, bytes | None]]  # index -> (address, data; None for NOBITS)

    @property
    def kind(self) -> str:
        return "host" if self.shared else "ppc"

    def xcp_address(self, name: str) -> int:
        return self.symbols[name].value - self.base

    def read(self, name: str, offset: int, size: int) -> bytes | None:
        """``size`` bytes at ``offset`` into symbol ``name`` as the image holds them (None: .bss)."""
        sym = self.symbols[name]
        addr, data = self.sections.get(sym.section, (0, None))
        if data is None:
            return None
        start = sym.value - addr + offset
        return data[start:start + size]


def read_elf(path: Path) -> ElfImage:
    """The symbols, byte order and section data of an ELF file. Raises A2lError."""
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile

    path = Path(path)
    if not path.is_file():
        raise A2lError(f"{path} does not exist: build it ({REMAKE['host']} for the host module, "
                       f"{REMAKE['ppc']} for the PowerPC ELF)")
    raw = path.read_bytes()
    try:
        with path.open("rb") as f:
            elf = ELFFile(f)
            symtab = elf.get_section_by_name(".symtab")
            if symtab is None:
                raise A2lError(f"{path} has no symbol table (.symtab): a stripped build cannot be described")
            symbols = {}
            for s in symtab.iter_symbols():
                if s.name and isinstance(s["st_shndx"], int) and s["st_info"]["type"] == "STT_OBJECT":
                    symbols.setdefault(s.name, ElfSymbol(int(s["st_value"]), int(s["st_size"]), int(s["st_shndx"])))
            sections = {}
            for i, sec in enumerate(elf.iter_sections()):
                if sec["sh_flags"] & 0x2:  # SHF_ALLOC: loaded
                    sections[i] = (int(sec["sh_addr"]), None if sec["sh_type"] == "SHT_NOBITS" else sec.data())
            shared = elf["e_type"] == "ET_DYN"
            # the ELF header's link address: the load segment that maps file offset 0
            base = next((int(seg["p_vaddr"]) for seg in elf.iter_segments()
                         if seg["p_type"] == "PT_LOAD" and seg["p_offset"] == 0), 0) if shared else 0
            image = ElfImage(path, hashlib.sha256(raw).hexdigest(), elf.little_endian, shared, base,
                             str(elf["e_machine"]), symbols, sections)
    except (ELFError, OSError, ValueError) as exc:
        if isinstance(exc, A2lError):
            raise
        raise A2lError(f"{path} is not an ELF file pyelftools can read: {exc}") from None
    return image


# ------------------------------------------------------------------------- the A2L's content --
def _frac_float(raw: int, frac: int, toward: int = 0) -> float:
    """raw / 2^frac as a double; ``toward`` -1 / +1: rounded down / up when inexact (a limit stays
    inside the raw range it stands for)."""
    exact = Fraction(raw, 1 << frac)
    v = float(exact)
    if toward < 0 and Fraction(v) > exact:
        v = math.nextafter(v, -math.inf)
    elif toward > 0 and Fraction(v) < exact:
        v = math.nextafter(v, math.inf)
    return v


def _num(x: float | int) -> str:
    """A number as A2L writes it: the shortest text that reads back as the same double."""
    if isinstance(x, int):
        return str(x)
    return str(int(x)) if x.is_integer() and abs(x) < 2**53 else repr(x)


def _text(s: str, what: str) -> str:
    """A string for the A2L: ASCII, no double quote."""
    if not s.isascii():
        raise A2lError(f"{what}: {s!r} is not ASCII")
    return s.replace('"', "'")


def _ident(name: str) -> str:
    if not _IDENT.fullmatch(name) or len(name) > 1024:
        raise A2lError(f"{name!r} is not an A2L identifier")
    return name


def _type_range(datatype: str) -> tuple[int, int]:
    size, signed, _ = DATATYPES[datatype]
    return (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)


def _slug(unit: str) -> str:
    return re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9]", "_", unit)).strip("_") or "u"


def _defines(header: str, pattern: str) -> list[tuple]:
    """The matches of ``pattern`` (a regex over one ``#define`` line) in a firmware header."""
    path = FIRMWARE_INCLUDE / header
    found = [m.groups() for m in re.finditer(pattern, path.read_text(encoding="utf-8"), flags=re.M)]
    if not found:
        raise A2lError(f"{path}: no {pattern!r}: the A2L's value tables are read from it")
    return found


def _value_tables() -> dict[str, list[tuple[int, str]]]:
    """The words of the mode (dg_gov.h) and the governor law (the registry's codes, codegen/laws.py), by
    measurement."""
    from .laws import law_codes

    mode = _defines("dg_gov.h", r"^#define DG_MODE_([A-Z_]+) (\d+)U\b")
    return {"meas.mode": sorted((int(v), n) for n, v in mode), "meas.governor": law_codes()}


def _fault_bits() -> list[tuple[str, int, str]]:
    """(name, bit, comment) of every DG_FAULT_* bit of dg_status.h."""
    return [(n.lower(), int(b), c.strip()) for n, b, c in
            _defines("dg_status.h", r"^#define DG_FAULT_([A-Z_]+)\s+\(1UL << (\d+)\)\s*/\*(.*?)\*/")]


def _xcp_can(dbc_path: Path) -> dict:
    """The XCP on CAN frame IDs (by frame name) and the bit rate, read from the DBC."""
    import cantools

    try:
        db = cantools.database.load_file(dbc_path, database_format="dbc", strict=True)
        master, slave = (db.get_message_by_name(n) for n in XCP_FRAMES)
    except (OSError, KeyError, ValueError, cantools.database.Error) as exc:
        raise A2lError(f"{dbc_path}: cannot read the XCP frames {', '.join(XCP_FRAMES)}: {exc}") from None
    for m in (master, slave):
        if m.is_extended_frame or m.length != XCP_SLAVE["max_cto"]:
            raise A2lError(f"{dbc_path}: {m.name} must be a standard-ID frame of {XCP_SLAVE['max_cto']} bytes")
    baud = db.buses[0].baudrate if db.buses else None
    if not baud:
        raise A2lError(f"{dbc_path}: no Baudrate attribute: the A2L's BAUDRATE is read from it")
    return {"version": f"0x{XCP_SLAVE['version']:04X}", "master": f"0x{master.frame_id:X}",
            "slave": f"0x{slave.frame_id:X}", "baudrate": int(baud), "master_id": master.frame_id,
            "slave_id": slave.frame_id}


def _check_symbols(ctx: dict, elf: ElfImage) -> dict[str, int]:
    """Every symbol the A2L names, present in the ELF with the size the context gives it; returns
    {symbol: size}. Raises A2lError naming the command that rebuilds the ELF."""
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
    fmt = ("<" if little else ">") + DATATYPES[datatype][2] * count
    return list(struct.unpack(fmt, raw))


def _check_reference_page(ctx: dict, elf: ElfImage) -> int:
    """The reference page (flash) of the ELF holds the context's values: the ELF was built from this
    generation (the same formats, so the same conversions). Returns how many objects were compared."""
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


class _Conversions:
    """One COMPU_METHOD per distinct (fraction bits, unit); value tables by measurement."""

    def __init__(self):
        self.methods: dict[tuple, dict] = {}
        self.vtabs: list[dict] = []

    def fixed(self, frac: int, unit: str, magnitude: float) -> str:
        key = (frac, unit)
        cm = self.methods.get(key)
        if cm is None:
            name = f"CM.{'Q' + str(frac) if frac else 'IDENT'}" + (f".{_slug(unit)}" if unit else "")
            if any(m["name"] == name for m in self.methods.values()):
                raise A2lError(f"two conversions would be named {name}: units {unit!r} and another one alike")
            cm = self.methods[key] = {
                "name": _ident(name), "frac": frac, "magnitude": 0.0, "unit": _text(unit, name),
                "long": f"raw = physical x 2^{frac}" if frac else "raw = physical",
                "type": "RAT_FUNC" if frac else "IDENTICAL",
                # int = (0 p^2 + 2^frac p + 0) / (0 p^2 + 0 p + 1): physical to internal
                "coeffs": ["0", str(1 << frac), "0", "0", "0", "1"] if frac else None, "table": None}
        cm["magnitude"] = max(cm["magnitude"], abs(magnitude))
        return cm["name"]

    def verbal(self, name: str, long: str, pairs: list[tuple[int, str]], default: str) -> str:
        vt = f"VT.{name}"
        self.vtabs.append({"name": _ident(vt), "long": _text(long, vt), "default": default,
                           "pairs": [(str(v), _text(t, vt)) for v, t in pairs]})
        cm = f"CM.{name}"
        self.methods[("vtab", name)] = {"name": _ident(cm), "frac": 0, "magnitude": max(v for v, _ in pairs),
                                        "unit": "", "long": _text(long, cm), "type": "TAB_VERB", "coeffs": None,
                                        "table": vt}
        return cm

    def rendered(self) -> list[dict]:
        out = []
        for cm in self.methods.values():
            # %Length.Layout: the decimals that resolve one LSB, the digits of the largest value
            decimals = math.ceil(cm["frac"] * math.log10(2)) if cm["frac"] else 0
            digits = len(str(int(cm["magnitude"]))) + 1
            out.append({**cm, "format": f"%{digits + decimals + (1 if decimals else 0)}.{decimals}"})
        return out


def a2l_context(ctx: dict, elf_path: Path, *, dbc_path: Path = DBC_PATH, byte_order: str | None = None) -> dict:
    """Everything the A2L template lays out, as plain data, from a render context and one build's ELF.

    Parameters
    ----------
    ctx : dict
        The render context (``dg_context.json``, :func:`codegen.generate.build_context`).
    elf_path : Path
        The build the A2L describes: the host's cffi module (``build/ecu/release/_dg_ecu_release*.so``)
        or the PowerPC ELF (``build/ppc/dg_ecu.elf``).
    dbc_path : Path, keyword-only
        The DBC whose ``XcpCmd`` and ``XcpRes`` frames give CAN_ID_MASTER and CAN_ID_SLAVE.
    byte_order : {"MSB_FIRST", "MSB_LAST"} or None, keyword-only
        The ECU's byte order; default the ELF's (big-endian PowerPC: MSB_FIRST). A value the ELF
        contradicts is refused.

    Returns
    -------
    dict
        The template's context; ``["expect"]`` holds what :func:`validate_a2l` checks the re-import
        against.

    Raises
    ------
    A2lError
        A missing or unreadable ELF, a symbol missing or of another size than the context's, a
        reference page that is not the context's values (a stale build), or a DBC without the XCP frames.
    """
    elf = read_elf(elf_path)
    own = "MSB_LAST" if elf.little_endian else "MSB_FIRST"
    if byte_order not in (None, own):
        raise A2lError(f"byte_order = {byte_order!r}, but {elf.path} is {'little' if elf.little_endian else 'big'}-"
                       f"endian ({own})")
    cal = ctx["calibration"]
    sizes = _check_symbols(ctx, elf)
    compared = _check_reference_page(ctx, elf)
    conv, layouts = _Conversions(), _Layouts()
    segments = _segments(cal, elf, sizes)
    characteristics, expect_chars = _characteristics(cal, elf, conv, layouts)
    ax = cal["axis"]
    ax_frac = int(ax["frac"])
    ax_lo, ax_hi = _frac_float(min(ax["values"]), ax_frac, +1), _frac_float(max(ax["values"]), ax_frac, -1)
    axis_pts = [{"name": "ReferenceSpeed",
                 "long": "reference speeds of the DOLMMPC tables (the table in force follows the measured speed)",
                 "address": f"0x{elf.xcp_address(ax['symbol']):X}", "input": "meas.x",
                 "layout": layouts.get("SLONG", axis=True),
                 "conversion": conv.fixed(ax_frac, ax["unit"], ax_hi), "count": int(ax["count"]),
                 "lower": _num(ax_lo), "upper": _num(ax_hi), "unit": _text(ax["unit"], "ReferenceSpeed")}]
    measurements, expect_meas = _measurements(cal, elf, conv)
    can = _xcp_can(Path(dbc_path))
    epk = None
    if "dg_epk" in elf.symbols:  # an EPROM identifier in the image: the tool checks it on connect
        text = (elf.read("dg_epk", 0, elf.symbols["dg_epk"].size) or b"").split(b"\0")[0].decode("ascii", "replace")
        epk = {"address": f"0x{elf.xcp_address('dg_epk'):X}", "text": _text(text, "dg_epk")}
    host = elf.shared
    design = str(ctx.get("design_sha256", ""))
    return {
        "banner": {"title": f"{NAME} governor ECU: ASAM MCD-2 MC {ASAP2_VERSION[0]}.{ASAP2_VERSION[1]} description "
                            "for XCP on CAN",
                   "context_sha256": hashlib.sha256(context_json(ctx).encode()).hexdigest(), "design_sha256": design,
                   "elf_name": elf.path.name, "elf_sha256": elf.sha256,
                   "addressing": "relative to the shared object's ELF header (&sym - &__ehdr_start)" if host else
                                 "the absolute link addresses"},
        "asap2_version": ASAP2_VERSION,
        "project": {"name": NAME, "long": "model-predictive speed governor of a marine diesel",
                    "header": "the governor ECU's calibration and measurements", "version": f"design {design[:12]}",
                    "number": NAME},
        "module": {"name": NAME, "long": f"the governor ECU ({'host build' if host else 'PowerPC build'})",
                   "common": "natural alignment on both targets"},
        "byte_order": own, "alignments": ALIGNMENTS,
        "mod_par": {"comment": "", "version": f"design {design[:12]}", "epk": epk, "ecu": NAME,
                    "cpu": f"{'host' if host else 'PowerPC e200z4 (MPC5644A)'} ({elf.machine})"},
        "segments": segments, "xcp": _xcp(own, can),
        "compu_methods": conv.rendered(), "compu_vtabs": conv.vtabs, "record_layouts": layouts.rendered(),
        "axis_pts": axis_pts, "characteristics": characteristics, "measurements": measurements,
        "expect": {"characteristics": expect_chars, "measurements": expect_meas, "segments": segments,
                   "axis": {"name": "ReferenceSpeed", "address": elf.xcp_address(ax["symbol"]), "frac": ax_frac,
                            "count": int(ax["count"]), "values": list(ax["values"])},
                   "byte_order": own, "can": can, "reference_values_compared": compared, "epk": epk},
    }


def _segments(cal: dict, elf: ElfImage, sizes: dict[str, int]) -> list[dict]:
    """The MEMORY_SEGMENTs: the working page (calibration data in RAM, written online), its reference
    twin in flash (data a tool reads but only a new flash image changes: OFFLINE_DATA), the axis
    (flash) and the measurements (RAM variables)."""
    out = []

    def segment(symbol, long, prg, mem):
        out.append({"name": _ident(symbol), "long": long, "prg_type": prg, "memory_type": mem, "attribute": "INTERN",
                    "address": f"0x{elf.xcp_address(symbol):X}", "size": f"0x{sizes[symbol]:X}",
                    "address_int": elf.xcp_address(symbol), "size_int": sizes[symbol]})

    for s in cal["symbols"]:
        segment(s["symbol"], f"working page {s['symbol']} (RAM: what the governor reads, XCP writes)", "DATA", "RAM")
        segment(s["symbol"] + "_ref", f"reference page of {s['symbol']} (flash: copied to RAM at power-up)",
                "OFFLINE_DATA", "FLASH")
    segment(cal["axis"]["symbol"], "the reference speeds of the DOLMMPC tables (flash)", "OFFLINE_DATA", "FLASH")
    segment("dg_meas", "what an engineer watches, filled at every control step (RAM)", "VARIABLES", "RAM")
    return out


class _Layouts:
    """One RECORD_LAYOUT per datatype, for values (FNC_VALUES) and for the axis (AXIS_PTS_X)."""

    def __init__(self):
        self.used: dict[str, dict] = {}

    def get(self, datatype: str, axis: bool = False) -> str:
        name = f"RL.{'AXIS' if axis else 'FNC'}.{datatype}"
        self.used.setdefault(name, {"name": name, "datatype": datatype, "axis": axis})
        return name

    def rendered(self) -> list[dict]:
        return list(self.used.values())


def _characteristics(cal: dict, elf: ElfImage, conv: _Conversions, layouts: _Layouts) -> tuple[list, list]:
    """A CHARACTERISTIC per calibration object, limits the physical values of its write range (of its
    type's range when read-only, rounded inward); and what the re-import must give back."""
    out, expect = [], []
    for o in cal["objects"]:
        frac, dt, count = int(o["frac"]), o["a2l_type"], int(o["count"])
        raw_lo, raw_hi = int(o["raw_min"]), int(o["raw_max"])
        t_lo, t_hi = _type_range(dt)
        if not t_lo <= raw_lo <= raw_hi <= t_hi:
            raise A2lError(f"{o['name']}: raw range [{raw_lo}, {raw_hi}] does not fit {dt}")
        lo, hi = _frac_float(raw_lo, frac, +1), _frac_float(raw_hi, frac, -1)
        name = _ident(o["name"])
        address = elf.xcp_address(o["symbol"]) + int(o["offset"])
        comment = o["comment"] + (" (derived: recomputed by the firmware after a change)" if o["derived"] else "")
        out.append({"name": name, "long": _text(comment, name), "type": "VAL_BLK" if count > 1 else "VALUE",
                    "address": f"0x{address:X}", "layout": layouts.get(dt),
                    "conversion": conv.fixed(frac, o["unit"], max(abs(lo), abs(hi))), "lower": _num(lo),
                    "upper": _num(hi), "dims": [count] if count > 1 else None, "unit": _text(o["unit"], name),
                    "read_only": not o["writable"]})
        ref = elf.read(o["symbol"] + "_ref", int(o["offset"]), int(o["size"]))
        expect.append({"name": name, "address": address, "datatype": dt, "frac": frac, "count": count,
                       "raw_min": raw_lo, "raw_max": raw_hi, "lower": lo, "upper": hi, "read_only": not o["writable"],
                       "unit": o["unit"], "value": _decode(ref, dt, 1, elf.little_endian)[0] if ref else None})
    return out, expect


def _measurements(cal: dict, elf: ElfImage, conv: _Conversions) -> tuple[list, list]:
    """A MEASUREMENT per field of dg_meas, sampled at the control-step event, its limits clipped to
    what its type holds; the mode and the law as words, each fault bit of the status word on its own."""
    tables = _value_tables()
    out, expect = [], []
    base = elf.xcp_address("dg_meas")

    def add(name, long, dt, frac, unit, lo, hi, offset, *, cm=None, bit_mask=None):
        t_lo, t_hi = _type_range(dt)
        if bit_mask is None:  # the A2L's limits never claim more than the type holds
            lo, hi = max(lo, _frac_float(t_lo, frac, +1)), min(hi, _frac_float(t_hi, frac, -1))
        out.append({"name": _ident(name), "long": _text(long, name), "datatype": dt,
                    "conversion": cm or conv.fixed(frac, unit, max(abs(lo), abs(hi))), "resolution": 1, "accuracy": 0,
                    "lower": _num(lo), "upper": _num(hi), "address": f"0x{base + offset:X}",
                    "bit_mask": f"0x{bit_mask:X}" if bit_mask else None, "discrete": cm is not None,
                    "unit": _text(unit, name), "event": CONTROL_STEP_EVENT})
        expect.append({"name": name, "address": base + offset, "datatype": dt, "frac": frac, "lower": lo, "upper": hi,
                       "bit_mask": bit_mask, "table": dict(tables.get(name, ())) or None})

    for m in cal["measurements"]:
        cm = None
        if m["name"] in tables:
            cm = conv.verbal(m["name"][len("meas."):], m["comment"], tables[m["name"]], "unknown")
        add(m["name"], m["comment"], m["a2l_type"], int(m["frac"]), m["unit"], float(m["phys_min"]),
            float(m["phys_max"]), int(m["offset"]), cm=cm)
        if m["name"] == "meas.status":
            flag = conv.verbal("fault", "a fault bit of the status word", [(0, "clear"), (1, "set")], "unknown")
            for bit_name, bit, comment in _fault_bits():
                add(f"meas.status.{bit_name}", f"status bit {bit}: {comment}", m["a2l_type"], 0, "", 0.0, 1.0,
                    int(m["offset"]), cm=flag, bit_mask=1 << bit)
    return out, expect


def _xcp(byte_order: str, can: dict) -> dict:
    """The module's IF_DATA XCP: the protocol layer, dynamic DAQ at the events, XCP on CAN."""
    s = XCP_SLAVE
    return {**{k: s[k] for k in ("max_cto", "max_dto", "optional_cmds", "max_bs", "min_st")},
            "version": f"0x{s['version']:04X}", "timeouts_ms": list(s["timeouts_ms"]),
            "byte_order": f"BYTE_ORDER_{byte_order}", "granularity": "ADDRESS_GRANULARITY_BYTE",
            "daq": {"config": "DYNAMIC", "max_daq": s["daq_lists"], "max_event_channel": len(EVENTS), "min_daq": 0,
                    "optimisation": "OPTIMISATION_TYPE_DEFAULT", "address_extension": "ADDRESS_EXTENSION_FREE",
                    "identification": "IDENTIFICATION_FIELD_TYPE_ABSOLUTE",
                    "granularity": "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE", "max_odt_entry_size": s["max_odt_entry_size"],
                    "overload": "NO_OVERLOAD_INDICATION",
                    "timestamp": {"ticks": 1, "unit": "UNIT_1US",
                                  "size": {1: "SIZE_BYTE", 2: "SIZE_WORD", 4: "SIZE_DWORD"}[s["timestamp_bytes"]]}},
            # TIME_CYCLE 0: the control step follows the crank angle, it has no period
            "events": [{"name": n, "short_name": short, "number": k, "max_daq_list": s["daq_lists"], "time_cycle": 0,
                        "time_unit": 0, "priority": 0} for n, short, k in EVENTS],
            "can": can}


def render_a2l(ctx: dict, elf_path: Path, *, dbc_path: Path = DBC_PATH, byte_order: str | None = None) -> str:
    """The A2L text for one build (arguments and errors as :func:`a2l_context`); the caller writes it."""
    return render_a2l_context(a2l_context(ctx, elf_path, dbc_path=dbc_path, byte_order=byte_order))


def render_a2l_context(a2l: dict) -> str:
    """The A2L text of an :func:`a2l_context` (the template only lays it out)."""
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), undefined=StrictUndefined, keep_trailing_newline=True,
                      trim_blocks=True, lstrip_blocks=True, autoescape=False)
    return env.get_template(TEMPLATE).render(**a2l)


def write_a2l(path: Path, text: str, *, expect: dict | None = None) -> A2lReport:
    """Write the A2L only once pya2ldb accepts it (:func:`validate_a2l`, with ``expect``): it is
    written beside ``path`` and checked there, then renamed into place (a reader never sees half a
    file, a build never a rejected one). A rejected file is kept as ``<stem>.rejected.a2l`` for
    reading, and A2lError raised; ``path`` is then left as it was. Returns the report."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.a2l")  # pya2ldb wants the .a2l suffix
    tmp.write_text(text, encoding="ascii")
    from .a2l_check import validate_a2l

    try:
        report = validate_a2l(tmp, expect=expect)
    except A2lError as exc:
        rejected = path.with_name(f"{path.stem}.rejected.a2l")
        os.replace(tmp, rejected)
        raise A2lError(f"{str(exc).replace(str(tmp), str(path))} (the rejected file: {rejected})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return replace(report, path=path)


def __getattr__(name: str):
    """The re-import's names (``codegen/a2l_check.py``), reachable from here as before the split."""
    if name in ("A2lReport", "validate_a2l", "_captured", "_import_pya2l"):
        from . import a2l_check

        return getattr(a2l_check, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
