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
from dataclasses import replace
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

from jinja2 import Environment, FileSystemLoader, StrictUndefined

from . import elf
from .a2l_xcp import CONTROL_STEP_EVENT, EVENTS, XCP_FRAMES, XCP_SLAVE, xcp_can, xcp_if_data  # noqa: F401
from .a2l_elf import _check_reference_page, _check_symbols, _context_value, _decode  # noqa: F401
from .elf import REMAKE, ElfImage, ElfSymbol  # noqa: F401  (their names here before the one reader)
from .generate import DBC_PATH, TEMPLATES, context_json

if TYPE_CHECKING:
    from .a2l_check import A2lReport

__all__ = ["A2lError", "ElfImage", "a2l_context", "read_elf", "render_a2l", "render_a2l_context", "write_a2l"]

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE_INCLUDE = ROOT / "firmware" / "include"
TEMPLATE = "dg_ecu.a2l.j2"
ASAP2_VERSION = (1, 71)
NAME = "dieselgov"

# ASAP2 datatype -> (size, signed, struct format)
DATATYPES = {"UBYTE": (1, False, "B"), "SBYTE": (1, True, "b"), "UWORD": (2, False, "H"), "SWORD": (2, True, "h"),
             "ULONG": (4, False, "I"), "SLONG": (4, True, "i"), "A_UINT64": (8, False, "Q"), "A_INT64": (8, True, "q")}
# one alignment for the types both targets' ABIs align naturally (x86-64 System V, 32-bit PowerPC
# EABI: int64 on 8 bytes in both); the layouts of codegen/calpage.py assume it
ALIGNMENTS = (("ALIGNMENT_BYTE", 1), ("ALIGNMENT_WORD", 2), ("ALIGNMENT_LONG", 4), ("ALIGNMENT_INT64", 8),
              ("ALIGNMENT_FLOAT16_IEEE", 2), ("ALIGNMENT_FLOAT32_IEEE", 4), ("ALIGNMENT_FLOAT64_IEEE", 8))
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_.\[\]]*")


class A2lError(ValueError):
    """The A2L cannot be made, or pya2ldb refused it.

    A stale or foreign ELF, a missing symbol: the message names the file, the object and the command
    that fixes it.
    """


# ------------------------------------------------------------------------------------- ELF --
def read_elf(path: Path) -> ElfImage:
    """The symbols, byte order and section data of an ELF file (:func:`codegen.elf.read_elf`), with a
    symbol table to describe.

    Parameters
    ----------
    path : Path
        The build: the host's cffi module or the PowerPC ELF.

    Returns
    -------
    ElfImage

    Raises
    ------
    A2lError
        A missing, unreadable or stripped (no ``.symtab``) file.
    """
    try:
        image = elf.read_elf(path)
    except elf.ElfError as exc:
        raise A2lError(str(exc)) from None
    if not image.has_symtab:
        raise A2lError(f"{image.path} has no symbol table (.symtab): a stripped build cannot be described")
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
    can = xcp_can(Path(dbc_path))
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
        "segments": segments, "xcp": xcp_if_data(own, can),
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


def render_a2l(ctx: dict, elf_path: Path, *, dbc_path: Path = DBC_PATH, byte_order: str | None = None) -> str:
    """The A2L text for one build; the caller writes it.

    Parameters
    ----------
    ctx : dict
        The render context.
    elf_path : Path
        The build's ELF.
    dbc_path : Path, keyword-only
        The DBC with the XCP frames.
    byte_order : str or None, keyword-only
        As :func:`a2l_context`.

    Returns
    -------
    str

    Raises
    ------
    A2lError
        As :func:`a2l_context`.
    """
    return render_a2l_context(a2l_context(ctx, elf_path, dbc_path=dbc_path, byte_order=byte_order))


def render_a2l_context(a2l: dict) -> str:
    """The A2L text of an :func:`a2l_context` (the template only lays it out)."""
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), undefined=StrictUndefined, keep_trailing_newline=True,
                      trim_blocks=True, lstrip_blocks=True, autoescape=False)
    return env.get_template(TEMPLATE).render(**a2l)


def write_a2l(path: Path, text: str, *, expect: dict | None = None) -> A2lReport:
    """Write the A2L only once pya2ldb accepts it (:func:`validate_a2l`, with ``expect``).

    It is written beside ``path`` and checked there, then renamed into place (a reader never sees half
    a file, a build never a rejected one). A rejected file is kept as ``<stem>.rejected.a2l`` for
    reading; ``path`` is then left as it was.

    Parameters
    ----------
    path : Path
        Where the A2L goes.
    text : str
        The A2L (:func:`render_a2l_context`).
    expect : dict or None, keyword-only
        What the re-import must read back (``a2l_context(...)["expect"]``).

    Returns
    -------
    A2lReport
        What pya2ldb read back.

    Raises
    ------
    A2lError
        pya2ldb refused it (the message names the rejected file).
    """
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
