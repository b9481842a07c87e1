"""The ECU's A2L (codegen/a2l.py): rendered from the real render context and the real builds (the
host's cffi module, the PowerPC ELF), re-imported with pya2ldb without a warning, every address the
ELF's and, for the host, the running module's, every conversion raw = physical x 2^frac."""

from __future__ import annotations

import copy
import json
import re
import shutil
import subprocess
from fractions import Fraction
from pathlib import Path

import pytest

pytest.importorskip("pya2l")
pytest.importorskip("elftools")

from codegen.a2l import (A2lError, a2l_context, read_elf, render_a2l, render_a2l_context,  # noqa: E402
                         validate_a2l, write_a2l)
from hil.canbus import load_database  # noqa: E402

KINDS = ["host", "ppc"]


@pytest.fixture(scope="module")
def ctx(pipeline):
    return json.loads((pipeline["generated"] / "dg_context.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def host_module(pipeline):
    from hil.host.build import load

    return load()


@pytest.fixture(scope="module")
def elves(pipeline, host_module):
    out = {"host": Path(host_module.__file__)}
    if shutil.which("powerpc-linux-gnu-gcc") is not None:
        from hil.budget import build_elf

        out["ppc"] = build_elf()
    return out


@pytest.fixture(scope="module")
def builds(ctx, elves, tmp_path_factory):
    """kind -> (kind, ELF, a2l context, path, report): rendered, written once pya2ldb accepted it (once each)."""
    made = {}

    def build(kind):
        if kind not in elves:
            pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu)")
        if kind not in made:
            a2l = a2l_context(ctx, elves[kind])
            path = tmp_path_factory.mktemp(f"a2l_{kind}") / f"dg_ecu_{kind}.a2l"
            made[kind] = kind, elves[kind], a2l, path, write_a2l(path, render_a2l_context(a2l), expect=a2l["expect"])
        return made[kind]
    return build


@pytest.fixture(scope="module", params=KINDS)
def built(request, builds):
    return builds(request.param)


@pytest.fixture(scope="module")
def imported(built):
    """The A2L read by pya2ldb directly (not through validate_a2l): {name: object} per kind."""
    import pya2l
    from pya2l import model
    from pya2l.api import inspect

    session = pya2l.import_a2l(str(built[3]), in_memory=True, loglevel="ERROR", progress_bar=False)
    out = {"char": {c.name: inspect.Characteristic(session, c.name) for c in session.query(model.Characteristic)},
           "meas": {m.name: inspect.Measurement(session, m.name) for m in session.query(model.Measurement)},
           "axis": {a.name: inspect.AxisPts(session, a.name) for a in session.query(model.AxisPts)},
           "seg": {s.name: s for s in session.query(model.MemorySegment)}}
    yield out
    session.close()


def _symbols(elf_path: Path) -> dict[str, int]:
    """st_value of every object symbol, read with pyelftools here (not through codegen.a2l)."""
    from elftools.elf.elffile import ELFFile

    with open(elf_path, "rb") as f:
        return {s.name: s["st_value"] for s in ELFFile(f).get_section_by_name(".symtab").iter_symbols()
                if s["st_info"]["type"] == "STT_OBJECT"}


def test_renders_and_reimports_without_a_warning(built, ctx):
    kind, elf, a2l, path, report = built
    cal = ctx["calibration"]
    n_bits = sum(1 for m in a2l["measurements"] if m["bit_mask"])
    assert n_bits == 10  # every DG_FAULT_* of dg_status.h
    assert (report.characteristics, report.axis_pts, report.measurements) == \
        (len(cal["objects"]), 1, len(cal["measurements"]) + n_bits)
    assert report.segments == 2 * len(cal["symbols"]) + 2  # working and reference pages, the axis, dg_meas
    assert report.byte_order == ("MSB_LAST" if kind == "host" else "MSB_FIRST")
    db = load_database()
    assert report.can_ids == (db.get_message_by_name("XcpCmd").frame_id, db.get_message_by_name("XcpRes").frame_id)
    assert report.compared == report.characteristics + report.axis_pts + report.measurements + report.segments
    text = path.read_text(encoding="ascii")
    assert text.startswith("/* dieselgov") and "ASAP2_VERSION 1 71" in text and "/begin A2ML" in text
    assert f"sha256 {read_elf(elf).sha256}" in text
    assert render_a2l(ctx, elf) == text  # byte-identical for the same inputs
    assert not path.with_name(f"{path.stem}.rejected.a2l").exists()


def test_every_address_is_the_elf_symbol_plus_the_offset(built, imported, ctx):
    kind, elf, _, _, _ = built
    sym = _symbols(elf)
    cal = ctx["calibration"]
    for o in cal["objects"]:
        c = imported["char"][o["name"]]
        assert c.address == sym[o["symbol"]] + o["offset"], o["name"]
        assert c.deposit.fnc_asam_dtype == o["a2l_type"] and c.readOnly == (not o["writable"]), o["name"]
        assert (c.type, tuple(c.fnc_np_shape)) == (("VAL_BLK", (o["count"],)) if o["count"] > 1 else ("VALUE", ()))
    for m in cal["measurements"]:
        got = imported["meas"][m["name"]]
        assert (got.ecuAddress, got.datatype) == (sym["dg_meas"] + m["offset"], m["a2l_type"]), m["name"]
    assert imported["axis"]["ReferenceSpeed"].address == sym["dg_speed_axis"]
    for s in cal["symbols"]:
        seg, ref = imported["seg"][s["symbol"]], imported["seg"][s["symbol"] + "_ref"]
        assert (seg.address, seg.size, seg.memoryType, seg.prgType) == (sym[s["symbol"]], s["size"], "RAM", "DATA")
        assert (ref.address, ref.size, ref.memoryType) == (sym[s["symbol"] + "_ref"], s["size"], "FLASH")
    if kind == "ppc":  # the working page in the MPC5644A's RAM, the reference page in its flash
        assert all(imported["char"][o["name"]].address >= 0x4000_0000 for o in cal["objects"])
        assert all(imported["seg"][s["symbol"] + "_ref"].address < 0x4000_0000 for s in cal["symbols"])


def test_host_addresses_are_the_running_modules(pipeline, host_module, elves, ctx):
    """What the XCP slave of the host build will compute, (uintptr_t)&x - (uintptr_t)&__ehdr_start,
    is the A2L's address: the module's base from one symbol, every object of every symbol from cffi."""
    a2l = a2l_context(ctx, elves["host"])
    ffi, lib = host_module.ffi, host_module.lib
    sym = _symbols(elves["host"])

    def at(cdata) -> int:
        return int(ffi.cast("uintptr_t", cdata))

    base = at(ffi.addressof(lib, "dg_cal")) - sym["dg_cal"]
    assert base % 4096 == 0  # a shared object is mapped at a page
    for name in ("dg_tables", "dg_pid_sched", "dg_meas", "dg_tables_ref", "dg_speed_axis"):
        assert at(ffi.addressof(lib, name)) - base == sym[name], name
    # dg_cal vs dg_tables: the ELF's difference is the running module's
    assert sym["dg_tables"] - sym["dg_cal"] == at(ffi.addressof(lib, "dg_tables")) - at(ffi.addressof(lib, "dg_cal"))
    chars = {c["name"]: int(c["address"], 16) for c in a2l["characteristics"]}
    for o in ctx["calibration"]["objects"]:
        path = [int(i) if i else k for i, k in re.findall(r"\[(\d+)\]|\.(\w+)", o["member"])]
        runtime = at(ffi.addressof(getattr(lib, o["symbol"]), *path))
        assert runtime - at(ffi.addressof(lib, o["symbol"])) == o["offset"], o["name"]
        assert runtime - base == chars[o["name"]], o["name"]
    meas = {m["name"]: int(m["address"], 16) for m in a2l["measurements"]}
    for m in ctx["calibration"]["measurements"]:
        assert at(ffi.addressof(lib.dg_meas, m["member"][1:])) - base == meas[m["name"]], m["name"]


def test_conversions_read_the_design(built, imported, ctx, pipeline):
    from controllers.design_file import load_design

    design = load_design(pipeline["design"])
    cal = ctx["calibration"]
    by_name = {o["name"]: o for o in cal["objects"]}
    kp = imported["char"]["cal.pid_kp"].compuMethod
    frac = by_name["cal.pid_kp"]["frac"]
    assert (kp.conversionType, kp.coeffs.b, kp.coeffs.f) == ("RAT_FUNC", 2**frac, 1)
    phys = float(kp.int_to_physical(ctx["cal"]["pid_kp"]))  # the raw value the firmware holds
    assert abs(phys - design.pid.kp) <= 2.0**-frac  # within one LSB of the design's Kp
    assert round(float(kp.physical_to_int(design.pid.kp))) == ctx["cal"]["pid_kp"]
    # the reference speeds through the axis's conversion
    ax = imported["axis"]["ReferenceSpeed"]
    assert [float(ax.compuMethod.int_to_physical(v)) for v in cal["axis"]["values"]] == \
        pytest.approx(design.params.speeds_rpm, abs=2.0**-cal["axis"]["frac"])
    # every conversion on its limits: physical -> raw through the imported coefficients is round(p x 2^frac)
    for o in cal["objects"]:
        c = imported["char"][o["name"]]
        for p, raw in ((c.lowerLimit, o["raw_min"]), (c.upperLimit, o["raw_max"])):
            got = round(float(c.compuMethod.physical_to_int(p)))
            assert got == round(Fraction(p) * 2 ** o["frac"]) and abs(got - raw) <= max(1, abs(raw) >> 52), o["name"]
    for m in cal["measurements"]:
        cm = imported["meas"][m["name"]].compuMethod
        if cm.conversionType == "TAB_VERB":
            continue
        assert float(cm.physical_to_int(1.0)) == 2.0 ** m["frac"], m["name"]
    mode = imported["meas"]["meas.mode"].compuMethod.tab_verb
    assert dict(zip(mode.in_values, mode.text_values)) == {0: "CRANKING", 1: "CLOSED", 2: "OVERSPEED", 3: "STOPPED"}
    cam = imported["meas"]["meas.status.cam"]
    assert (cam.bitMask, cam.ecuAddress) == (1 << 2, imported["meas"]["meas.status"].ecuAddress)


def test_a_stale_or_missing_elf_is_refused_by_name(ctx, elves, tmp_path):
    elf = elves["host"]
    with pytest.raises(A2lError, match=r"does not exist: build it \(`make build`"):
        a2l_context(ctx, tmp_path / "none.so")
    stale = copy.deepcopy(ctx)
    stale["calibration"]["symbols"][1]["size"] += 8  # dg_cal laid out otherwise: another generation
    with pytest.raises(A2lError, match=r"dg_cal is 160 bytes, the render context lays it out in 168.*`make build`"):
        a2l_context(stale, elf)
    other = copy.deepcopy(ctx)
    other["cal"]["pid_kp"] += 1  # same layout, another value: built from another generation
    with pytest.raises(A2lError, match=r"cal.pid_kp on the reference page .* another generation"):
        a2l_context(other, elf)
    if shutil.which("objcopy"):
        stripped = tmp_path / "stripped.so"
        subprocess.run(["objcopy", "--strip-symbol=dg_meas", str(elf), str(stripped)], check=True)
        with pytest.raises(A2lError, match=r"has no symbol dg_meas.*`make build`"):
            a2l_context(ctx, stripped)
    not_elf = tmp_path / "not_an_elf.so"
    not_elf.write_text("not an ELF\n")
    with pytest.raises(A2lError, match="is not an ELF file"):
        a2l_context(ctx, not_elf)
    with pytest.raises(A2lError, match="byte_order = 'MSB_FIRST'"):
        a2l_context(ctx, elf, byte_order="MSB_FIRST")


def test_the_can_ids_are_the_dbcs(ctx, elves, tmp_path):
    from hil.canbus import DBC_PATH

    dbc = tmp_path / "other.dbc"
    dbc.write_text(DBC_PATH.read_text().replace(" 1536 ", " 1552 ").replace(" 1537 ", " 1553 "))  # 0x610, 0x611
    text = render_a2l(ctx, elves["host"], dbc_path=dbc)
    assert "CAN_ID_MASTER 0x610" in text and "CAN_ID_SLAVE 0x611" in text
    dbc.write_text(DBC_PATH.read_text().replace("XcpRes", "XcpAnswer"))
    with pytest.raises(A2lError, match="cannot read the XCP frames"):
        render_a2l(ctx, elves["host"], dbc_path=dbc)


@pytest.mark.parametrize("edit, message", [
    # an unknown keyword: pya2ldb's parser logs an error and skips the rest of the file
    (lambda t: t.replace("      MATRIX_DIM 10\n", "      MATRIX_DIMENSION 10\n", 1), "Invalid token"),
    # a parameter missing: pya2ldb logs a warning and fills in 0
    (lambda t: t.replace("ULONG CM.fault 1 0 0 1\n", "ULONG CM.fault 1 0 0\n", 1), "missing one or more required"),
    # a conversion nobody defines: pya2ldb's validator
    (lambda t: t.replace("CM.IDENT.us 0 4294967295", "CM.NOWHERE 0 4294967295", 1), "unknown COMPU_METHOD 'CM.NOWHERE'"),
])
def test_a_broken_a2l_is_refused_with_pya2ldbs_message(builds, tmp_path, edit, message):
    _, _, _, path, _ = builds("host")
    text = path.read_text(encoding="ascii")
    broken = edit(text)
    assert broken != text
    bad = tmp_path / "bad.a2l"
    bad.write_text(broken)
    with pytest.raises(A2lError, match=message) as exc:
        validate_a2l(bad)
    assert str(bad) in str(exc.value)
    out = tmp_path / "out.a2l"  # and the writer leaves nothing a build would take for done
    with pytest.raises(A2lError, match=message):
        write_a2l(out, broken)
    assert not out.exists() and (tmp_path / "out.rejected.a2l").read_text() == broken


def test_a_read_back_that_differs_from_the_rendering_is_refused(builds):
    _, _, a2l, path, _ = builds("host")
    expect = copy.deepcopy(a2l["expect"])
    kp = next(c for c in expect["characteristics"] if c["name"] == "cal.pid_kp")
    kp["address"] += 4
    kp["frac"] -= 1
    with pytest.raises(A2lError, match=r"CHARACTERISTIC cal.pid_kp: \(address.*COEFFS"):
        validate_a2l(path, expect=expect)


def test_the_cli_writes_both_and_fails_on_a_rejected_a2l(elves, tmp_path, capsys, monkeypatch):
    from hil.cli.app import main

    out = tmp_path / "host.a2l"
    assert main(["a2l", "--elf", "host", "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert f"wrote {out}" in said and "characteristics," in said and "measurements," in said
    assert "re-imported it without a warning" in said and "0x600/0x601" in said
    import codegen.a2l

    render = codegen.a2l.render_a2l_context
    monkeypatch.setattr(codegen.a2l, "render_a2l_context", lambda a: render(a).replace("READ_ONLY", "READ_ONLY 1", 1))
    bad = tmp_path / "bad.a2l"
    assert main(["a2l", "--elf", "host", "--out", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "dieselgov a2l:" in err and "pya2ldb" in err and not bad.exists()
    assert main(["a2l", "--elf", str(tmp_path / "none.elf"), "--out", str(bad)]) == 2
    assert "does not exist" in capsys.readouterr().err
