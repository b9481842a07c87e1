"""The calibration page (codegen/calpage.py, firmware dg_cal.c): the working page in RAM, its
reference page in flash, the layout the A2L addresses, the ranges and the derived values."""

import json

import pytest

from codegen.calpage import GUARD, calibration, ranges
from hil.host.build import GENERATED

SYMS = {"dg_tables": 0, "dg_cal": 1, "dg_pid_sched": 2}


@pytest.fixture(scope="module")
def firmware():
    """(ffi, lib) of the release build (hil.host.build builds it when a source changed)."""
    from hil.host.build import load

    mod = load("release")
    return mod.ffi, mod.lib


@pytest.fixture(scope="module")
def ctx():
    return json.loads((GENERATED / "dg_context.json").read_text())


def _page(ffi, lib, sym, ref=False):
    n = ffi.new("uint32_t *")
    p = (lib.dg_cal_sym_ref if ref else lib.dg_cal_sym)(sym, n)
    return p, n[0]


def test_the_layout_is_the_compilers(firmware, ctx):
    """Every object's offset and size (what the A2L addresses) equal cffi's view of the compiled
    structures (the generated C also checks each at compile time, for the PowerPC build too)."""
    ffi, lib = firmware
    cal = ctx["calibration"]
    assert [s["size"] for s in cal["symbols"]] == [_page(ffi, lib, SYMS[s["symbol"]])[1] for s in cal["symbols"]]
    types = {"dg_tables": f"dg_table_t[{lib.DG_N_TABLES}]", "dg_cal": "dg_cal_t",
             "dg_pid_sched": "dg_pid_gains_t[%d]" % getattr(lib, "DG_PID_SCHED_N", 0)}
    for o in cal["objects"]:
        path = [int(x[1:-1]) if x.startswith("[") else x for x in o["member"].replace("[", ".[").split(".")[1:]]
        assert ffi.offsetof(types[o["symbol"]], *path) == o["offset"], o["name"]
        field = ffi.typeof(types[o["symbol"]])
        for x in path:
            field = field.item if isinstance(x, int) else dict(field.fields)[x].type
        assert ffi.sizeof(field) == o["size"] * o["count"], o["name"]


def test_the_reference_page_is_derived_exactly(firmware):
    """dg_cal_derive on the released calibration changes no byte: the firmware derives k_cum, w_cum,
    r0_v and inv_k_h exactly as codegen computed them."""
    ffi, lib = firmware
    lib.dg_cal_reset()
    assert lib.dg_cal_derive() == 0
    for sym in range(lib.DG_CAL_N_SYMS):
        p, n = _page(ffi, lib, sym)
        r, m = _page(ffi, lib, sym, ref=True)
        assert n == m and bytes(ffi.buffer(p, n)) == bytes(ffi.buffer(r, m))


def test_a_changed_gain_row_is_derived_and_reset_restores_the_release(firmware):
    ffi, lib = firmware
    lib.dg_cal_reset()
    t = lib.dg_tables[1]
    t.k[3] += 12345
    lib.dg_cal.k_h = lib.dg_cal.k_h * 2
    assert lib.dg_cal_derive() == 0
    assert t.k_cum[lib.DG_P] == sum(t.k[j] for j in range(lib.DG_P))
    assert t.w_cum[lib.DG_P] == sum((j + 1) * t.k[j] for j in range(lib.DG_P))
    f = lib.DG_F_IKH + lib.DG_F_CD
    assert lib.dg_cal.inv_k_h == (2**f + lib.dg_cal.k_h // 2) // lib.dg_cal.k_h
    assert lib.dg_cal.inv_k_h != lib.dg_cal_ref.inv_k_h
    lib.dg_cal_reset()
    assert lib.dg_tables[1].k[3] == lib.dg_tables_ref[1].k[3] and lib.dg_cal.k_h == lib.dg_cal_ref.k_h


def test_a_k_h_below_its_range_is_refused_by_derive(firmware, ctx):
    ffi, lib = firmware
    lib.dg_cal_reset()
    lo, _ = ranges(ctx)["k_h"]
    lib.dg_cal.k_h = 0
    assert lib.dg_cal_derive() == lib.DG_FAULT_ARITH
    assert lib.dg_cal.inv_k_h == lib.dg_cal_ref.inv_k_h  # left as it was
    lib.dg_cal.k_h = lo  # the smallest allowed: 1/k_h keeps its guard bit
    assert lib.dg_cal_derive() == 0 and 0 < lib.dg_cal.inv_k_h < GUARD
    lib.dg_cal_reset()


def test_the_generated_object_table_matches_the_descriptors(firmware, ctx):
    ffi, lib = firmware
    objs = ctx["calibration"]["objects"]
    assert lib.DG_CAL_N_OBJS == len(objs)
    for i, o in enumerate(objs):
        g = lib.dg_cal_objs[i]
        assert (g.offset, g.count, g.sym, g.elem_size, g.is_signed, g.writable, g.min, g.max) == \
            (o["offset"], o["count"], SYMS[o["symbol"]], o["size"], int(o["signed"]), int(o["writable"]),
             o["raw_min"], o["raw_max"]), o["name"]


def test_every_released_value_lies_in_its_range(firmware, ctx):
    """The release itself must be writable back: each writable value is inside its range."""
    ffi, lib = firmware
    for o in ctx["calibration"]["objects"]:
        if not o["writable"]:
            continue
        p, _ = _page(ffi, lib, SYMS[o["symbol"]], ref=True)
        ty = {"int32_t": "int32_t *", "uint32_t": "uint32_t *"}[o["ctype"]]
        vals = ffi.cast(ty, p + o["offset"])
        for j in range(o["count"]):
            assert o["raw_min"] <= vals[j] <= o["raw_max"], (o["name"], j, vals[j])


def test_ranges_keep_the_codegen_proofs(ctx):
    cal = calibration(ctx)
    p = ctx["horizon"]
    for o in cal["objects"]:
        if o["writable"]:
            assert -2**31 < o["raw_min"] <= o["raw_max"] < 2**31, o["name"]
            if o["name"].endswith(".k"):
                assert p * max(-o["raw_min"], o["raw_max"]) < 2**32  # the int64 first move's bound
    assert {o["name"] for o in cal["objects"] if o["derived"]} >= {"cal.r0_v", "cal.inv_k_h"}
