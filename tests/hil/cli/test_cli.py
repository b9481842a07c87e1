"""The command line: verbs, outputs and error messages."""

import json

import pytest

from hil.cli.app import main


def test_help_lists_the_verbs(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for verb in ("demo", "identify", "report", "bench", "params", "scenarios"):
        assert verb in out


def test_bad_parameter_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "engine.toml"
    bad.write_text("[rated]\npower_w = 'lots'\n")
    assert main(["params", "--file", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "dieselgov params: error:" in err and str(bad) in err


def test_missing_parameter_file(tmp_path, capsys):
    assert main(["params", "--file", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read engine parameter file" in capsys.readouterr().err


def test_scenarios_and_params(capsys):
    assert main(["scenarios"]) == 0
    assert "load_step" in capsys.readouterr().out
    assert main(["params"]) == 0
    assert "14.00 L" in capsys.readouterr().out


def test_identify_is_deterministic_and_report_writes_its_files(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["identify", "--out", str(a)]) == 0
    assert main(["identify", "--out", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert json.loads(a.read_text())["format"] == "dieselgov-design/1"
    out = tmp_path / "report"
    assert main(["report", "--design", str(a), "--out", str(out), "--controllers", "PID,DOLMMPC",
                 "--scenarios", "first_loading"]) == 0
    md = (out / "metrics.md").read_text()
    assert "| DOLMMPC | first_loading |" in md and "| PID | first_loading |" in md
    assert (out / "metrics.csv").read_text().count("\n") == 3
    assert (out / "fig11_multiple_conditions.png").stat().st_size > 10_000
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_report_refuses_unknown_choices(tmp_path, capsys):
    assert main(["report", "--out", str(tmp_path), "--controllers", "LQR"]) == 2
    assert "LQR" in capsys.readouterr().err


def test_report_refuses_a_broken_design_file(tmp_path, capsys):
    bad = tmp_path / "design.json"
    bad.write_text("{not json")
    assert main(["report", "--design", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "not a JSON design file" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_sil_verb_writes_metrics_figures_and_logs(tmp_path, capsys):
    out = tmp_path / "sil"
    assert main(["sil", "--scenarios", "first_loading", "--controllers", "DOLMMPC", "--out", str(out)]) == 0
    assert (out / "DOLMMPC_first_loading.blf").stat().st_size > 1000
    assert (out / "DOLMMPC_first_loading_trace.csv").read_text().count("\n") > 100
    md = (out / "metrics.md").read_text()
    assert "| DOLMMPC-SIL | first_loading |" in md and "deadline misses" in md
    assert not list(out.glob(".*"))
    # the MDF4 trace beside the CSV and the MF4 bus log beside the BLF, each as long as its twin
    from hil.canbus import read_log
    from hil.canbus.mf4 import decode_bus_log
    from hil.mdf import read_trace_mdf

    rows = (out / "DOLMMPC_first_loading_trace.csv").read_text().count("\n") - 1
    assert read_trace_mdf(out / "DOLMMPC_first_loading_trace.mf4")["speed_rpm"].values.size == rows
    frames = sum(1 for d in read_log(out / "DOLMMPC_first_loading.blf") if d.name == "InjectorCommand")
    assert decode_bus_log(out / "DOLMMPC_first_loading.mf4")["InjectorCommand.Cylinder"].values.size == frames
    printed = capsys.readouterr().out
    assert f"wrote 1 trace: {out}/<governor>_<scenario>_trace.csv, _trace.mf4\n" in printed
    assert f"wrote 1 bus log: {out}/<governor>_<scenario>.blf, .mf4\n" in printed


def test_socketcan_verbs_fail_with_the_way_out(capsys):
    from hil.sil import SilError, open_bus

    try:
        open_bus("socketcan", "vcan0").shutdown()
        pytest.skip("SocketCAN is available here")
    except SilError:
        pass
    assert main(["plant", "--scenario", "steady"]) == 2
    err = capsys.readouterr().err
    assert "vcan0" in err and "--interface virtual" in err


def test_budget_without_a_design_file_says_which_file_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "budget"
    rc = main(["budget", "--scenarios", "steady", "--design", str(tmp_path / "none.json"), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "none.json" in err and "make identify" in err
    assert not out.exists()


@pytest.mark.parametrize("table,says", [("[cycles]\ninteger = 1\n", "must give cycles for exactly"),
                                        ("not toml", "timing table"),
                                        (None, "timing table")])
def test_budget_with_a_bad_timing_table_says_what_is_wrong_and_writes_nothing(tmp_path, capsys, table, says):
    from hil.budget import load_timing

    path = tmp_path / "timing.toml"
    if table is not None:
        path.write_text(table)
    out = tmp_path / "budget"
    design = tmp_path / "design.json"
    design.write_text("{}")
    rc = main(["budget", "--scenarios", "steady", "--timing", str(path), "--design", str(design), "--out", str(out)])
    assert rc == 2 and says in capsys.readouterr().err and not out.exists()
    negative = tmp_path / "neg.toml"
    negative.write_text("[cycles]\n" + "".join(f"{k} = {-1 if k == 'load' else v}\n" for k, v in load_timing().items()))
    rc = main(["budget", "--scenarios", "steady", "--timing", str(negative), "--design", str(design), "--out", str(out)])
    assert rc == 2 and "load must be whole cycles" in capsys.readouterr().err and not out.exists()
    # a [memory] section is checked as early: a wrong one is refused before any run
    bad_memory = tmp_path / "mem.toml"
    bad_memory.write_text("[cycles]\n" + "".join(f"{k} = {v}\n" for k, v in load_timing().items())
                          + "[memory]\nicache_bytes = 8192\n")
    rc = main(["budget", "--scenarios", "steady", "--timing", str(bad_memory), "--design", str(design), "--out", str(out)])
    assert rc == 2 and "[memory]: missing" in capsys.readouterr().err and not out.exists()
