"""The calibration page: what of the generated calibration an engineer may read and write live
(XCP), where each value lies in memory, its conversion and the range it may take.

The firmware reads its calibration from three RAM objects, the *working page* (``dg_tables``,
``dg_cal`` and, with PID-GS, ``dg_pid_sched``), copied at power-up from their ``const`` twins in
flash, the *reference page* (``dg_tables_ref``, ``dg_cal_ref``, ``dg_pid_sched_ref``). The XCP
slave writes the working page (staged, range-checked, switched at a step boundary); a power
cycle restores the reference page. Values derived from others (the exact sums of a gain row, the
observer's 1/k_h, r0 in the format of fhan's result) are read-only: the firmware derives them again
after every change (``dg_cal_derive``).

:func:`calibration` computes, from the render context, one descriptor per calibration object
(value or array): its C symbol and member, byte offset in that symbol (natural alignment, as both
the host's and the PowerPC's ABI lay structures out; the generated C checks every offset at
compile time), element type, count, fixed-point format, unit, and the raw range an engineer may
write. The A2L (its CHARACTERISTICs and COMPU_METHODs) and the firmware's XCP object table are
rendered from these descriptors.

The ranges keep the firmware's arithmetic proven (no overflow, the formats' guard bit kept, the
codegen's checks holding):

- a coefficient in int32 stays below 2^30 in magnitude (the guard bit of its format); its sign is
  the sign the law needs (observer gains positive, PI gains not negative);
- a gain row entry below (2^32 - 1) / p in magnitude: the sum of a row's magnitudes stays below
  2^32, which the int64 closed-form first move needs (``generate.build_context``);
- the observer's k_h no smaller than keeps 1/k_h and 1/h0 inside their formats at every speed;
- fuel values within the injector's largest mass, speeds within twice the rated speed, the
  observer feedback gain eta within [0, 1];

and, for the values the engine's safety hangs on, the limits that keep it safe (issue 22: protection
that calibration cannot switch off):

- ``overspeed_x`` (the speed the overspeed protection holds the engine at or below) in [1.10, 1.15] x
  rated: at most the class limit (IACS UR M3: the overspeed trip keeps the speed at or below 1.15 x
  rated), at least the governor's own limit on a full load rejection (UR M3: within +10 %), where a
  trip would act on a rejection the governor must ride through; ``resume_x`` from the highest
  reference speed (the engine governs again at every telegraph speed) up to the class limit, and
  below ``overspeed_x`` (a cross-field rule: a write or a commit that breaks it is refused whole);
- the PI gains not below half the released ones, and each DOLMMPC gain row's sum (its integral
  gain K_P = sum k) not below half the released row's (``k_sum_min``, a cross-field rule; an
  element's floor keeps it so for any one element written alone: :func:`krow_range`): the loop
  keeps a gain (at half the release both governors stay governed on the load step, the generator
  set's load steps and the telegraph's ramps: the SIL figures in tests/firmware/test_calsafe_sil.py);
- ``u_max`` from 1.05 x the rated fuel (the engine reaches its rating with room to recover its
  speed) to the injector's largest; ``smoke_pa`` from 0.9 x the released smoke limit up to it (the
  design's lambda_min: richer than that, more fuel makes smoke and, below the torque peak, less
  torque: a governor asking for more then stalls the engine, 4920bc8's finding at 3 x the release).
  Both floors are what the engine needs to carry its loads with every gain at its floor
  (``U_MAX_FLOOR``, ``SMOKE_FLOOR``: measured). Whatever the limits say (a plausible but low boost
  reading starves the engine as a low smoke limit would), the firmware's closed loop diagnoses an
  underspeed (DG_FAULT_UNDERSPEED, firmware/README.md).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .calrows import CLASS_OVERSPEED_FACTOR, CRANK_ROWS, GOVERNOR_REJECTION_FACTOR, ROWS  # noqa: F401

GUARD = 2**30  # |raw| below this keeps one guard bit in int32
GAIN_FLOOR = 2  # the gains' floors: the released gain / GAIN_FLOOR (rounded up)
# the fuel limits' floors, measured (SIL, tests/firmware/test_calsafe_sil.py): with every gain at its
# floor the governors still carry the generator set's rated load and every propulsion scenario with
# u_max at 1.05 x the rated fuel (at the rated fuel exactly DOLMMPC sags 13 % under it) and the smoke
# limit at 0.9 x the release (at 0.8 the load step and the sea-state load pull the speed off band)
U_MAX_FLOOR = 1.05  # x the rated fuel
SMOKE_FLOOR = 0.9   # x the released smoke limit

# C type -> (size, signed, A2L datatype)
CTYPES = {"int32_t": (4, True, "SLONG"), "uint32_t": (4, False, "ULONG"), "int64_t": (8, True, "A_INT64"),
          "uint8_t": (1, False, "UBYTE")}

# The fields of the generated structures in declaration order (dg_tables.h.j2 declares them; the
# generated dg_tables.c checks every offset computed from this list against offsetof).
# (field, C type, count, format key | int fraction bits | None, unit, rule, comment)
#   rule: the range an engineer may write ("ro": read-only, "derived": read-only and derived)
TABLE_FIELDS = (
    ("speed_x", "int32_t", 1, "X", "r/min", "ro", "the reference speed of this table"),
    ("switch_hi_x", "int32_t", 1, "X", "r/min", "ro", "table in force below this speed"),
    ("b", "int32_t", 1, "B", "1/s", "ro", "B of the identified model"),
    ("c", "int32_t", 1, "C", "r/min/s per mg", "ro", "C of the identified model"),
    ("k", "int32_t", "P", "K", "mg per r/min", "krow",
     "DOLMMPC gain row over the horizon (its sum at least k_sum_min: a write or commit below it is refused)"),
    ("k_x", "int32_t", 1, "KX", "mg per r/min", "ro", "sum of the gain row (not used by the law)"),
    ("k_dx", "int32_t", 1, "KX", "mg per r/min", "coef", "k-term: k . S_x"),
    ("k_dd", "int32_t", 1, "KDD", "mg per r/min/s", "coef", "k-term: k . S_d"),
    ("k_du", "int32_t", 1, "KDU", "1", "coef", "k-term: k . s_prev"),
    ("k_cum", "int64_t", "P+1", "K", "mg per r/min", "derived", "cumulative sums of the raw gain row"),
    ("w_cum", "int64_t", "P+1", "K", "mg per r/min", "derived", "weighted cumulative sums of the raw gain row"),
    ("k_sum_min", "int64_t", 1, "K", "mg per r/min", "ro",
     "the smallest sum of the gain row a write or commit may leave (half the released row's)"),
)
# dg_cal and its crank structure: the rows of codegen/calrows.py, one per value
CRANK_FIELDS = tuple((r.name, r.ctype, r.count, r.fmt, r.unit, r.rule, r.comment) for r in CRANK_ROWS)
CAL_FIELDS = tuple((r.name, r.ctype, r.count, r.fmt, r.unit, r.rule, r.comment) for r in ROWS)
SCHED_FIELDS = (
    ("speed_x", "int32_t", 1, "X", "r/min", "ro", "reference speed of this gain set"),
    ("kp", "int32_t", 1, "KP", "mg per r/min", "ro", "PID-GS Kp"),
    ("ki", "int32_t", 1, "KI", "mg per r/min s", "ro", "PID-GS Kp / Ti"),
    ("kp_slope", "int32_t", 1, "KPS", "mg per (r/min)^2", "ro", "PID-GS Kp slope to the next speed"),
    ("ki_slope", "int32_t", 1, "KIS", "mg per (r/min)^2 s", "ro", "PID-GS Ki slope to the next speed"),
)

# What an engineer watches (firmware/include/dg_meas.h, dg_meas_t, filled at every control step):
# (field, C type, format key | None, unit, comment, physical range)
MEAS_FIELDS = (
    ("x", "int32_t", "X", "r/min", "measured speed x(k)", (0.0, 4000.0)),
    ("ref_x", "int32_t", "X", "r/min", "ramped reference speed", (0.0, 4000.0)),
    ("target_x", "int32_t", "X", "r/min", "telegraph target speed", (0.0, 4000.0)),
    ("z1", "int32_t", "X", "r/min", "observed speed", (-4000.0, 4000.0)),
    ("z2", "int32_t", "D", "r/min/s", "observed disturbance", (-1e5, 1e5)),
    ("u_cmd", "int32_t", "U", "mg", "the law's fuel before the limiter", (-1000.0, 1000.0)),
    ("u", "int32_t", "U", "mg", "fuel applied", (0.0, 1000.0)),
    ("u_lmt", "int32_t", "U", "mg", "limit in force (smoke, u_max)", (0.0, 1000.0)),
    ("h_us", "uint32_t", None, "us", "step time h(k)", (0.0, 4294967295.0)),
    ("boost_pa", "uint32_t", None, "Pa", "boost pressure (absolute)", (0.0, 1e6)),
    ("status", "uint32_t", None, "", "status word (DG_FAULT_* bits)", (0.0, 4294967295.0)),
    ("steps", "uint32_t", None, "", "governor steps run", (0.0, 4294967295.0)),
    ("mode", "uint8_t", None, "", "mode (DG_MODE_*: 0 cranking, 1 closed loop, 2 overspeed cut, 3 stopped)", (0.0, 255.0)),
    ("table", "uint8_t", None, "", "active DOLMMPC table", (0.0, 255.0)),
    ("governor", "uint8_t", None, "", "law (0 DOLMMPC, 1 PID, 2 DOLMPC, 3 PID-GS)", (0.0, 255.0)),
    ("cal_changes", "uint8_t", None, "", "calibration switches at a step boundary (mod 256)", (0.0, 255.0)),
)


@dataclass(frozen=True)
class CalObject:
    """One calibration object: ``count`` elements of ``ctype`` at ``offset`` bytes into ``symbol``."""

    name: str          # the A2L name, the C path in lower case ("t600.k", "cal.pid_kp")
    symbol: str        # the working page's C symbol (its reference twin is symbol + "_ref")
    member: str        # the C member designator after the symbol ("[2].k", ".pid_kp", ".crank.teeth")
    offset: int
    ctype: str
    count: int
    frac: int          # raw = round(physical x 2^frac) (0: the raw value is the physical one)
    unit: str
    raw_min: int
    raw_max: int
    writable: bool
    derived: bool
    comment: str

    @property
    def size(self) -> int:
        return CTYPES[self.ctype][0]

    @property
    def signed(self) -> bool:
        return CTYPES[self.ctype][1]

    @property
    def a2l_type(self) -> str:
        return CTYPES[self.ctype][2]


def _count(count, p: int) -> int:
    return {"P": p, "P+1": p + 1}.get(count, count) if isinstance(count, str) else int(count)


def _layout(fields, p: int, nested: dict) -> tuple[list[tuple], int, int]:
    """Offsets of ``fields`` laid out with natural alignment: [(field, offset)], size, alignment."""
    off, align, out = 0, 1, []
    for f in fields:
        if f[1] in nested:
            sub, size, a = nested[f[1]]
        else:
            size, a = CTYPES[f[1]][0] * _count(f[2], p), CTYPES[f[1]][0]
        off = (off + a - 1) // a * a
        out.append((f, off))
        off += size
        align = max(align, a)
    return out, (off + align - 1) // align * align, align


def _frac(key, formats: dict) -> int:
    if key is None:
        return 0
    return key if isinstance(key, int) else int(formats[key]["frac"])


def ranges(ctx: dict) -> dict[str, tuple[int, int]]:
    """The raw range of each writable rule, from the context's formats and engine facts.

    Parameters
    ----------
    ctx : dict
        The render context (its ``formats``, ``engine``, ``cal``, ``horizon`` and ``speeds_rpm``).

    Returns
    -------
    dict
        ``{rule: (raw_min, raw_max)}``.
    """
    f = ctx["formats"]
    p = int(ctx["horizon"])
    x, u = int(f["X"]["frac"]), int(f["U"]["frac"])
    rated = float(ctx["engine"]["rated_speed_rpm"])
    fuel_max = int(round(float(ctx["engine"]["fuel_max_mg"]) * 2**u))
    # k_h: 1/k_h (format IKH) and 1/h0 = (1/h) / k_h (format IH, proven for the design's k_h at
    # every speed) stay below 2^30 in their formats
    kh, cd = int(ctx["cal"]["k_h"]), int(f["CD"]["frac"])
    ikh, ih = int(f["IKH"]["frac"]), f["IH"]
    kh_min_ikh = (2**(ikh + cd)) // (GUARD - 1) + 1
    kh_min_ih = math.ceil(kh * float(ih["bound"]) * 2.0**int(ih["frac"]) / (GUARD - 1))
    speed_max = int(round(2.0 * rated * 2**x))
    cal = ctx["cal"]
    u_max_min = int(math.ceil(U_MAX_FLOOR * float(ctx["engine"]["rated_fuel_mg"]) * 2**u))
    smoke_min = int(math.ceil(SMOKE_FLOOR * int(cal["smoke_pa"])))
    return {
        "coef": (-(GUARD - 1), GUARD - 1), "pos": (1, GUARD - 1), "nonneg": (0, GUARD - 1),
        "krow": (-((2**32 - 1) // p), (2**32 - 1) // p),
        "k_h": (max(kh_min_ikh, kh_min_ih, 1), GUARD - 1),
        "fuel": (0, min(fuel_max, GUARD - 1)), "fuel_pos": (1, min(fuel_max, GUARD - 1)),
        "speed": (0, speed_max), "speed_pos": (1, speed_max),
        "unit": (0, 1 << int(f["ETA"]["frac"])),
        "kp": (-(-int(cal["pid_kp"]) // GAIN_FLOOR), GUARD - 1),
        "ki": (-(-int(cal["pid_ki"]) // GAIN_FLOOR), GUARD - 1),
        "u_max": (min(u_max_min, int(cal["u_max"])), min(fuel_max, GUARD - 1)),
        "smoke": (min(smoke_min, int(cal["smoke_pa"])), int(cal["smoke_pa"])),
        # strictly above the governor's +10 % and strictly below the class limit, so that each end of
        # one is writable whatever the other holds within its own range but the other's end
        "overspeed": (int(round(GOVERNOR_REJECTION_FACTOR * rated * 2**x)) + 1,
                      int(round(CLASS_OVERSPEED_FACTOR * rated * 2**x))),
        "resume": (int(round(max(ctx["speeds_rpm"]) * 2**x)), int(round(CLASS_OVERSPEED_FACTOR * rated * 2**x)) - 1),
    }


def krow_range(k_raw: list[int], p: int) -> tuple[int, int]:
    """A gain row's element range: the arithmetic's (|k| <= (2^32 - 1) / p) with a floor that keeps
    the row's sum at or above k_sum_min whichever one element of the released row is written to it
    (the largest released element lowered to the floor leaves exactly k_sum_min); a row changed in
    more elements is held to k_sum_min by the cross-field rule."""
    lim = (2**32 - 1) // p
    lo = max(int(v) for v in k_raw) - (sum(int(v) for v in k_raw) - k_sum_min(k_raw))
    return max(-lim, min(lo, lim)), lim


def k_sum_min(k_raw: list[int]) -> int:
    """The smallest sum a table's gain row may be written to: the released row's sum / GAIN_FLOOR,
    rounded up (raw, Q F_K). The released sum must be positive (the loop's integral gain)."""
    s = sum(int(v) for v in k_raw)
    return -(-s // GAIN_FLOOR)


def _meas_range(ctype: str, frac: int, lo: float, hi: float) -> dict:
    """A measurement's physical range: its plausible range, inside what its type holds."""
    size, signed, _ = CTYPES[ctype]
    t_lo, t_hi = (-(2**(8 * size - 1)), 2**(8 * size - 1) - 1) if signed else (0, 2**(8 * size) - 1)
    return {"phys_min": max(lo, t_lo / 2.0**frac), "phys_max": min(hi, t_hi / 2.0**frac)}


def calibration(ctx: dict) -> dict:
    """The calibration page's descriptors from a render context (``generate.build_context``).

    Parameters
    ----------
    ctx : dict
        The render context (without its ``calibration``).

    Returns
    -------
    dict
        ``{"objects": [CalObject as dict], "symbols": [{"symbol", "ctype", "count", "size"}],
        "measurements": [...], "meas_size": int, "axis": {...}, "n_writable": int}``.
    """
    p = int(ctx["horizon"])
    n_tables = int(ctx["n_tables"])
    formats = {**ctx["formats"], "DROOP": {"frac": int(ctx["droop_shift"]) + int(ctx["formats"]["X"]["frac"])
                                                   - int(ctx["formats"]["U"]["frac"])}}
    rng = ranges(ctx)
    crank, crank_size, crank_align = _layout(CRANK_FIELDS, p, {})
    cal_fields = CAL_FIELDS + (("crank", "dg_crank_cal_t", 1, None, "", "nested", ""),)
    nested = {"dg_crank_cal_t": (crank, crank_size, crank_align)}
    objects: list[CalObject] = []

    def add(name, symbol, member, off, fld, k_raw=None):
        field, ctype, count, key, unit, rule, comment = fld
        lo, hi = krow_range(k_raw, p) if rule == "krow" else rng.get(rule, (0, 0))
        writable = rule in rng
        if not writable:  # read-only: its range is its type's (the A2L's limits)
            size, signed, _ = CTYPES[ctype]
            lo, hi = (-(2**(8 * size - 1)), 2**(8 * size - 1) - 1) if signed else (0, 2**(8 * size) - 1)
        objects.append(CalObject(name, symbol, member, off, ctype, _count(count, p), _frac(key, formats), unit,
                                 lo, hi, writable, rule == "derived", comment))

    t_layout, t_size, _ = _layout(TABLE_FIELDS, p, {})
    for i, t in enumerate(ctx["tables"]):
        rpm = f"{t['speed_rpm']:g}".replace(".", "_")
        for fld, off in t_layout:
            add(f"t{rpm}.{fld[0]}", "dg_tables", f"[{i}].{fld[0]}", i * t_size + off, fld, k_raw=t["k"])
    c_layout, c_size, _ = _layout(cal_fields, p, nested)
    for fld, off in c_layout:
        if fld[0] == "crank":
            for cf, coff in crank:
                add(f"cal.crank.{cf[0]}", "dg_cal", f".crank.{cf[0]}", off + coff, cf)
        else:
            add(f"cal.{fld[0]}", "dg_cal", f".{fld[0]}", off, fld)
    symbols = [{"symbol": "dg_tables", "ctype": "dg_table_t", "count": n_tables, "size": t_size * n_tables},
               {"symbol": "dg_cal", "ctype": "dg_cal_t", "count": 0, "size": c_size}]
    sched = ctx.get("pid_schedule")
    if sched is not None:
        s_layout, s_size, _ = _layout(SCHED_FIELDS, p, {})
        for i, r in enumerate(sched["rows"]):
            rpm = f"{r['speed_rpm']:g}".replace(".", "_")
            for fld, off in s_layout:
                add(f"pidgs.s{rpm}.{fld[0]}", "dg_pid_sched", f"[{i}].{fld[0]}", i * s_size + off, fld)
        symbols.append({"symbol": "dg_pid_sched", "ctype": "dg_pid_gains_t", "count": len(sched["rows"]),
                        "size": s_size * len(sched["rows"])})
    m_layout, m_size, _ = _layout(tuple((f, t, 1) for f, t, *_ in MEAS_FIELDS), p, {})
    measurements = [{"name": f"meas.{f}", "member": f".{f}", "offset": off, "ctype": t, "size": CTYPES[t][0],
                     "signed": CTYPES[t][1], "a2l_type": CTYPES[t][2], "frac": _frac(key, formats), "unit": unit,
                     "comment": comment, **_meas_range(t, _frac(key, formats), lo, hi)}
                    for ((f, t, _), off), (_, _, key, unit, comment, (lo, hi)) in zip(m_layout, MEAS_FIELDS)]
    return {
        "measurements": measurements, "meas_size": m_size,
        "objects": [{**asdict(o), "size": o.size, "signed": o.signed, "a2l_type": o.a2l_type} for o in objects],
        "symbols": symbols,
        "n_writable": sum(o.writable for o in objects),
        # the reference speeds as one contiguous array (flash, read-only): the A2L's AXIS_PTS
        "axis": {"symbol": "dg_speed_axis", "count": n_tables, "frac": int(ctx["formats"]["X"]["frac"]),
                 "unit": "r/min", "values": [t["speed_x"] for t in ctx["tables"]]},
    }
