"""Bad input never reaches a user as a traceback, and never changes anything on disk.

Every case runs the command line (in process through ``hil.cli.app.main``, a few as a subprocess)
and checks: a non-zero exit, exactly one line on stderr that names what is wrong and no
"Traceback", and the same files with the same bytes and times before and after, in the output
folder and in the design in force (``build/design/design.json``, ``build/generated/``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from controllers.config import load_design_params

from controllers.design import LinearModel, PidGains
from controllers.design_file import design_from_json
from hil.cli.app import main
from hil.host.build import DESIGN, GENERATED, ROOT
from tests.support.cli import run
from tests.support.snapshot import snapshot

ENGINE_TOML = ROOT / "plant" / "engine.toml"


# ------------------------------------------------------------------------------ helpers --
def assert_one_line_error(rc: int, err: str, *names: str) -> None:
    assert rc != 0, err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dieselgov"), err
    for name in names:
        assert name in lines[0], f"{name!r} not in {lines[0]!r}"


@pytest.fixture(scope="module")
def design_text() -> str:
    return DESIGN.read_text(encoding="utf-8")


@pytest.fixture
def in_force(design_text):
    """The design in force and its generated C: snapshot before the test, compared by the test;
    restored (bytes and times) afterwards should a broken command have changed them."""
    saved = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in [DESIGN, *GENERATED.iterdir()] if p.is_file()}
    before = snapshot(DESIGN.parent, GENERATED)
    yield before
    for p, (data, mtime) in saved.items():
        if not p.exists() or p.read_bytes() != data:
            p.write_bytes(data)
        os.utime(p, ns=(mtime, mtime))


def unchanged(before_in_force: dict, *others: tuple[dict, Path]) -> None:
    assert snapshot(DESIGN.parent, GENERATED) == before_in_force, "the design in force or build/generated changed"
    for before, root in others:
        assert snapshot(root) == before, f"{root} changed"


def edited(design_text: str, edit) -> str:
    raw = json.loads(design_text)
    edit(raw)
    return json.dumps(raw, indent=2, sort_keys=True) + "\n"


def rebuilt(design_text: str, **changes) -> str:
    """A consistent design file (tables recomputed from the models) with ``changes`` made."""
    return dataclasses.replace(design_from_json(design_text), **changes).to_json()


# ------------------------------------------------------------- design files `generate` refuses --
def _set(path: str, value):
    """An edit that sets the JSON path ``a.b[1].c`` to ``value``."""
    def edit(raw):
        keys = path.replace("[", ".").replace("]", "").split(".")
        node = raw
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        node[int(last) if last.isdigit() else last] = value
    return edit


def _scale(path: str, factor: float):
    def edit(raw):
        keys = path.replace("[", ".").replace("]", "").split(".")
        node = raw
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = int(keys[-1]) if keys[-1].isdigit() else keys[-1]
        node[last] = node[last] * factor
    return edit


BAD_DESIGNS = {
    # name: (edit of the raw JSON, what the one-line error must name)
    "nan_linear_B": (_set("linear[1].B", float("nan")), ["linear[1].B", "finite"]),
    "inf_linear_C": (_set("linear[2].C", float("inf")), ["linear[2].C", "finite"]),
    "nan_nonlinear_A0": (_set("nonlinear.A0", float("nan")), ["nonlinear.A0", "finite"]),
    "nan_in_a_table": (_set("gain_tables[2].S_u[4][1]", float("nan")), ["gain_tables[2].S_u[4][1]", "finite"]),
    "string_gain": (_set("pid.kp", "1.3"), ["pid.kp", "number"]),
    "negative_ti": (_set("pid.ti_s", -0.4), ["pid.ti_s", "(0, inf)"]),
    "zero_ti": (_set("pid.ti_s", 0.0), ["pid.ti_s", "(0, inf)"]),
    "negative_kp": (_set("pid.kp", -1.0), ["pid.kp", "(0, inf)"]),
    "derivative_the_firmware_lacks": (_set("pid.td_s", 0.1), ["pid.td_s", "PI"]),
    "positive_B": (_set("linear[0].B", 0.3), ["linear[0].B", "< 0"]),
    "unstable_one_step_model": (_set("linear[0].B", -45.0), ["linear[0].B", "(-30, 0)"]),
    "teeth_7": (_set("engine.teeth", 7), ["engine.teeth", "0.1 deg"]),
    "teeth_16": (_set("engine.teeth", 16), ["engine.teeth", "120 deg"]),
    "teeth_36_not_this_engine": (lambda raw: raw["engine"].update(teeth=36, first_tooth_deg=80.0),
                                 ["engine.teeth", "sensors.teeth"]),
    "missing_3_not_this_engine": (_set("engine.missing_teeth", 3), ["engine.missing_teeth", "sensors.missing_teeth"]),
    "teeth_not_an_integer": (_set("engine.teeth", 60.5), ["engine.teeth", "integer"]),
    "first_tooth_off_the_control_points": (_set("engine.first_tooth_deg", 78.5), ["engine.first_tooth_deg"]),
    "first_tooth_between_tenths": (_set("engine.first_tooth_deg", 78.04), ["engine.first_tooth_deg", "0.1 deg"]),
    # revolution 1 (the one the cam marks) runs from first_tooth_deg + 360 to first_tooth_deg + 720 (mod 720);
    # its gap, at 60-2 and 78 deg, from 60 to 78 deg
    "cam_edge_in_the_gap": (_set("engine.cam_edge_deg", 70.0), ["engine.cam_edge_deg", "gap"]),
    "cam_edge_in_revolution_0": (_set("engine.cam_edge_deg", 200.0), ["engine.cam_edge_deg", "revolution 1"]),
    "five_cylinders": (_set("engine.cylinders", 5), ["engine.cylinders"]),
    "firing_order": (_set("engine.firing_order", [1, 5, 3, 6, 2, 2]), ["engine.firing_order", "permutation"]),
    "unknown_engine_fact": (_set("engine.teeth_count", 60), ["engine", "teeth_count"]),
    "edited_gain_row": (_scale("gain_tables[0].k[2]", 1.01), ["gain_tables[0].k", "largest difference"]),
    "edited_S_u": (_scale("gain_tables[3].S_u[5][0]", 2.0), ["gain_tables[3].S_u", "largest difference"]),
    "edited_folded_scalar": (_scale("gain_tables[1].k_dd", 0.5), ["gain_tables[1].k_dd", "largest difference"]),
    "edited_table_model": (_scale("gain_tables[1].B", 1.1), ["gain_tables[1].B", "linear[1].B"]),
    "short_gain_row": (lambda raw: raw["gain_tables"][0]["k"].pop(),
                       ["gain_tables[0].k", f"expected {load_design_params().prediction_horizon} numbers"]),
    "one_table_too_few": (lambda raw: raw["gain_tables"].pop(), ["gain_tables", "4"]),
    "wrong_switch_point": (_set("switch_points_rpm[1]", 1000.0), ["switch_points_rpm[1]", "1050"]),
    "linear_speed_not_the_reference": (_set("linear[1].speed_rpm", 905.0), ["linear[1].speed_rpm", "900"]),
    "unknown_top_level_key": (_set("gains", {}), ["gains"]),
    "u_max_above_the_injector_limit": (_set("engine.fuel_max_mg", 300.0), ["engine.fuel_max_mg"]),
    "params_out_of_range": (_set("params.mpc.gamma_u", -1.0), ["mpc.gamma_u"]),
    "fit_with_nan": (_set("fits.nonlinear.r_squared", float("nan")), ["fits.nonlinear.r_squared", "finite"]),
}


@pytest.mark.parametrize("case", sorted(BAD_DESIGNS))
def test_generate_refuses_a_bad_design_file_by_its_json_path_and_changes_nothing(case, design_text, in_force,
                                                                                 tmp_path, capsys):
    edit, names = BAD_DESIGNS[case]
    bad = tmp_path / "design.json"
    bad.write_text(edited(design_text, edit), encoding="utf-8")
    out = tmp_path / "generated"
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--design", str(bad), "--out", str(out)], capsys)
    assert_one_line_error(rc, err, "dieselgov generate: error:", *names)
    unchanged(in_force, (before, tmp_path))
    assert not out.exists()


def test_a_model_gain_so_small_that_the_600_table_quantises_to_zero_is_refused(design_text, in_force, tmp_path,
                                                                              capsys):
    d = design_from_json(design_text)
    tiny = (LinearModel(600.0, d.linear[0].b, 1e-9),) + d.linear[1:]
    bad = tmp_path / "design.json"
    bad.write_text(rebuilt(design_text, linear=tiny), encoding="utf-8")  # tables consistent with the models
    out = tmp_path / "generated"
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--design", str(bad), "--out", str(out)], capsys)
    assert_one_line_error(rc, err, "600 r/min", "quantises to", "linear[0].C")
    unchanged(in_force, (before, tmp_path))


def test_a_pid_gain_that_quantises_to_zero_is_refused(design_text, in_force, tmp_path, capsys):
    d = design_from_json(design_text)
    bad = tmp_path / "design.json"
    bad.write_text(rebuilt(design_text, pid=PidGains(d.pid.kp, 1e12, 0.0, d.pid.tf_s)), encoding="utf-8")
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--design", str(bad), "--out", str(tmp_path / "generated")], capsys)
    assert_one_line_error(rc, err, "pid.ti_s", "quantises to 0")
    unchanged(in_force, (before, tmp_path))


def test_an_existing_design_file_that_is_not_json_is_one_line(in_force, tmp_path, capsys):
    bad = tmp_path / "design.json"
    bad.write_text("{not json", encoding="utf-8")
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--design", str(bad), "--out", str(tmp_path / "g")], capsys)
    assert_one_line_error(rc, err, "not a JSON design file")
    unchanged(in_force, (before, tmp_path))


# ------------------------------------------------ what `generate` writes, and where it writes it --
def test_an_accepted_design_never_replaces_the_design_in_force(design_text, in_force, tmp_path, capsys):
    other = tmp_path / "other.json"
    d = design_from_json(design_text)
    pid = PidGains(d.pid.kp * 0.8, d.pid.ti_s, 0.0, d.pid.tf_s)  # a different, valid design
    other.write_text(rebuilt(design_text, pid=pid), encoding="utf-8")
    out = tmp_path / "generated"
    rc, stdout, err = run(["generate", "--design", str(other), "--out", str(out)], capsys)
    assert rc == 0, err
    unchanged(in_force)
    assert sorted(p.name for p in out.iterdir()) == ["dg_can.c", "dg_can.h", "dg_can_map.h", "dg_context.json",
                                                     "dg_formats.h", "dg_laws.c", "dg_laws.h", "dg_tables.c",
                                                     "dg_tables.h"]  # the CAN code and the laws too: all of --out
    assert "copied" not in stdout
    assert json.loads((out / "dg_context.json").read_text())["cal"]["pid_kp"] != \
        json.loads((GENERATED / "dg_context.json").read_text())["cal"]["pid_kp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["generated", "other.json"]  # nothing else, no temp files


def test_generate_reads_the_engine_file_it_is_given(design_text, in_force, tmp_path, capsys):
    """A 36-tooth wheel is refused against the packaged 60-2 engine, accepted with an engine file
    that has it (and control points on its teeth)."""
    text = edited(design_text, lambda raw: raw["engine"].update(teeth=36, first_tooth_deg=80.0))
    design = tmp_path / "design.json"
    design.write_text(text, encoding="utf-8")
    rc, _, err = run(["generate", "--design", str(design), "--out", str(tmp_path / "a")], capsys)
    assert_one_line_error(rc, err, "engine.teeth", "sensors.teeth")
    engine = tmp_path / "engine.toml"
    engine.write_text(ENGINE_TOML.read_text().replace("teeth = 60 ", "teeth = 36 ")
                      .replace("first_tooth_deg = 78.0", "first_tooth_deg = 80.0"), encoding="utf-8")
    rc, _, err = run(["generate", "--design", str(design), "--params", str(engine), "--out", str(tmp_path / "b")],
                     capsys)
    assert rc == 0, err
    crank = json.loads((tmp_path / "b" / "dg_context.json").read_text())["cal"]["crank"]
    assert crank["teeth"] == 36 and crank["first_tooth_deg10"] == 800
    unchanged(in_force)


def test_generate_reads_the_gain_tables_of_the_design_file(design_text):
    """The tables in the file are what codegen quantises: a gain nudged inside the stated
    tolerance across a rounding boundary is accepted, and the C carries the file's rounding."""
    from codegen.generate import build_context
    from controllers.design import TABLE_RTOL

    raw = json.loads(design_text)
    fk = build_context(design_from_json(design_text), design_text=design_text)["formats"]["K"]["frac"]
    best = None
    for i, t in enumerate(raw["gain_tables"]):
        tol = TABLE_RTOL * max(abs(v) for v in t["k"])
        for j, v in enumerate(t["k"]):
            room = 0.5 - abs(v * 2**fk - round(v * 2**fk))  # LSBs to the next rounding boundary
            if room * 2.0**-fk < 0.9 * tol and (best is None or room < best[0]):
                best = (room, i, j, tol)
    assert best is not None, "no gain close enough to a rounding boundary"
    _, i, j, tol = best
    v = raw["gain_tables"][i]["k"][j]
    r = round(v * 2**fk)
    direction = 1 if v * 2**fk >= r else -1
    raw["gain_tables"][i]["k"][j] = v + direction * 0.9 * tol
    text = json.dumps(raw)
    d = design_from_json(text)  # inside the tolerance: accepted
    assert d.gain_tables()[i].k[j] == raw["gain_tables"][i]["k"][j] != d.model_tables()[i].k[j]
    assert round(d.model_tables()[i].k[j] * 2**fk) == r
    assert build_context(d, design_text=text)["tables"][i]["k"][j] == r + direction


# --------------------------------------------------------- arguments the parser must refuse --
BAD_ARGS = [
    (["identify", "--seed", "-1"], "argument --seed"),
    (["identify", "--seed", str(2**32)], "argument --seed"),
    (["demo", "--seed", "x"], "argument --seed"),
    (["report", "--seed", "1.5"], "argument --seed"),
    (["sil", "--seed", "-1"], "argument --seed"),
    (["plant", "--seed", "-7"], "argument --seed"),
    (["sil", "--silence", "5", "3"], "argument --silence"),
    (["sil", "--silence", "-1", "3"], "argument --silence"),
    (["sil", "--silence", "1", "inf"], "argument --silence"),
    (["sil", "--missing-tooth-every", "-3"], "argument --missing-tooth-every"),
    (["sil", "--extra-tooth-every", "-1"], "argument --extra-tooth-every"),
    (["sil", "--latency-ms", "inf"], "argument --latency-ms"),
    (["sil", "--latency-ms", "-2"], "argument --latency-ms"),
    (["sil", "--jitter-ms", "-1"], "argument --jitter-ms"),
    (["sil", "--loss", "nan"], "argument --loss"),
    (["sil", "--loss", "1"], "argument --loss"),
    (["sil", "--corrupt", "-0.1"], "argument --corrupt"),
    (["sil", "--command-delay-ms", "nan"], "argument --command-delay-ms"),
    (["sil", "--timer-us", "0"], "argument --timer-us"),
    (["plant", "--wait-ms", "0"], "argument --wait-ms"),
    (["ecu", "--seconds", "-1"], "argument --seconds"),
    (["bench", "--seconds", "inf"], "argument --seconds"),
    (["bench", "--repeats", "0"], "argument --repeats"),
    (["bench", "--resolution", "-1"], "argument --resolution"),
    (["budget", "--share", "0"], "argument --share"),
    (["budget", "--share", "1.5"], "argument --share"),
    (["budget", "--goal-cycles", "nan"], "argument --goal-cycles"),
    (["budget", "--faults", "bogus"], "argument --faults: unknown or empty fault runs ['bogus']"),
]


@pytest.mark.parametrize("argv,says", BAD_ARGS, ids=[" ".join(a) for a, _ in BAD_ARGS])
def test_a_bad_argument_is_argparses_one_line_error(argv, says, in_force, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a command that ran anyway would write its default build/ here
    before = snapshot(tmp_path)
    rc, _, err = run(argv, capsys)
    assert rc == 2
    assert_one_line_error(rc, err, f"dieselgov {argv[0]}: error: {says}")
    unchanged(in_force, (before, tmp_path))


@pytest.mark.parametrize("verb", ["generate", "demo", "report", "sil", "plant", "budget"])
def test_out_naming_an_existing_file_is_refused(verb, in_force, tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("mine\n")
    before = snapshot(tmp_path)
    rc, _, err = run([verb, "--out", str(target)], capsys)
    assert rc == 2
    assert_one_line_error(rc, err, f"dieselgov {verb}: error: argument --out", str(target))
    unchanged(in_force, (before, tmp_path))


def test_out_below_an_existing_file_is_refused(in_force, tmp_path, capsys):
    (tmp_path / "taken").write_text("mine\n")
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--out", str(tmp_path / "taken" / "gen")], capsys)
    assert_one_line_error(rc, err, "argument --out")
    unchanged(in_force, (before, tmp_path))


@pytest.mark.parametrize("verb", ["generate", "report", "bench", "budget"])
def test_design_naming_a_folder_is_refused(verb, in_force, tmp_path, capsys):
    before = snapshot(tmp_path)
    rc, _, err = run([verb, "--design", str(tmp_path), "--out", str(tmp_path / "out")] if verb != "bench"
                     else [verb, "--design", str(tmp_path)], capsys)
    assert rc == 2
    assert_one_line_error(rc, err, f"dieselgov {verb}: error: argument --design", "folder")
    unchanged(in_force, (before, tmp_path))


def test_generate_without_a_design_file_says_how_to_make_one_and_writes_nothing(in_force, tmp_path, capsys):
    before = snapshot(tmp_path)
    rc, _, err = run(["generate", "--design", str(tmp_path / "none.json"), "--out", str(tmp_path / "g")], capsys)
    assert_one_line_error(rc, err, "argument --design", "none.json", "dieselgov identify")
    unchanged(in_force, (before, tmp_path))


def test_identify_out_naming_a_folder_is_refused_before_identifying(in_force, tmp_path, capsys):
    (tmp_path / "folder").mkdir()
    before = snapshot(tmp_path)
    rc, out, err = run(["identify", "--out", str(tmp_path / "folder")], capsys)
    assert rc == 2 and out == ""
    assert_one_line_error(rc, err, "dieselgov identify: error: argument --out", "folder")
    unchanged(in_force, (before, tmp_path))


# ------------------------------------------------------------------- main()'s last resort --
def test_an_unexpected_exception_is_one_line_naming_its_type(monkeypatch, tmp_path, capsys):
    import hil.cli.app as cli

    def boom(args):
        raise RuntimeError("the flux capacitor\nis gone")

    monkeypatch.setitem(cli.COMMANDS, "scenarios", boom)
    monkeypatch.delenv("DIESELGOV_TRACEBACK", raising=False)
    rc, _, err = run(["scenarios"], capsys)
    assert_one_line_error(rc, err, "dieselgov scenarios: internal error: RuntimeError: the flux capacitor",
                          "DIESELGOV_TRACEBACK=1")
    monkeypatch.setenv("DIESELGOV_TRACEBACK", "1")
    with pytest.raises(RuntimeError, match="flux"):
        main(["scenarios"])


def test_an_os_error_is_one_line_naming_the_file(monkeypatch, capsys):
    import hil.cli.app as cli

    def denied(args):
        raise PermissionError(13, "Permission denied", "/nowhere/x.json")

    monkeypatch.setitem(cli.COMMANDS, "scenarios", denied)
    rc, _, err = run(["scenarios"], capsys)
    assert rc == 2
    assert_one_line_error(rc, err, "dieselgov scenarios: error:", "Permission denied", "/nowhere/x.json")


def test_keyboard_interrupt_exits_130(monkeypatch, capsys):
    import hil.cli.app as cli

    def stop(args):
        raise KeyboardInterrupt

    monkeypatch.setitem(cli.COMMANDS, "scenarios", stop)
    rc, _, err = run(["scenarios"], capsys)
    assert rc == 130 and err.strip() == "dieselgov scenarios: interrupted"


# ----------------------------------------------------------------- a few, as a user runs them --
@pytest.mark.parametrize("argv,says", [
    (["sil", "--loss", "nan"], "dieselgov sil: error: argument --loss"),
    (["identify", "--seed", "-1"], "dieselgov identify: error: argument --seed"),
    (["generate", "--design", "."], "dieselgov generate: error: argument --design"),
])
def test_as_a_subprocess(argv, says, in_force, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("DIESELGOV_TRACEBACK", None)
    before = snapshot(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "hil.cli", *argv], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert_one_line_error(proc.returncode, proc.stderr, says)
    assert proc.returncode == 2
    unchanged(in_force, (before, tmp_path))


def test_budget_of_a_folder_not_generated_from_the_design_says_how_to_make_it(in_force, tmp_path, capsys):
    """budget --generated: a folder that is not the design's generated C is refused before anything is
    built, naming the command that makes it, and nothing is written."""
    (tmp_path / "gen").mkdir()
    before = snapshot(tmp_path)
    rc, _, err = run(["budget", "--generated", str(tmp_path / "gen"), "--scenarios", "steady", "--faults", "none",
                      "--out", str(tmp_path / "out")], capsys)
    assert rc == 2
    assert_one_line_error(rc, err, "dieselgov budget: error: --generated", "dieselgov generate --design")
    unchanged(in_force, (before, tmp_path))
