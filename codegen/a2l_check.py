"""The A2L's re-import by pya2ldb (split from ``codegen/a2l.py``, which renders and writes it).

:func:`validate_a2l` imports the file with pya2ldb, fails on any warning or error it reports (its C++
parser logs to stdout, its Python parts through ``logging``), and reads every object back against
what was rendered.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import re
import sys
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from .a2l import DATATYPES, A2lError, _type_range


@dataclass(frozen=True)
class A2lReport:
    """What pya2ldb read back from an A2L (all checked)."""

    path: Path
    characteristics: int
    axis_pts: int
    measurements: int
    compu_methods: int
    record_layouts: int
    segments: int
    byte_order: str
    can_ids: tuple[int, int]  # CAN_ID_MASTER, CAN_ID_SLAVE of the XCP IF_DATA
    compared: int  # objects checked against the expectation (0 without one)


_SPDLOG = re.compile(r"^\[[^\]]*\] \[(?P<logger>[^\]]*)\] \[(?P<level>\w+)\] (?P<msg>.*)$")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[str] = []

    def emit(self, record):
        if record.name.split(".")[0] != "pya2l":
            return  # the validator's diagnostics are read from its result
        self.records.append(f"{record.name}: {record.levelname.lower()}: {record.getMessage()}")


@contextlib.contextmanager
def fd_captured(fd: int):
    """What the process writes to the file descriptor ``fd`` while the block runs (C code's output
    too), kept off the terminal: yields the list its lines are put in when the block ends."""
    lines: list[str] = []
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile(mode="w+b") as buf:
        saved = os.dup(fd)
        os.dup2(buf.fileno(), fd)
        try:
            yield lines
        finally:
            with contextlib.suppress(Exception):
                ctypes.CDLL(None).fflush(None)  # the C library's buffers (spdlog writes through them)
            os.dup2(saved, fd)
            os.close(saved)
            buf.seek(0)
            lines.extend(buf.read().decode("utf-8", "replace").splitlines())


@contextlib.contextmanager
def _captured():
    """pya2ldb's diagnostics: its C++ parser logs through spdlog to the process's stdout, its Python
    parts through the ``logging`` module (``pya2l.*``). Both are collected (WARNING and above) and
    kept off the terminal while the block runs. Yields the list they are appended to."""
    found: list[str] = []
    handler = _Collect()
    root = logging.getLogger()
    saved = {}
    for name, lg in list(logging.Logger.manager.loggerDict.items()):
        if name.startswith("pya2l") and isinstance(lg, logging.Logger):
            saved[name] = lg.handlers[:]  # pya2ldb gives its loggers a console handler of their own
            lg.handlers.clear()
    root.addHandler(handler)
    printed: list[str] = []
    try:
        with fd_captured(1) as printed:
            yield found
    finally:
        root.removeHandler(handler)
        for name, handlers in saved.items():
            logging.getLogger(name).handlers[:] = handlers
        for line in printed:
            line = _ANSI.sub("", line).strip()
            m = _SPDLOG.match(line)
            if m is None:
                if line:
                    found.append(f"pya2ldb printed: {line}")
            elif m["level"] not in ("trace", "debug", "info"):
                found.append(f"{m['logger']}: {m['level']}: {m['msg']}")
        found.extend(handler.records)


def _import_pya2l():
    hook = sys.excepthook
    import pya2l  # noqa: F401  (its import installs rich's traceback hook: the process's is kept)

    sys.excepthook = hook
    return pya2l


def validate_a2l(path: Path, *, expect: dict | None = None) -> A2lReport:
    """Import the A2L with pya2ldb (an in-memory database: nothing is written beside the file) and
    read it back.

    Fails on any warning or error pya2ldb reports while importing (its parser logs them and goes on,
    skipping the rest of the file after an invalid token; it raises only on I/O errors), on a
    diagnostic of its validator (``pya2l.api.validate``; but a missing EPK, which ASAP2 makes
    optional and this firmware does not carry), on an IF_DATA XCP its A2ML cannot parse, and, with
    ``expect`` (``a2l_context(...)["expect"]``), on any CHARACTERISTIC, AXIS_PTS, MEASUREMENT or
    MEMORY_SEGMENT whose name, address, datatype, limits or conversion differ from it. Each
    conversion is checked on a value: physical to raw through the imported RAT_FUNC equals
    round(physical x 2^frac) for the limits, and the reference page's raw value reads as raw / 2^frac.

    Returns an :class:`A2lReport`; raises A2lError listing every problem, pya2ldb's own messages first.
    """
    path = Path(path)
    if not path.is_file():
        raise A2lError(f"{path} does not exist: run `dieselgov a2l`")
    pya2l = _import_pya2l()
    from pya2l import model
    from pya2l.api import inspect
    from pya2l.api.validate import Diagnostics, Validator

    with _captured() as problems:
        session = pya2l.import_a2l(str(path), in_memory=True, encoding="latin-1", loglevel="WARN", progress_bar=False)
    if problems:  # what was read after the first error is not the file: no read-back
        session.close()
        raise A2lError(f"{path}: pya2ldb: " + "; ".join(dict.fromkeys(problems)))
    with _captured() as problems:
        try:
            for d in Validator(session)():
                if d.diag_code != Diagnostics.MISSING_EPK:
                    problems.append(f"pya2l validator: {d.type.name.lower()}: {d.text}")
            chars = session.query(model.Characteristic).all()
            axes = session.query(model.AxisPts).all()
            meas = session.query(model.Measurement).all()
            segs = session.query(model.MemorySegment).all()
            common = session.query(model.ModCommon).first()
            byte_order = common.byte_order.byteOrder if common is not None and common.byte_order else ""
            module = session.query(model.Module).first()
            can_ids = _if_data_can_ids(session.parse_ifdata(module.if_data or []) if module is not None else [])
            if None in can_ids:
                problems.append("IF_DATA XCP: no XCP_ON_CAN with CAN_ID_MASTER and CAN_ID_SLAVE that pya2ldb's A2ML "
                                "parser reads")
            compared = 0
            if expect is not None:
                compared = _compare(session, inspect, expect, chars, axes, meas, segs, byte_order, can_ids, problems)
            report = A2lReport(path, len(chars), len(axes), len(meas), session.query(model.CompuMethod).count(),
                               session.query(model.RecordLayout).count(), len(segs), byte_order, can_ids, compared)
        finally:
            session.close()
    if problems:
        raise A2lError(f"{path}: pya2ldb: " + "; ".join(dict.fromkeys(problems)))
    return report


def _if_data_can_ids(parsed: list) -> tuple[int | None, int | None]:
    """CAN_ID_MASTER and CAN_ID_SLAVE from the module's parsed IF_DATA (pya2ldb's nested dicts)."""
    found: dict[str, int] = {}

    def walk(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k in ("CAN_ID_MASTER", "CAN_ID_SLAVE") and k not in found:
                    found[k] = _first_int(v)
                walk(v)
        elif isinstance(node, (list, tuple)):
            for v in node:
                walk(v)

    walk(parsed)
    return found.get("CAN_ID_MASTER"), found.get("CAN_ID_SLAVE")


def _first_int(v):
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, dict):
        for x in v.values():
            r = _first_int(x)
            if r is not None:
                return r
    if isinstance(v, (list, tuple)):
        for x in v:
            r = _first_int(x)
            if r is not None:
                return r
    return None


def _compare(session, inspect, expect, chars, axes, meas, segs, byte_order, can_ids, problems) -> int:
    """Every object read back against what was rendered; problems appended. Returns the count compared."""
    if byte_order != expect["byte_order"]:
        problems.append(f"BYTE_ORDER {byte_order!r}, expected {expect['byte_order']}")
    if can_ids != (expect["can"]["master_id"], expect["can"]["slave_id"]):
        problems.append(f"XCP_ON_CAN CAN IDs {can_ids}, expected the DBC's "
                        f"({expect['can']['master_id']:#x}, {expect['can']['slave_id']:#x})")
    got_segs = {s.name: (s.address, s.size, s.prgType, s.memoryType) for s in segs}
    n = 0
    for s in expect["segments"]:
        want = (s["address_int"], s["size_int"], s["prg_type"], s["memory_type"])
        if got_segs.get(s["name"]) != want:
            problems.append(f"MEMORY_SEGMENT {s['name']}: {got_segs.get(s['name'])}, expected {want}")
        n += 1
    n += _compare_characteristics(session, inspect, expect, chars, problems)
    n += _compare_axis(session, inspect, expect["axis"], axes, problems)
    return n + _compare_measurements(session, inspect, expect, meas, problems)


def _within_segment(expect, name, address, size, kinds, problems) -> None:
    """Problem unless ``address`` + ``size`` lies inside a rendered MEMORY_SEGMENT of ``kinds``."""
    if not any(s["prg_type"] in kinds and s["address_int"] <= address and address + size <= s["address_int"]
               + s["size_int"] for s in expect["segments"]):
        problems.append(f"{name}: 0x{address:X} + {size} lies in no {'/'.join(kinds)} MEMORY_SEGMENT")


def _compare_characteristics(session, inspect, expect, chars, problems) -> int:
    """The CHARACTERISTICs read back: address, type, shape, limits and conversion."""
    n = 0
    by_name = {c.name: c for c in chars}
    if set(by_name) != {c["name"] for c in expect["characteristics"]}:
        problems.append(f"CHARACTERISTICs {sorted(set(by_name) ^ {c['name'] for c in expect['characteristics']})} "
                        "differ from the rendered ones")
    for want in expect["characteristics"]:
        c = by_name.get(want["name"])
        if c is None:
            continue
        ch = inspect.Characteristic(session, want["name"])
        where = f"CHARACTERISTIC {want['name']}"
        size = DATATYPES[want["datatype"]][0] * want["count"]
        _within_segment(expect, where, ch.address, size, ("DATA",), problems)
        got = (ch.address, ch.deposit.fnc_asam_dtype, ch.type, ch.readOnly, ch.physUnit)
        exp = (want["address"], want["datatype"], "VAL_BLK" if want["count"] > 1 else "VALUE", want["read_only"],
               want["unit"] or None)
        if got != exp:
            problems.append(f"{where}: (address, datatype, type, read-only, unit) {got}, expected {exp}")
        if want["count"] > 1 and tuple(ch.fnc_np_shape) != (want["count"],):
            problems.append(f"{where}: shape {ch.fnc_np_shape}, expected ({want['count']},)")
        if (ch.lowerLimit, ch.upperLimit) != (want["lower"], want["upper"]):
            problems.append(f"{where}: limits [{ch.lowerLimit}, {ch.upperLimit}], expected [{want['lower']}, "
                            f"{want['upper']}]")
        _check_conversion(where, ch.compuMethod, want["frac"], want["value"], (ch.lowerLimit, ch.upperLimit),
                          (want["raw_min"], want["raw_max"]), problems)
        n += 1
    return n


def _compare_axis(session, inspect, ax_want, axes, problems) -> int:
    """The one AXIS_PTS (the reference speeds) read back."""
    if [a.name for a in axes] != [ax_want["name"]]:
        problems.append(f"AXIS_PTS {[a.name for a in axes]}, expected [{ax_want['name']}]")
        return 0
    a = inspect.AxisPts(session, ax_want["name"])
    if (a.address, a.maxAxisPoints, a.fnc_asam_dtype) != (ax_want["address"], ax_want["count"], "SLONG"):
        got = (a.address, a.maxAxisPoints, a.fnc_asam_dtype)
        problems.append(f"AXIS_PTS {a.name}: (address, points, datatype) {got}")
    _check_conversion(f"AXIS_PTS {a.name}", a.compuMethod, ax_want["frac"], ax_want["values"][0], None, None,
                      problems)
    return 1


def _compare_measurements(session, inspect, expect, meas, problems) -> int:
    """The MEASUREMENTs read back: address, type, bit mask, limits, DAQ event, value table or conversion."""
    n = 0
    by_name = {m.name: m for m in meas}
    if set(by_name) != {m["name"] for m in expect["measurements"]}:
        problems.append(f"MEASUREMENTs {sorted(set(by_name) ^ {m['name'] for m in expect['measurements']})} differ "
                        "from the rendered ones")
    for want in expect["measurements"]:
        if want["name"] not in by_name:
            continue
        m = inspect.Measurement(session, want["name"])
        where = f"MEASUREMENT {want['name']}"
        _within_segment(expect, where, m.ecuAddress or 0, DATATYPES[want["datatype"]][0], ("VARIABLES",), problems)
        # (inspect.Measurement.readWrite is True for every measurement: pya2ldb stores a missing
        # READ_WRITE as False, not None, and the wrapper tests for None; the model is read instead)
        got = (m.ecuAddress, m.datatype, m.bitMask, bool(m.measurement.read_write), m.lowerLimit, m.upperLimit)
        exp = (want["address"], want["datatype"], want["bit_mask"], False, want["lower"], want["upper"])
        if got != exp:
            problems.append(f"{where}: (address, datatype, bit mask, read-write, limits) {got}, expected {exp}")
        # its DAQ event list parses through the A2ML (pya2ldb 1.0.355 drops the first EVENT of a
        # FIXED_EVENT_LIST, so the channel number itself is not compared)
        daq = [x.get("DAQ_EVENT") for d in m.if_data.if_data_parsed for x in d.get("XCP", [])]
        if not any(isinstance(x, dict) and "FIXED_EVENT_LIST" in x for x in daq):
            problems.append(f"{where}: IF_DATA XCP DAQ_EVENT FIXED_EVENT_LIST not read ({m.if_data.if_data_parsed})")
        cm = m.compuMethod
        if want["table"] is not None:
            words = {int(v): w for v, w in zip(cm.tab_verb.in_values, cm.tab_verb.text_values)} \
                if cm.conversionType == "TAB_VERB" and cm.tab_verb is not None else {}
            if words != want["table"]:
                problems.append(f"{where}: value table {words}, expected {want['table']}")
        elif want["bit_mask"] is None:
            _check_conversion(where, cm, want["frac"], None, (m.lowerLimit, m.upperLimit),
                              _type_range(want["datatype"]), problems)
        n += 1
    return n


def _check_conversion(where, cm, frac, raw_value, limits, raw_range, problems) -> None:
    """The imported conversion is raw = physical x 2^frac: on the limits (inside the raw range) and on
    a value (raw -> physical -> raw)."""
    scale = 1 << frac
    want_type = "RAT_FUNC" if frac else "IDENTICAL"
    if getattr(cm, "conversionType", None) != want_type:
        problems.append(f"{where}: conversion {getattr(cm, 'conversionType', cm)!r}, expected {want_type}")
        return
    if frac:
        c = cm.coeffs
        if (c.a, c.b, c.c, c.d, c.e, c.f) != (0, scale, 0, 0, 0, 1):
            problems.append(f"{where}: COEFFS {(c.a, c.b, c.c, c.d, c.e, c.f)}, expected (0, {scale}, 0, 0, 0, 1)")
            return
    if limits is not None and raw_range is not None:
        for phys, (lo, hi) in ((limits[0], raw_range), (limits[1], raw_range)):
            raw = float(cm.physical_to_int(phys))
            if round(raw) != round(Fraction(phys) * scale) or not lo <= round(raw) <= hi:
                problems.append(f"{where}: limit {phys} converts to raw {raw}, outside [{lo}, {hi}] or not "
                                f"round({phys} x 2^{frac})")
    if raw_value is not None:
        phys = float(cm.int_to_physical(raw_value))
        back = float(cm.physical_to_int(phys))
        # exact below 2^53; an int64 sum beyond it within the double's resolution
        tol = max(Fraction(0), Fraction(abs(raw_value), 2**52))
        if abs(Fraction(phys) * scale - raw_value) > tol or abs(round(back) - raw_value) > tol:
            problems.append(f"{where}: raw {raw_value} reads as {phys} (expected {raw_value / scale}) and back as "
                            f"{back}")
