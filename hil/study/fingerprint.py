"""Fingerprints of closed-loop records: a digest to show that a change to the loop or the plant
leaves every number where it was on this machine (a speed-up must be bit-identical: same seed,
same record), and a reference that holds on any machine (the test suite's pinned records).

Two parts, because a record is a function of the seed but not of the seed alone: numpy's
floating-point reductions (and the BLAS and libm under them) take the SIMD path the CPU offers,
and the last bits of a sum follow that path (AVX-512, AVX2, baseline: ``NPY_DISABLE_CPU_FEATURES``
switches paths off). So

* what is integer is pinned **exactly**: the row count, every flag and integer column, which
  values are NaN, the counters and the verdict, and, where the firmware governs (``direct``,
  ``sil``), the firmware's outputs (:data:`FIRMWARE_COLUMNS`): the firmware is integer C, and its
  inputs, float from the plant, reach it quantised (timer ticks, whole pascals), so a last-bit
  difference upstream does not reach them;
* every other float column (the plant's, and a float controller's outputs) is pinned by
  **values** within a stated tolerance (:data:`RTOL`): its min, max and mean and
  :data:`SAMPLES` rows spread over the run, each within ``RTOL`` times the column's magnitude.

A record's **digest** (SHA-256 over every column's name, dtype and bytes, its counters and its
verdict) is bit-for-bit: it proves a speed-up on the machine it was made on and is only reported
elsewhere. A float controller's ``compute_s`` (its step's wall time) is in neither, being the one
column that is not a function of the seed. The crank-angle trace of an open-loop engine run
(:meth:`plant.engine.CylinderEngine.trace`) is fingerprinted the same way.

``python -m hil.study.fingerprint [--write FILE | --check FILE [--bitwise]] [--short] [--design FILE]``
prints one line per case, writes the reference to a JSON file, or checks a run against one (exit
1 on a difference, 2 on a file it cannot use). The suite's reference is remade, after a change
that is meant to move the records (e.g. the decoder or the verdict), from a built tree with::

    make build && .venv/bin/python -m hil.study.fingerprint --short --write tests/hil/loop/record_digests.json
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from codegen.artifacts import GeneratedError
from controllers.config import DesignError
from plant.engine import CylinderEngine
from plant.loads import LoadState
from plant.mvem import equilibrium_fuel_mg
from plant.params import load_engine_params
from plant.scenarios import scenario

from hil.host.build import BuildError
from hil.loop.transport import TRANSPORTS, LoopRequest
from hil.sil.switch import close_loop

# (name, what runs it): the firmware called directly on the campaign's scenarios, a float
# controller at the control point, the bus, a start from rest, the generator set
CASES: tuple[tuple[str, str, str, dict], ...] = (
    ("direct", "DOLMMPC", "periodic_load", {"duration_s": 20.0}),
    ("direct", "PID", "periodic_load", {"duration_s": 20.0}),
    ("direct", "DOLMMPC", "load_step", {}),
    ("direct", "PID", "load_step", {}),
    ("direct", "DOLMMPC", "start", {}),
    ("direct", "DOLMMPC", "accel_decel", {}),
    ("direct", "DOLMMPC", "genset_load", {}),
    ("float", "DOLMMPC", "load_step", {}),
    ("float", "PID", "start", {}),
    ("sil", "DOLMMPC", "steady", {"duration_s": 3.0}),
)
TRACE_KEY = "plant:trace"
SHORT_S = 3.0  # --short: every case cut to this many simulated seconds

# The firmware's outputs in a record where the firmware governs: integer C scaled to float by a
# fixed factor, exact on any machine (see the module's docstring).
FIRMWARE_COLUMNS = ("u_cmd_mg", "u_mg", "u_lmt_mg", "z1", "z2")
FIRMWARE_KINDS = ("direct", "sil")
# Tolerance of the values, relative to the column's magnitude (its largest |value| in the
# reference). Measured on an AVX-512 CPU (numpy 2.4) against the baseline path (AVX-512 and AVX2
# off, the design identified on that path too): at most 4e-13 of a column's magnitude (a float
# DOLMMPC's u_cmd_mg; the plant's columns 3e-14: the last bits of a reduction, grown over a few
# hundred firings of the closed loop). 1e-9 leaves more than three orders of magnitude for other
# CPUs, BLAS kernels and libm, while any change of a model, a parameter or a law moves a record by
# far more (a record is a closed loop: a change anywhere moves every later row).
RTOL = 1e-9
SAMPLES = 16  # rows per value column kept in the reference, spread evenly from the first to the last
SKIP = {"float": ("compute_s",)}


class FingerprintError(ValueError):
    """A reference file that cannot be used (missing, not JSON, not a reference)."""


@dataclass(frozen=True)
class Record:
    """A case's record as the fingerprint sees it: its columns, what is not per row (counters and
    verdict, as text), the columns pinned exactly beside the integer ones, and the ones left out."""

    columns: dict[str, np.ndarray]
    extra: str
    exact: tuple[str, ...] = ()
    skip: tuple[str, ...] = ()

    def split(self) -> dict[str, np.ndarray]:
        """The columns but the skipped ones, a 2-D one (the trace's pressure per cylinder) split
        along its first axis (``pressure_pa[0]`` ...)."""
        out = {}
        for name, a in self.columns.items():
            if name in self.skip:
                continue
            a = np.asarray(a)
            out.update({f"{name}[{i}]": row for i, row in enumerate(a)} if a.ndim > 1 else {name: a})
        return out

    def is_exact(self, name: str, a: np.ndarray) -> bool:
        return name.split("[")[0] in self.exact or a.dtype.kind in "biu"


# ------------------------------------------------------------------------------ digests --
def _sha(columns: dict[str, np.ndarray], names: list[str], text: str = "") -> str:
    """SHA-256 over the columns ``names`` (sorted: name, dtype, shape and bytes each), then ``text``."""
    h = hashlib.sha256()
    for name in sorted(names):
        a = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    h.update(text.encode())
    return h.hexdigest()


def record_digest(rec: Record) -> str:
    """A record's digest, bit for bit: every column but the skipped ones, its counters and verdict."""
    return _sha(rec.columns, [n for n in rec.columns if n not in rec.skip], rec.extra)


def _run_extra(run) -> str:
    return repr((sorted(run.counters.items()), str(run.verdict)))


# ------------------------------------------------------------------------------ records --
def case_record(kind: str, controller: str, name: str, changes: dict, seed: int = 0, *,
                short: bool = False, design: str | Path | None = None) -> Record:
    """Run one case of :data:`CASES`; ``design``: the float controllers' design file (default
    ``build/design/design.json``)."""
    sc = scenario(name, **changes)
    if short:
        sc = sc.with_(duration_s=min(sc.duration_s, SHORT_S))
    if kind not in TRANSPORTS:
        raise ValueError(f"unknown kind {kind!r}: one of {', '.join(TRANSPORTS)}")
    des = None
    if kind == "float":
        from controllers.design_file import load_design
        from hil.host.build import DESIGN

        des = load_design(Path(design) if design is not None else DESIGN)
    run = close_loop(LoopRequest(kind, controller, sc, seed, design=des)).run
    return Record(dict(run.columns), _run_extra(run), FIRMWARE_COLUMNS if kind in FIRMWARE_KINDS else (),
                  SKIP.get(kind, ()))


def plant_trace_record(seconds: float = 2.0, seed: int = 0) -> Record:
    """The crank-angle trace of the engine open loop at rated fuel with noise (one command per firing)."""
    p = load_engine_params()
    fuel, _ = equilibrium_fuel_mg(p, p.rated.speed_rpm, LoadState())
    eng = CylinderEngine(p, seed=seed, fuel_mg=fuel, record=True)
    k = 0
    while eng.time_s < seconds:
        eng.inject(eng.next_cylinder, p.injector.soi_nominal_deg, fuel_mg=fuel * (1.0 + 0.05 * ((k % 7) - 3)))
        eng.advance(120.0 if k % 5 else 6.0)  # odd steps too
        k += 1
    return Record(dict(eng.trace()), repr((eng.counters,)))


def case_key(kind: str, controller: str, name: str, changes: dict) -> str:
    return f"{kind}:{controller}:{name}" + "".join(f":{k}={v}" for k, v in sorted(changes.items()))


def records(*, short: bool = False, design: str | Path | None = None) -> Iterator[tuple[str, Record]]:
    """(key, record) of every case of :data:`CASES`, then of the plant trace."""
    for case in CASES:
        yield case_key(*case), case_record(*case, short=short, design=design)
    yield TRACE_KEY, plant_trace_record()


# ---------------------------------------------------------------------------- reference --
def _sample_rows(n: int) -> list[int]:
    return sorted({int(i) for i in np.linspace(0, n - 1, SAMPLES).round()}) if n else []


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _rows(cols: dict[str, np.ndarray]) -> int | dict[str, int]:
    """The row count, or each column's where they differ (the trace's tooth and cam events)."""
    rows = {name: len(a) for name, a in sorted(cols.items())}
    return rows if len(set(rows.values())) > 1 else next(iter(rows.values()), 0)


def summarise(rec: Record) -> dict:
    """What the reference keeps of a record: its digest (bit for bit), the exact part (each
    column's length, counters and verdict, which values are NaN, a digest of each exact column)
    and the values (min, max, mean and :data:`SAMPLES` rows of each other float column; None
    where NaN)."""
    cols = rec.split()
    exact = sorted(name for name, a in cols.items() if rec.is_exact(name, a))
    nan = {name: np.isnan(a) for name, a in cols.items() if name not in exact}
    vals = {}
    for name in sorted(nan):
        a = np.asarray(cols[name], dtype=np.float64)
        finite = a[~nan[name]]
        vals[name] = None if finite.size == 0 else {
            "min": float(finite.min()), "max": float(finite.max()), "mean": float(finite.mean()),
            "sample": [_num(a[i]) for i in _sample_rows(len(a))]}
    return {
        "digest": record_digest(rec),
        "exact": {"rows": _rows(cols), "extra": rec.extra,
                  "nan": _sha(nan, list(nan))[:16], "columns": {name: _sha(cols, [name])[:16] for name in exact}},
        "values": vals,
    }


def _column_difference(name: str, got: dict | None, ref: dict | None, rtol: float) -> str | None:
    if got is None or ref is None:
        return None if got is None and ref is None else f"{name}: {'all' if got is None else 'no longer all'} NaN"
    scale = max(abs(ref["min"]), abs(ref["max"]))
    tol = rtol * scale
    worst = None
    pairs = [(k, got[k], ref[k]) for k in ("min", "max", "mean")]
    pairs += [(f"row sample {i}", g, r) for i, (g, r) in enumerate(zip(got["sample"], ref["sample"]))]
    for what, g, r in pairs:
        if (g is None) != (r is None):
            return f"{name}: {what} is {g!r}, the reference {r!r}"
        if g is not None and abs(g - r) > tol and (worst is None or abs(g - r) > worst[0]):
            worst = (abs(g - r), what, g, r)
    if worst is None:
        return None
    d, what, g, r = worst
    return f"{name}: {what} {g!r}, the reference {r!r}: off by {d:.3g}, over the tolerance {tol:.3g} ({rtol:g} of {scale:.6g})"


def compare(got: dict, ref: dict, rtol: float = RTOL) -> list[str]:
    """The differences of a record's summary from the reference's (empty: the same within the
    tolerance): the exact part must match, every value within ``rtol`` of its column's magnitude."""
    ge, re_ = got["exact"], ref["exact"]
    if ge["rows"] != re_["rows"]:
        return [f"rows {ge['rows']}, the reference {re_['rows']}"]
    out = []
    if ge["extra"] != re_["extra"]:
        out.append(f"counters and verdict {ge['extra']}, the reference {re_['extra']}")
    if set(ge["columns"]) != set(re_["columns"]) or set(got["values"]) != set(ref["values"]):
        out.append(f"columns {sorted(ge['columns'])} exact and {sorted(got['values'])} by value, the reference "
                   f"{sorted(re_['columns'])} and {sorted(ref['values'])}")
        return out
    if ge["nan"] != re_["nan"]:
        out.append("which values are NaN differs")
    out += [f"{name}: differs (pinned exactly)" for name in sorted(ge["columns"]) if ge["columns"][name] != re_["columns"][name]]
    for name in sorted(got["values"]):
        msg = _column_difference(name, got["values"][name], ref["values"][name], rtol)
        if msg:
            out.append(msg)
    return out


def numpy_simd() -> dict[str, list[str]]:
    """numpy's SIMD on this CPU: the ``baseline`` it was built for, the dispatched targets it
    ``found`` here and uses (what ``NPY_DISABLE_CPU_FEATURES`` left on), and ``not_found``."""
    try:
        from numpy._core import _multiarray_umath as m
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as m
    found = [f for f in m.__cpu_dispatch__ if m.__cpu_features__.get(f)]
    return {"baseline": list(m.__cpu_baseline__), "found": found,
            "not_found": [f for f in m.__cpu_dispatch__ if f not in found]}


def made_with() -> dict:
    return {"machine": platform.machine(), "numpy": np.__version__, "python": platform.python_version(),
            "numpy_simd": numpy_simd()["found"]}


def reference(*, short: bool = False, design: str | Path | None = None,
              progress: Callable[[str, dict], None] | None = None) -> dict:
    """The reference of every case (:func:`summarise`), with what made it."""
    cases = {}
    for key, rec in records(short=short, design=design):
        cases[key] = summarise(rec)
        if progress is not None:
            progress(key, cases[key])
    return {"_made_with": made_with(), "_short_s": SHORT_S if short else None, "cases": cases}


def dumps(ref: dict) -> str:
    """The reference as JSON, one line per column (a diff of two references reads by column)."""
    d = json.dumps
    lines = ["{", f' "_made_with": {d(ref["_made_with"], sort_keys=True)},', f' "_short_s": {d(ref["_short_s"])},',
             ' "cases": {']
    keys = sorted(ref["cases"])
    for i, key in enumerate(keys):
        c = ref["cases"][key]
        e = c["exact"]
        lines += [f"  {d(key)}: {{", f'   "digest": {d(c["digest"])},',
                  f'   "exact": {{"rows": {d(e["rows"])}, "extra": {d(e["extra"])}, "nan": {d(e["nan"])},',
                  f'    "columns": {d(e["columns"], sort_keys=True)}}},', '   "values": {']
        names = sorted(c["values"])
        lines += [f"    {d(n)}: {d(c['values'][n])}" + ("," if j < len(names) - 1 else "") for j, n in enumerate(names)]
        lines += ["   }", "  }" + ("," if i < len(keys) - 1 else "")]
    lines += [" }", "}", ""]
    return "\n".join(lines)


def load_reference(path: str | Path) -> dict:
    """A reference file written by :func:`dumps`; :class:`FingerprintError` naming what is wrong."""
    path = Path(path)
    try:
        ref = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FingerprintError(f"{path}: no such reference file (write one with --write {path})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FingerprintError(f"{path}: not a readable JSON reference ({exc}); rewrite it with --write {path}") from None
    if not isinstance(ref, dict) or not isinstance(ref.get("cases"), dict) or "_short_s" not in ref or \
            not all(isinstance(c, dict) and {"digest", "exact", "values"} <= c.keys() for c in ref["cases"].values()):
        raise FingerprintError(f"{path}: not a fingerprint reference (it needs 'cases', each with digest, exact and "
                               f"values, and '_short_s'); rewrite it with --write {path}")
    if ref["_short_s"] not in (None, SHORT_S):
        raise FingerprintError(f"{path}: made with cases cut to {ref['_short_s']} s, this code cuts them to "
                               f"{SHORT_S:g} s; rewrite it with --short --write {path}")
    return ref


def check(ref: dict, *, design: str | Path | None = None, bitwise: bool = False,
          progress: Callable[[str, str], None] | None = None) -> tuple[list[str], list[str]]:
    """Run every case and compare with ``ref``: (the keys that differ, with why, and the keys
    within tolerance but not bit-identical). ``bitwise``: a record that is not bit-identical differs."""
    bad, inexact = [], []
    want = dict(ref["cases"])
    for key, rec in records(short=ref["_short_s"] is not None, design=design):
        if key not in want:
            bad.append(f"{key}: no reference (a new case: --write the reference)")
            continue
        got = summarise(rec)
        diffs = compare(got, want.pop(key))
        same = got["digest"] == ref["cases"][key]["digest"]
        if not same and not diffs:
            inexact.append(key)
            if bitwise:
                diffs = ["not bit-identical (--bitwise)"]
        bad += [f"{key}: {m}" for m in diffs]
        if progress is not None:
            progress(key, "DIFFERENT" if diffs else "bit-identical" if same else "within tolerance")
    bad += [f"{key}: in the reference, not a case any more" for key in sorted(want)]
    return bad, inexact


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil.study.fingerprint", description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="FILE", help="write the reference (digests, exact part, values) to this JSON file")
    g.add_argument("--check", metavar="FILE", help="compare with the reference in this JSON file (its --short setting)")
    ap.add_argument("--bitwise", action="store_true", help="with --check: a record must be bit-identical (a speed-up "
                    "on the machine the reference was made on), not only within the tolerance")
    ap.add_argument("--short", action="store_true", help=f"every case cut to {SHORT_S:g} s simulated")
    ap.add_argument("--design", metavar="FILE", help="the float controllers' design file (default build/design/design.json)")
    args = ap.parse_args(argv)
    if args.bitwise and not args.check:
        ap.error("--bitwise goes with --check FILE")
    try:
        if args.design is not None and not Path(args.design).is_file():
            raise FingerprintError(f"--design {args.design}: no such design file (make one with `dieselgov identify --out FILE`)")
        if args.check:
            ref = load_reference(args.check)
            print(f"numpy SIMD in use: {' '.join(numpy_simd()['found']) or 'none (baseline only)'}; the reference was "
                  f"made with {ref.get('_made_with')}", flush=True)
            bad, inexact = check(ref, design=args.design, bitwise=args.bitwise,
                                 progress=lambda k, v: print(f"{v:16s}  {k}", flush=True))
            for line in bad:
                print(f"DIFFERENT {line}")
            if bad:
                return 1
            print("bit-identical" if not inexact else
                  f"within tolerance ({RTOL:g} of each column's magnitude; {len(inexact)} not bit-identical: {', '.join(inexact)})")
            return 0
        if args.write:
            from hil.files import write_text

            ref = reference(short=args.short, design=args.design, progress=lambda k, c: print(f"{c['digest'][:16]}  {k}", flush=True))
            write_text(Path(args.write), dumps(ref))
            print(f"wrote {args.write}")
            return 0
        for key, rec in records(short=args.short, design=args.design):
            print(f"{record_digest(rec)[:16]}  {key}", flush=True)
        return 0
    except FingerprintError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except _pipeline_errors() as exc:  # the records run the built tree: nothing written
        print(f"error: {str(exc).splitlines()[0]} (the fingerprint runs the built tree: make build)", file=sys.stderr)
        return 2


def _pipeline_errors() -> tuple[type[Exception], ...]:
    """A missing or stale design, generated folder or host build: the user's to remake."""
    return GeneratedError, DesignError, BuildError


if __name__ == "__main__":
    sys.exit(_main())
