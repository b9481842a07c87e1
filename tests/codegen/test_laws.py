"""The firmware half of a governor law from its registry entry (codegen/laws.py): the DG_GOV_<NAME>
codes and the dispatch table rendered from controllers/registry.py, a law the firmware cannot
dispatch refused in one line naming what is missing, and a declared but undefined step function a
link error naming it."""

import dataclasses
import os
import re
import shutil
import subprocess

import pytest

from codegen.artifacts import C_SOURCES, check_generated, GeneratedError
from codegen.laws import FIRMWARE_SRC, LAW_FILES, LawError, firmware_laws, law_codes, render_laws
from controllers import registry
from controllers.registry import CONTROLLERS, ControllerSpec
from hil.host.build import FIRMWARE, GENERATED, load, secret_header


def one_line(exc, *names):
    text = str(exc.value)
    assert "\n" not in text, text
    for name in names:
        assert name in text, text
    return text


def test_the_codes_and_the_table_are_the_registrys():
    files = render_laws()
    assert tuple(files) == LAW_FILES
    for c in CONTROLLERS:
        macro = "DG_GOV_" + c.name.replace("-", "_")
        if c.in_firmware:
            assert f"#define {macro} {c.code}U" in files["dg_laws.h"]
        else:
            assert macro not in files["dg_laws.h"] and macro not in files["dg_laws.c"]
    rows = re.findall(r"^    \{(dg_law_\w+_step), (DG_LAW_OBSERVER_\w+)\},?  /\* (DG_GOV_\w+): ", files["dg_laws.c"],
                      flags=re.M)
    by_code = sorted((c for c in CONTROLLERS if c.in_firmware), key=lambda c: c.code)
    assert [r[2] for r in rows] == ["DG_GOV_" + c.name.replace("-", "_") for c in by_code]
    assert dict((r[2], r[1]) for r in rows) == {
        "DG_GOV_DOLMMPC": "DG_LAW_OBSERVER_TABLE", "DG_GOV_DOLMPC": "DG_LAW_OBSERVER_SCHEDULED",
        "DG_GOV_PID": "DG_LAW_OBSERVER_NONE", "DG_GOV_PID_GS": "DG_LAW_OBSERVER_NONE",
        "DG_GOV_PID_W": "DG_LAW_OBSERVER_NONE"}
    assert render_laws() == files  # the same registry, the same bytes
    lib = load("release").lib  # and the host build compiled what was rendered
    assert lib.DG_GOV_N_LAWS == len(by_code) and lib.DG_GOV_DEFAULT == lib.DG_GOV_DOLMMPC
    assert law_codes() == [(c.code, c.name.replace("-", "_")) for c in by_code]


def _with(*extra, drop=()):
    return tuple(c for c in CONTROLLERS if c.name not in drop) + tuple(extra)


def test_a_firmware_law_without_a_step_function_is_refused_naming_it():
    law = ControllerSpec("PID-X", CONTROLLERS[0].factory, in_firmware=True, on_ecu=False, code=5)
    with pytest.raises(LawError) as exc:
        render_laws(_with(law))
    one_line(exc, "PID-X", "dg_law_pid_x_step", "firmware/src/dg_law_pid_x.h", "in_firmware=False")


@pytest.mark.parametrize("change, words", [
    (dict(code=None), ["DOLMPC", "no integer code"]),
    (dict(code=3), ["share code 3", "DOLMPC", "PID-GS"]),
    (dict(code=7), ["[0, 1, 3, 4, 7]", "0 .. 4"]),
    (dict(observer="kalman"), ["DOLMPC", "observer 'kalman'", "'table'"]),
])
def test_codes_and_observer_models_the_table_cannot_take_are_refused(change, words):
    dolmpc = dataclasses.replace(registry.spec("DOLMPC"), **change)
    with pytest.raises(LawError) as exc:
        firmware_laws(_with(dolmpc, drop=("DOLMPC",)))
    one_line(exc, *words)


def test_a_stale_laws_file_is_refused_by_the_build_check(tmp_path):
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    (out / "dg_laws.h").write_text((out / "dg_laws.h").read_text().replace("DG_GOV_PID 1U", "DG_GOV_PID 5U"))
    with pytest.raises(GeneratedError) as exc:
        check_generated(out)
    one_line(exc, "dg_laws.h", "controllers/registry.py", "make generate")


def test_a_declared_step_the_firmware_does_not_define_is_a_link_error_naming_it(tmp_path):
    """A law whose header declares its step and no unit defines it: the firmware does not link, and the
    linker names the missing dg_law_<name>_step (nothing else is missing)."""
    src = tmp_path / "src"
    shutil.copytree(FIRMWARE_SRC, src)
    (src / "dg_law_pid_x.h").write_text(
        '#include "dg_law.h"\nint32_t dg_law_pid_x_step(dg_gov_t *g, const dg_law_in_t *s);\n')
    law = ControllerSpec("PID-X", CONTROLLERS[0].factory, in_firmware=True, on_ecu=False, code=5)
    gen = tmp_path / "gen"
    shutil.copytree(GENERATED, gen)
    for name, text in render_laws(_with(law), src).items():
        (gen / name).write_text(text)
    main_c = tmp_path / "main.c"
    main_c.write_text("int main(void) { return 0; }\n")
    cc = os.environ.get("CC", "gcc")
    proc = subprocess.run([cc, "-std=c99", "-O1", f"-I{FIRMWARE / 'include'}", f"-I{src}", f"-I{gen}",
                           f"-I{secret_header().parent}", str(main_c), *map(str, sorted(src.glob("*.c"))),
                           *[str(gen / n) for n in C_SOURCES], "-o", str(tmp_path / "a.out")],
                          capture_output=True, text=True)
    assert proc.returncode != 0
    missing = set(re.findall(r"undefined reference to [`'](\w+)'", proc.stderr))
    assert missing == {"dg_law_pid_x_step"}, proc.stderr
