"""What a bench command leaves behind: output folders replaced as a whole, files with the umask's
permissions, and an exit status that says whether every run passed its verdict."""

import os
import stat
import threading
import time

import can
import pytest

import hil.files
from hil.cli.app import main
from hil.files import output_folder, write_text

SIL = ["sil", "--scenarios", "steady", "--controllers", "DOLMMPC", "--log", "none"]


@pytest.fixture
def umask():
    """Run under a given umask, restored after."""
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "design.json"
    assert main(["identify", "--out", str(path)]) == 0
    return path


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def beside(folder):
    """Entries next to ``folder`` other than it (temporary folders left behind)."""
    return sorted(p.name for p in folder.parent.iterdir() if p != folder)


# ---------------------------------------------------------------------------- files --
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_files_and_folders_get_the_umask_permissions(tmp_path, umask, mask):
    umask(mask)
    p = write_text(tmp_path / "a" / "x.txt", "x")
    assert mode(p) == 0o666 & ~mask
    with output_folder(tmp_path / "out") as tmp:
        write_text(tmp / "m.md", "m")
        (tmp / "plain.txt").write_text("p")
    assert mode(tmp_path / "out") == 0o777 & ~mask
    assert mode(tmp_path / "out" / "m.md") == mode(tmp_path / "out" / "plain.txt") == 0o666 & ~mask


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_an_output_folder_is_replaced_as_a_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(hil.files, "_RENAMEAT2", None)
    out = tmp_path / "sil"
    out.mkdir()
    for name in ("metrics.md", "PID_start_trace.csv", "fig3_demo.png"):
        (out / name).write_text(f"old {name}")
    (out / "notes").mkdir()
    (out / "notes" / "n.txt").write_text("mine")
    with output_folder(out, owns=("metrics.*", "PID_*", "DOLMMPC_*")) as tmp:
        assert tmp.parent == out.parent and tmp != out
        write_text(tmp / "metrics.md", "new")
        write_text(tmp / "DOLMMPC_steady_trace.csv", "new trace")
    # the run's old results are gone (no PID trace of an earlier run beside the new metrics); what it
    # does not own (another command's figure, a user's notes) is kept
    assert tree(out) == {"metrics.md": b"new", "DOLMMPC_steady_trace.csv": b"new trace",
                         "fig3_demo.png": b"old fig3_demo.png", "notes/n.txt": b"mine"}
    assert beside(out) == []


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_an_interrupted_run_leaves_the_old_folder_intact(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(hil.files, "_RENAMEAT2", None)
    out = tmp_path / "sil"
    out.mkdir()
    (out / "metrics.md").write_text("old")
    (out / "DOLMMPC_steady_trace.csv").write_text("old trace")
    before = tree(out)
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out) as tmp:
            write_text(tmp / "DOLMMPC_steady_trace.csv", "new")
            raise KeyboardInterrupt
    assert tree(out) == before and beside(out) == []


def test_an_interrupted_sil_command_leaves_the_old_results_intact(tmp_path, monkeypatch):
    """The reported case: interrupted while writing metrics.md, after the new traces were written.

    What was written before the interrupt is read from the new folder at that moment: a list of the
    writes that went through a patched ``hil.files.write_atomic`` depended on whether the module
    writing the MDF4 trace had bound it before the patch (imported by an earlier test) or after
    (this test alone), so the test passed in the suite and failed on its own."""
    out = tmp_path / "sil"
    out.mkdir()
    (out / "metrics.md").write_text("old metrics")
    (out / "DOLMMPC_first_loading_trace.csv").write_text("old trace")
    before = tree(out)
    real = hil.files.write_atomic
    seen = {}

    def interrupted(path, write):
        if path.name == "metrics.md":
            seen["folder"] = path.parent
            seen["names"] = sorted(p.name for p in path.parent.iterdir())
            raise KeyboardInterrupt
        return real(path, write)

    monkeypatch.setattr(hil.files, "write_atomic", interrupted)
    assert main(SIL + ["--out", str(out)]) == 130
    # the new traces were written, into the new folder beside --out ...
    assert seen["folder"].parent == out.parent and seen["folder"] != out
    assert seen["names"] == ["DOLMMPC_steady_trace.csv", "DOLMMPC_steady_trace.mf4"]
    assert tree(out) == before and beside(out) == []  # ... and the old results are as they were


def test_a_report_keeps_the_demo_figures_beside_it(tmp_path, design):
    out = tmp_path / "report"
    out.mkdir()
    (out / "fig3_compound_torque.png").write_bytes(b"demo")
    (out / "fig9_all_conditions.png").write_bytes(b"old study")
    assert main(["report", "--design", str(design), "--out", str(out), "--controllers", "PID",
                 "--scenarios", "steady"]) == 0
    assert (out / "fig3_compound_torque.png").read_bytes() == b"demo"
    assert (out / "fig9_all_conditions.png").read_bytes() != b"old study"
    md = (out / "metrics.md").read_text()
    assert "| verdict | passed (expected) |" in md and "| PID | steady | governed | yes (governed) |" in md


# ---------------------------------------------------------------------- exit status --
@pytest.mark.parametrize("args,cause", [(["--cam-loss"], "never fuelled"), (["--latency-ms", "1000"], "never fuelled"),
                                        (["--silence", "0", "100"], "never fuelled")])
def test_sil_exits_nonzero_when_a_run_loses_control(tmp_path, capsys, args, cause):
    """Total loss of control is no success: the run is lost and the command exits 1, naming it
    (a dead cam, every command 1 s late, or the plant's frames never on the bus)."""
    out = tmp_path / "sil"
    assert main(SIL + ["--out", str(out)] + args) == 1
    err = capsys.readouterr().err
    assert "1 of 1 runs failed their verdict" in err and "DOLMMPC-SIL / steady: lost:" in err and cause in err
    md = (out / "metrics.md").read_text()
    assert f"| DOLMMPC-SIL | steady | lost: {cause}" in md and "| NO (degraded) |" in md


@pytest.mark.parametrize("expect,rc", [("lost:never fuelled", 0), ("lost:never fuelled,stalled", 0), ("lost", 0),
                                       ("lost:node died", 1), ("degraded", 1), ("governed", 1)])
def test_sil_expect_documents_an_expected_failure(tmp_path, capsys, expect, rc):
    assert main(SIL + ["--out", str(tmp_path / "sil"), "--cam-loss", "--expect", expect]) == rc
    md = (tmp_path / "sil" / "metrics.md").read_text()
    assert f"| {'yes' if rc == 0 else 'NO'} ({expect}) |" in md


def test_sil_expected_failure_that_governs_fails(tmp_path, capsys):
    assert main(SIL + ["--out", str(tmp_path / "sil"), "--expect", "lost:never fuelled"]) == 1
    assert "steady: governed" in capsys.readouterr().err


def _exit_code(argv) -> int:
    """main()'s return value, or the code of argparse's exit on a refused argument."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_sil_refuses_a_bad_expectation_or_effect(tmp_path, capsys):
    assert _exit_code(SIL + ["--out", str(tmp_path / "a"), "--expect", "lost:exploded"]) == 2
    assert "unknown cause 'exploded'" in capsys.readouterr().err
    assert _exit_code(SIL + ["--out", str(tmp_path / "b"), "--jitter-ms", "-1"]) == 2
    assert "argument --jitter-ms: '-1' is not a finite number in [0, inf)" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_sil_exits_nonzero_when_the_ecu_node_dies(tmp_path, capsys, monkeypatch):
    from hil.sil import EcuNode

    real = EcuNode._receive

    def dies(self, msg):
        if self.processed >= 500:
            raise ZeroDivisionError("the ECU node broke")
        real(self, msg)

    monkeypatch.setattr(EcuNode, "_receive", dies)
    t0 = time.perf_counter()
    assert main(SIL + ["--out", str(tmp_path / "sil")]) == 1
    assert time.perf_counter() - t0 < 20.0  # the loop noticed at once, not by a timeout per firing
    err = capsys.readouterr().err
    assert "lost: node died (ZeroDivisionError: the ECU node broke)" in err


def test_plant_exits_nonzero_without_an_ecu(tmp_path, capsys):
    chan = f"dieselgov-lonely-{os.getpid()}"
    rc = main(["plant", "--interface", "virtual", "--channel", chan, "--scenario", "start", "--wait-ms", "1",
               "--out", str(tmp_path / "sil")])
    assert rc == 1
    out, err = capsys.readouterr()
    assert "verdict: lost: never fuelled" in out and "plant: 1 of 1 runs failed" in err
    assert (tmp_path / "sil" / "plant_start.blf").stat().st_size > 1000
    assert (tmp_path / "sil" / "plant_start.mf4").stat().st_size > 1000  # its MDF4 twin, and the trace's
    assert (tmp_path / "sil" / "plant_start_trace.mf4").is_file() and "plant_start.blf, .mf4; trace " in out
    assert main(["plant", "--interface", "virtual", "--channel", chan, "--scenario", "start", "--wait-ms", "1",
                 "--out", str(tmp_path / "sil"), "--expect", "lost:never fuelled"]) == 0


def test_ecu_exits_nonzero_when_its_node_dies(capsys, monkeypatch):
    from hil.sil import EcuNode

    def dies(self, msg):
        raise RuntimeError("firmware wrapper failed")

    monkeypatch.setattr(EcuNode, "_receive", dies)
    chan = f"dieselgov-ecu-death-{os.getpid()}"

    def poke():
        time.sleep(0.5)
        with can.Bus(interface="virtual", channel=chan) as bus:
            bus.send(can.Message(arbitration_id=0x80, data=bytes(8), is_extended_id=False))

    threading.Thread(target=poke, daemon=True).start()
    t0 = time.perf_counter()
    assert main(["ecu", "--interface", "virtual", "--channel", chan, "--seconds", "20"]) == 1
    assert time.perf_counter() - t0 < 10.0  # it stopped when the node died
    assert "the ECU node died: RuntimeError: firmware wrapper failed" in capsys.readouterr().err


def test_report_exits_nonzero_when_a_study_run_fails(tmp_path, capsys, monkeypatch, design):
    import hil.loop.firing
    from hil.loop.verdict import Limits

    monkeypatch.setattr(hil.loop.firing, "Limits", lambda: Limits(band_pct=0.01))  # nothing stays within 0.01 %
    assert main(["report", "--design", str(design), "--out", str(tmp_path / "r"), "--controllers", "PID",
                 "--scenarios", "steady"]) == 1
    assert "PID / steady: lost: off band" in capsys.readouterr().err


def test_the_soak_benchmark_prints_its_figures(tmp_path, capsys):
    """`python -m hil.study.bench soak` (here one simulated second; its figures are printed, not asserted)."""
    from hil.study.bench import _main

    assert _main(["soak", "--seconds", "1", "--log", "blf", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "soak: 1 s simulated on the lockstep bus" in out and "peak RSS" in out and "MB goal" in out
    assert "verdict: governed" in out and (tmp_path / "soak.blf").stat().st_size > 10_000


def test_the_direct_loop_benchmark_prints_its_figures():
    """bench_direct, the campaign's figure (here half a second simulated; printed, not asserted)."""
    from plant.params import load_engine_params

    from hil.study.bench import bench_direct
    from hil.study.report import DIRECT_GOAL_X, bench_direct_lines

    benches = bench_direct(load_engine_params(), controllers=("PID",), scenarios=("load_step",), simulated_s=0.5,
                           repeats=1)
    assert [(b.controller, b.scenario, b.simulated_s) for b in benches] == [("PID", "load_step", 0.5)]
    assert benches[0].firings > 0 and benches[0].cpu_s > 0
    lines = bench_direct_lines(benches)
    assert len(lines) == 2 and f"{DIRECT_GOAL_X:.0f} x real time a core" in lines[0] and "PID" in lines[1]
