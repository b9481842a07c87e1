"""codegen/can_c.py: the firmware's pack/unpack C rendered by cantools from candb/engine.dbc."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from cantools.database.can.c_source import camel_to_snake_case

from codegen.can_c import find_floating_point, generate_c_sources
from hil.canbus import FrameCodec
from tests.hil.canbus.support import DB, SAMPLES

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not installed")


def test_generated_c_has_no_floating_point_and_is_reproducible():
    header, source = generate_c_sources()
    assert (header, source) == generate_c_sources()  # no generation date
    assert find_floating_point(header) is None and find_floating_point(source) is None
    assert "is_in_phys_range" not in header + source
    n_signals = sum(len(m.signals) for m in DB.messages)
    assert header.count("_is_in_range(") == n_signals  # the raw range checks stay
    assert '#include "dg_can.h"' in source and "DG_CAN_CRANK_TOOTH_FRAME_ID (0x80u)" in header
    assert find_floating_point("int x = 1; /* 2.5 */ double y;") == "line 1: 'double'"
    assert find_floating_point('char *s = "1.5"; // 2.0\nint z = 3e2;') == "line 2: '3e2'"
    with pytest.raises(ValueError, match="prefix"):
        generate_c_sources("Bad-Prefix")


def write_c(tmp_path: Path, prefix: str = "dg_can") -> Path:
    header, source = generate_c_sources(prefix)
    (tmp_path / f"{prefix}.h").write_text(header)
    (tmp_path / f"{prefix}.c").write_text(source)
    return tmp_path / f"{prefix}.c"


STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffreestanding"]


@needs_gcc
@pytest.mark.parametrize("extra", [[], ["-Wconversion", "-Wsign-conversion"]], ids=["strict", "conversion"])
def test_generated_c_compiles(tmp_path, extra):
    src = write_c(tmp_path)
    out = subprocess.run([GCC, *STRICT, *extra, "-c", str(src), "-o", str(tmp_path / "dg_can.o")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


@needs_gcc
def test_generated_c_packs_like_python(tmp_path):
    """The C unpacks every sample frame and packs it again to the same bytes and raw values."""
    write_c(tmp_path)
    codec = FrameCodec()
    frames = {name: codec.encode(name, **SAMPLES[name]) for name in SAMPLES}
    body = []
    for name, msg in frames.items():
        m = DB.get_message_by_name(name)
        snake = camel_to_snake_case(name)
        fields = [camel_to_snake_case(s.name) for s in m.signals]
        data = ", ".join(f"0x{b:02x}u" for b in msg.data)
        prints = " ".join(f'printf(" %lld", (long long)v.{f});' for f in fields)
        body.append(f"""    {{
        static const uint8_t in[8] = {{{data}}};
        uint8_t out[8];
        struct dg_can_{snake}_t v;
        int i;
        if (dg_can_{snake}_unpack(&v, in, sizeof in) != 0) return 1;
        if (dg_can_{snake}_pack(out, &v, sizeof out) != 8) return 2;
        printf("{name}");
        for (i = 0; i < 8; i++) printf(" %02x", out[i]);
        {prints}
        printf("\\n");
    }}""")
    (tmp_path / "main.c").write_text('#include <stdio.h>\n#include "dg_can.h"\nint main(void)\n{\n'
                                     + "\n".join(body) + "\n    return 0;\n}\n")
    exe = tmp_path / "check"
    build = subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(tmp_path),
                            str(tmp_path / "main.c"), str(tmp_path / "dg_can.c"), "-o", str(exe)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=10)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert len(lines) == len(frames)
    for line, (name, msg) in zip(lines, frames.items()):
        got = line.split()
        m = DB.get_message_by_name(name)
        assert got[0] == name
        assert bytes(int(b, 16) for b in got[1:9]) == bytes(msg.data)
        raw = m.decode(bytes(msg.data), decode_choices=False, scaling=False)
        assert [int(x) for x in got[9:]] == [raw[s.name] for s in m.signals]


# --- dg_can_map.h: the C's conversions and the Governor table, from the DBC and the registry ---

from codegen.can_c import CAN_FILES, CanMapError, can_files, generate_map_header  # noqa: E402
from candb import DBC_PATH, governor_choices, governor_dbc_text, load_database  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _dbc(tmp_path: Path, text: str) -> object:
    path = tmp_path / f"engine{len(list(tmp_path.glob('*.dbc')))}.dbc"  # load_database caches by path
    path.write_text(text, encoding="utf-8")
    return load_database(path)


def test_the_map_header_carries_the_dbcs_scales_and_the_registrys_laws():
    text = generate_map_header()
    assert text == generate_map_header() and find_floating_point(text) is None
    assert "#define DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT (DG_F_X - 3U)\n" in text  # 0.125 r/min
    assert "#define DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT_MAX 17U\n" in text  # 16000 << 17 < 2^31
    assert "#define DG_CAN_ECU_STATUS_MEASURED_SPEED_FRAC 3U\n" in text
    assert "#define DG_CAN_ECU_STATUS_FUEL_MASS_RAW_PER_MG 100U\n" in text  # 0.01 mg
    assert "#define DG_CAN_ENGINE_SENSORS_BOOST_PRESSURE_PA_PER_RAW 10U\n" in text  # 0.01 kPa
    assert "#define DG_CAN_CRANK_TOOTH_TOOTH_COUNT_MODULO 256U\n" in text  # 8 bits
    assert ("#define DG_CAN_SPEED_REFERENCE_GOVERNOR_LAWS { DG_GOV_DOLMMPC, DG_GOV_PID, "
            "DG_CAN_SPEED_REFERENCE_GOVERNOR_NO_LAW, DG_GOV_PID_GS, DG_GOV_PID_W }\n") in text
    assert set(can_files()) == set(CAN_FILES) == {"dg_can.h", "dg_can.c", "dg_can_map.h"}


def test_the_macros_follow_a_changed_dbc(tmp_path):
    base = DBC_PATH.read_text(encoding="utf-8")
    db = _dbc(tmp_path, base.replace("SG_ TargetSpeed : 16|16@1+ (0.125,0) [0|2000]",
                                      "SG_ TargetSpeed : 16|16@1+ (0.0625,0) [0|2000]"))
    text = generate_map_header(db)
    assert "#define DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT (DG_F_X - 4U)\n" in text
    assert "#define DG_CAN_SPEED_REFERENCE_TARGET_SPEED_TO_X_SHIFT_MAX 16U\n" in text  # 32000 << 16 < 2^31


def test_a_scale_the_c_cannot_use_is_a_codegen_error(tmp_path):
    base = DBC_PATH.read_text(encoding="utf-8")
    db = _dbc(tmp_path, base.replace("(0.125,0) [0|2000] \"r/min\" Ecu", "(0.1,0) [0|2000] \"r/min\" Ecu"))
    with pytest.raises(CanMapError, match=r"SpeedReference\.TargetSpeed has scale 0\.1: .*power of two"):
        generate_map_header(db)
    db = _dbc(tmp_path, base.replace("SG_ BoostPressure : 16|16@1+ (0.01,0)", "SG_ BoostPressure : 16|16@1+ (0.0003,0)"))
    with pytest.raises(CanMapError, match=r"EngineSensors\.BoostPressure has scale 0\.0003: 0\.3 units per raw"):
        generate_map_header(db)
    db = _dbc(tmp_path, base.replace("SG_ EdgeTime : 32|32@1+ (1,0) [0|4294967295] \"us\" Ecu,Bench\n\nBO_ 129",
                                      "SG_ EdgeTime : 32|32@1+ (2,0) [0|4294967295] \"us\" Ecu,Bench\n\nBO_ 129"))
    with pytest.raises(CanMapError, match=r"CrankTooth\.EdgeTime has scale 2 us: the firmware takes it raw"):
        generate_map_header(db)


def test_governor_choices_not_the_registrys_are_a_codegen_error(tmp_path):
    base = DBC_PATH.read_text(encoding="utf-8")
    db = _dbc(tmp_path, base.replace('VAL_ 256 Governor 0 "DOLMMPC" 1 "PID" ', 'VAL_ 256 Governor 0 "PID" 1 "DOLMMPC" '))
    with pytest.raises(CanMapError, match=r"not the registry's on_ecu laws .*run `make generate`"):
        generate_map_header(db)
    # a code the 4-bit signal cannot carry (codes 0 .. 15): the DBC must be widened first
    with pytest.raises(CanMapError, match=r"Governor has 4 bit\(s\), too few for code 16 of LQR; widen"):
        generate_map_header(load_database(), {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W", 16: "LQR"})


def test_a_law_added_in_the_registry_gets_its_table_entry(tmp_path):
    """A law with code 6 on the ECU: the DBC rewritten from the registry, the table maps 6 to its
    DG_GOV_ and refuses the unused values 2 (DOLMPC: not on the ECU) and 5."""
    import dataclasses

    from controllers.registry import CONTROLLERS

    laws = (*CONTROLLERS, dataclasses.replace(CONTROLLERS[0], name="LQR", on_ecu=True, code=6))
    choices = governor_choices(laws)
    assert choices == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W", 6: "LQR"}
    db = _dbc(tmp_path, governor_dbc_text(DBC_PATH.read_text(encoding="utf-8"), choices))
    text = generate_map_header(db, choices)
    assert ("#define DG_CAN_SPEED_REFERENCE_GOVERNOR_LAWS { DG_GOV_DOLMMPC, DG_GOV_PID, "
            "DG_CAN_SPEED_REFERENCE_GOVERNOR_NO_LAW, DG_GOV_PID_GS, DG_GOV_PID_W, "
            "DG_CAN_SPEED_REFERENCE_GOVERNOR_NO_LAW, DG_GOV_LQR }\n") in text
    assert "#define DG_CAN_SPEED_REFERENCE_GOVERNOR_N_VALUES 7U\n" in text


def test_dg_comm_c_reads_the_generated_conversions_not_literal_scales():
    """No DBC scale is restated in the CAN layer: the old literals are gone, the macros are used and
    the law mapping is the generated table."""
    src = (ROOT / "firmware" / "src" / "dg_comm.c").read_text(encoding="utf-8")
    for old in ("(DG_F_X - 3U)", "DG_F_X, 3U)", "* 100LL", "* 10U", "256U", "_PID_CHOICE", "? DG_GOV_PID"):
        assert old not in src, old
    for macro in ("TARGET_SPEED_TO_X_SHIFT", "RAMP_RATE_TO_X_SHIFT", "MEASURED_SPEED_FRAC", "FUEL_MASS_RAW_PER_MG",
                  "OBSERVED_DISTURBANCE_FRAC", "BOOST_PRESSURE_PA_PER_RAW", "SOI_RAW_PER_DEG10",
                  "TDC_ANGLE_RAW_PER_DEG10", "PULSE_WIDTH_RAW_PER_US", "TOOTH_COUNT_MODULO", "GOVERNOR_LAWS",
                  "GOVERNOR_NO_LAW"):
        assert f"DG_CAN_" in src and macro in src, macro
    assert "DG_GOV_" not in src  # no law named by hand: the table is generated from the registry


def test_generate_refuses_a_dbc_behind_the_registry_in_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """A law put on the ECU in the registry but not yet into the DBC (no `make generate`): `dieselgov
    generate` stops with one line naming the signal and the fix, and --out stays untouched."""
    import codegen.can_c as can_c
    from hil.host.build import DESIGN
    from tests.support.cli import one_line, run

    monkeypatch.setattr(can_c, "governor_choices", lambda: {0: "DOLMMPC", 1: "PID", 2: "LQR"})
    out = tmp_path / "generated"
    rc, _stdout, err = run(["generate", "--design", str(DESIGN), "--out", str(out)], capsys)
    one_line(rc, err, "SpeedReference.Governor", "make generate")
    assert not out.exists()
