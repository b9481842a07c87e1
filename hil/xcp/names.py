"""Calibration values and measurements by name: address, type, conversion, range.

The names, layouts, conversions and ranges are those of the render context's calibration page
(``codegen/calpage.py``, the A2L's source); the addresses are the ELF's symbols plus the object's
offset, as in the A2L. ``raw = round(physical x 2^frac)``.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMATS = {"int32_t": "i", "uint32_t": "I", "int64_t": "q", "uint8_t": "B"}  # struct codes
FORMAT_SIZES = {"int32_t": 4, "uint32_t": 4, "int64_t": 8, "uint8_t": 1}


@dataclass(frozen=True)
class Entry:
    name: str
    address: int
    ctype: str
    size: int
    count: int
    frac: int
    unit: str
    raw_min: int
    raw_max: int
    writable: bool
    comment: str

    def code(self, little: bool) -> str:
        return ("<" if little else ">") + str(self.count) + FORMATS[self.ctype]

    def to_raw(self, values) -> list[int]:
        return [int(round(float(v) * 2.0**self.frac)) for v in values]

    def to_physical(self, raws) -> list[float]:
        return [r / 2.0**self.frac for r in raws]

    def pack(self, values, *, little: bool) -> bytes:
        """Physical values to the bytes the slave stores; refuses a value outside the write range."""
        raws = self.to_raw(values)
        if len(raws) != self.count:
            raise ValueError(f"{self.name} holds {self.count} values, {len(raws)} given")
        for v, r in zip(values, raws):
            if not self.raw_min <= r <= self.raw_max:
                raise ValueError(f"{self.name} = {v} {self.unit} is outside its range "
                                 f"[{self.raw_min / 2**self.frac:.6g}, {self.raw_max / 2**self.frac:.6g}] {self.unit}")
        return struct.pack(self.code(little), *raws)

    def unpack(self, data: bytes, *, little: bool) -> list[float]:
        return self.to_physical(struct.unpack(self.code(little), data))


def elf_symbols(elf: Path, names) -> dict[str, tuple[int, int]]:
    """{symbol: (value, size)} from the ELF's symbol table; refuses a missing one."""
    from elftools.elf.elffile import ELFFile

    want = set(names)
    out: dict[str, tuple[int, int]] = {}
    with open(elf, "rb") as f:
        for sec in ELFFile(f).iter_sections():
            if sec.header.sh_type not in ("SHT_SYMTAB", "SHT_DYNSYM"):
                continue
            for s in sec.iter_symbols():
                if s.name in want and s["st_info"]["type"] == "STT_OBJECT":
                    out[s.name] = (int(s["st_value"]), int(s["st_size"]))
    missing = sorted(want - set(out))
    if missing:
        raise ValueError(f"{elf}: no symbol {', '.join(missing)}: rebuild it (make build)")
    return out


class CalMap:
    """Every calibration object (working page) and measurement of the firmware built as ``elf``."""

    def __init__(self, context: dict, elf: Path):
        cal = context["calibration"]
        syms = elf_symbols(elf, [s["symbol"] for s in cal["symbols"]] + ["dg_meas"])
        for s in cal["symbols"]:
            if syms[s["symbol"]][1] != s["size"]:
                raise ValueError(f"{elf}: {s['symbol']} is {syms[s['symbol']][1]} bytes, the generated context says "
                                 f"{s['size']}: the build is stale (make generate build)")
        self.entries: dict[str, Entry] = {}
        for o in cal["objects"]:
            self.entries[o["name"]] = Entry(o["name"], syms[o["symbol"]][0] + o["offset"], o["ctype"], o["size"],
                                            o["count"], o["frac"], o["unit"], o["raw_min"], o["raw_max"],
                                            o["writable"], o["comment"])
        for m in cal["measurements"]:
            size = m["size"]
            lo, hi = (-(2**(8 * size - 1)), 2**(8 * size - 1) - 1) if m["signed"] else (0, 2**(8 * size) - 1)
            self.entries[m["name"]] = Entry(m["name"], syms["dg_meas"][0] + m["offset"], m["ctype"], size, 1,
                                            m["frac"], m["unit"], lo, hi, False, m["comment"])

    @classmethod
    def of_build(cls, context_path: Path, elf: Path) -> "CalMap":
        return cls(json.loads(Path(context_path).read_text()), elf)

    @classmethod
    def of_a2l(cls, path: Path) -> "CalMap":
        """The names as the A2L gives them (pya2ldb): CHARACTERISTICs with their addresses, datatypes,
        RAT_FUNC conversions and limits (a writable one's limits are its write range), and the
        MEASUREMENTs (the status word's bit views left out). Raises ValueError on an A2L pya2ldb
        does not read cleanly."""
        from codegen.a2l import A2lError
        from codegen.a2l_check import _captured, _import_pya2l

        ctypes = {"SLONG": "int32_t", "ULONG": "uint32_t", "UBYTE": "uint8_t", "A_INT64": "int64_t"}
        pya2l = _import_pya2l()
        from pya2l import model
        from pya2l.api import inspect

        def frac_of(cm) -> int:
            if getattr(cm, "conversionType", None) != "RAT_FUNC":
                return 0
            return int(round(math.log2(cm.coeffs.b)))

        self = cls.__new__(cls)
        self.entries = {}
        with _captured() as problems:
            session = pya2l.import_a2l(str(path), in_memory=True, encoding="latin-1", loglevel="WARN",
                                       progress_bar=False)
            try:
                for c in session.query(model.Characteristic).all():
                    ch = inspect.Characteristic(session, c.name)
                    f = frac_of(ch.compuMethod)
                    ctype = ctypes[ch.deposit.fnc_asam_dtype]
                    count = int(np.prod(ch.fnc_np_shape)) if ch.type == "VAL_BLK" else 1
                    self.entries[c.name] = Entry(c.name, int(ch.address), ctype, FORMAT_SIZES[ctype], count, f,
                                                 ch.physUnit or "", int(round(ch.lowerLimit * 2**f)),
                                                 int(round(ch.upperLimit * 2**f)), not ch.readOnly,
                                                 ch.longIdentifier or "")
                for m in session.query(model.Measurement).all():
                    mm = inspect.Measurement(session, m.name)
                    if mm.bitMask is not None:
                        continue
                    f = frac_of(mm.compuMethod)
                    ctype = ctypes[mm.datatype]
                    self.entries[m.name] = Entry(m.name, int(mm.ecuAddress), ctype, FORMAT_SIZES[ctype], 1, f,
                                                 mm.physUnit or "", int(round(mm.lowerLimit * 2**f)),
                                                 int(round(mm.upperLimit * 2**f)), False, mm.longIdentifier or "")
            finally:
                session.close()
        if problems:
            raise A2lError(f"{path}: pya2ldb: " + "; ".join(dict.fromkeys(problems)))
        return self

    def __getitem__(self, name: str) -> Entry:
        try:
            return self.entries[name]
        except KeyError:
            close = [n for n in self.entries if name.split(".")[-1] in n][:8]
            raise KeyError(f"no calibration value or measurement {name!r}"
                           + (f" (did you mean {', '.join(close)}?)" if close else
                              " (`dieselgov xcp --list` lists them)")) from None

    def __iter__(self):
        return iter(self.entries.values())
