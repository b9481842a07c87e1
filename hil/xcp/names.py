"""Calibration values and measurements by name: address, type, conversion, range.

The names, layouts, conversions and ranges are those of the render context's calibration page
(``codegen/calpage.py``, the A2L's source); the addresses are the ELF's symbols plus the object's
offset, as in the A2L. ``raw = round(physical x 2^frac)``.

The limits an engineer is shown (``dieselgov xcp --list``), the ones :meth:`Entry.pack` applies and
the A2L's LOWER_LIMIT / UPPER_LIMIT are one pair of doubles: the raw write range over 2^frac,
rounded inward where a double cannot hold it exactly (:func:`physical_limits`, the A2L's own
rounding), printed as the shortest text that reads back as the same double (:func:`limit_text`,
the A2L's). Both ends are inclusive: the value printed as the largest is accepted, anything above
it refused, as the slave accepts exactly the raw range.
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
    """One calibration object or measurement of the firmware: where it is and how to read it.

    Attributes
    ----------
    name : str
        Its A2L name (e.g. ``cal.pid_kp``, ``meas.x``).
    address : int
        Its address in the build.
    ctype : str
        Its C type (a key of :data:`FORMATS`).
    size, count : int
        Bytes per element, elements.
    frac : int
        Fraction bits of its Q format (physical = raw / 2^frac).
    unit : str
        Its physical unit ("" for none).
    raw_min, raw_max : int
        The raw range (a writable object's: its write range).
    writable : bool
        Whether XCP may write it.
    comment : str
        What it is.
    """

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
        """The :mod:`struct` format of its bytes.

        Parameters
        ----------
        little : bool
            The slave's byte order is little-endian.

        Returns
        -------
        str
            E.g. ``"<1i"``.
        """
        return ("<" if little else ">") + str(self.count) + FORMATS[self.ctype]

    @property
    def lower(self) -> float:
        """The smallest physical value (the A2L's LOWER_LIMIT)."""
        return physical_limits(self.raw_min, self.raw_max, self.frac)[0]

    @property
    def upper(self) -> float:
        """The largest physical value (the A2L's UPPER_LIMIT)."""
        return physical_limits(self.raw_min, self.raw_max, self.frac)[1]

    def range_text(self) -> str:
        """Its physical range as the A2L writes it, both ends inclusive.

        Returns
        -------
        str
            ``[lower, upper] unit``.
        """
        return f"[{limit_text(self.lower)}, {limit_text(self.upper)}]" + (f" {self.unit}" if self.unit else "")

    def _finite(self, values) -> list[float]:
        out = []
        for v in values:
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"{self.name} = {v!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{self.name} = {v!r} is not a finite number: give one in {self.range_text()}")
            out.append(x)
        return out

    def to_raw(self, values) -> list[int]:
        """Physical values as raw integers, ``round(v x 2^frac)``.

        Parameters
        ----------
        values : iterable of float
            Physical values.

        Returns
        -------
        list of int
            The raw values (not range-checked: :meth:`pack` checks).

        Raises
        ------
        ValueError
            A value is not a finite number.
        """
        return [int(round(x * 2.0**self.frac)) for x in self._finite(values)]

    def to_physical(self, raws) -> list[float]:
        """Raw integers as physical values, raw / 2^frac.

        Parameters
        ----------
        raws : iterable of int
            Raw values.

        Returns
        -------
        list of float
            The physical values.
        """
        return [r / 2.0**self.frac for r in raws]

    def pack(self, values, *, little: bool) -> bytes:
        """Physical values as the bytes the slave stores.

        Parameters
        ----------
        values : iterable of float
            One physical value per element.
        little : bool
            The slave's byte order is little-endian.

        Returns
        -------
        bytes
            The raw values packed.

        Raises
        ------
        ValueError
            A value outside [lower, upper] (inclusive, as :meth:`range_text` shows it), a
            non-finite one, or a wrong count.
        """
        values = list(values)
        xs = self._finite(values)
        if len(xs) != self.count:
            raise ValueError(f"{self.name} holds {self.count} value{'s' if self.count != 1 else ''}, {len(xs)} given"
                             + (" (V,V,.. for an array)" if self.count > 1 else ""))
        lo, hi = self.lower, self.upper
        for v, x in zip(values, xs):
            if not lo <= x <= hi:
                unit = f" {self.unit}" if self.unit else ""
                raise ValueError(f"{self.name} = {v}{unit} is outside its range {self.range_text()}")
        raws = self.to_raw(xs)
        for v, r in zip(values, raws):  # [lower, upper] lies inside the raw range: a guard, not a second rule
            if not self.raw_min <= r <= self.raw_max:
                raise ValueError(f"{self.name} = {v} rounds to raw {r}, outside [{self.raw_min}, {self.raw_max}]")
        return struct.pack(self.code(little), *raws)

    def unpack(self, data: bytes, *, little: bool) -> list[float]:
        """The slave's bytes as physical values.

        Parameters
        ----------
        data : bytes
            ``size * count`` bytes read from the slave.
        little : bool
            The slave's byte order is little-endian.

        Returns
        -------
        list of float
            One physical value per element.
        """
        return self.to_physical(struct.unpack(self.code(little), data))


def physical_limits(raw_min: int, raw_max: int, frac: int) -> tuple[float, float]:
    """The physical ends of a raw range: the A2L's LOWER_LIMIT and UPPER_LIMIT.

    Parameters
    ----------
    raw_min, raw_max : int
        The raw range.
    frac : int
        Fraction bits of the Q format.

    Returns
    -------
    tuple of (float, float)
        The ends as doubles inside the range (rounded inward when inexact).
    """
    from codegen.a2l import _frac_float

    return _frac_float(int(raw_min), int(frac), +1), _frac_float(int(raw_max), int(frac), -1)


def limit_text(x: float) -> str:
    """A limit as the A2L writes it.

    Parameters
    ----------
    x : float
        The limit.

    Returns
    -------
    str
        The shortest text that reads back as the same double.
    """
    from codegen.a2l import _num

    return _num(float(x))


def elf_symbols(elf: Path, names) -> dict[str, tuple[int, int]]:
    """The addresses and sizes of data symbols, from an ELF's symbol table.

    Parameters
    ----------
    elf : Path
        The ELF file (or the host build's shared object).
    names : iterable of str
        The symbols wanted.

    Returns
    -------
    dict of str to tuple of (int, int)
        Symbol -> (value, size).

    Raises
    ------
    ValueError
        A symbol is not in the file (the message says to rebuild).
    """
    from codegen.elf import read_elf

    want = set(names)
    img = read_elf(elf)
    symbols = {**img.dynamic, **img.symbols}  # STT_OBJECT of .dynsym and .symtab
    out = {n: (s.value, s.size) for n, s in symbols.items() if n in want}
    missing = sorted(want - set(out))
    if missing:
        raise ValueError(f"{elf}: no symbol {', '.join(missing)}: rebuild it (make build)")
    return out


class CalMap:
    """Every calibration object (working page) and measurement of the firmware built as ``elf``.

    Parameters
    ----------
    context : dict
        The generated render context (``dg_context.json``): its ``calibration`` objects,
        measurements and symbols.
    elf : Path
        The build whose symbols give the addresses.

    Raises
    ------
    ValueError
        A symbol is missing, or its size is not the context's (a stale build).
    """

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
        """The names of a build, from its render context file and its symbols.

        Parameters
        ----------
        context_path : Path
            The generated ``dg_context.json``.
        elf : Path
            The build.

        Returns
        -------
        CalMap
            Its calibration objects and measurements.
        """
        return cls(json.loads(Path(context_path).read_text()), elf)

    @classmethod
    def of_a2l(cls, path: Path) -> "CalMap":
        """The names as an A2L gives them (pya2ldb).

        CHARACTERISTICs with their addresses, datatypes, RAT_FUNC conversions and limits (a
        writable one's limits are its write range), and the MEASUREMENTs (the status word's bit
        views left out).

        Parameters
        ----------
        path : Path
            The A2L file.

        Returns
        -------
        CalMap
            Its calibration objects and measurements.

        Raises
        ------
        ValueError
            pya2ldb does not read the A2L cleanly.
        """
        from codegen.a2l import A2lError
        from codegen.a2l_check import _captured, _import_pya2l, fd_captured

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
        if Path(path).suffix.lower() != ".a2l":  # pya2ldb would read NAME.a2l instead of a NAME without one
            raise A2lError(f"{path}: an A2L file's name ends in .a2l")
        head = Path(path).read_bytes()[:1 << 20]
        if b"\0" in head or b"/begin PROJECT" not in head:  # before pya2ldb, which logs to stderr on such a file
            raise A2lError(f"{path}: not an A2L file (no /begin PROJECT in its text); `dieselgov a2l` writes one")
        with _captured() as problems, fd_captured(2) as said:
            try:
                session = pya2l.import_a2l(str(path), in_memory=True, encoding="latin-1", loglevel="WARN",
                                           progress_bar=False)
            except Exception as exc:  # pya2ldb's parser raises RuntimeError and others on a file it cannot read
                why = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
                raise A2lError(f"{path}: not an A2L file pya2ldb reads ({why}); `dieselgov a2l` writes one") from None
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
            except (KeyError, AttributeError, TypeError, ValueError) as exc:
                raise A2lError(f"{path}: does not describe this firmware's calibration ({type(exc).__name__}: {exc}); "
                               "`dieselgov a2l` writes the A2L of the build") from None
            finally:
                session.close()
        problems = problems + [ln.strip() for ln in said if ln.strip()]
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
