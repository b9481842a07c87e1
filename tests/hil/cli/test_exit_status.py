"""What a bench command says when it is done: an exit status that says whether every run passed its
verdict (sil, plant, ecu, report), and a report that keeps the figures of another command beside it."""

import os
import threading
import time

import can
import pytest

from hil.cli.app import main

SIL = ["sil", "--scenarios", "steady", "--controllers", "DOLMMPC", "--log", "none"]


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "design.json"
    assert main(["identify", "--out", str(path)]) == 0
    return path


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
