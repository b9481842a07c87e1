"""Every law the ECU runs over the bus (the registry's on_ecu laws: DOLMMPC, PID, PID-GS, PID-W, selected
by SpeedReference.Governor): on the lockstep bus a SIL run is the firmware called directly, record for
record: the start from rest, a first loading, a load step (errors far outside PID-W's window) and
steady running (the longer ramps and the periodic load: DOLMMPC's bus-against-direct test, test_sil.py)."""

from pathlib import Path

import numpy as np
import pytest

from controllers import registry
from hil.canbus import choice_value
from hil.loop.transport import governors
from hil.sil import run_direct, run_sil
from plant.params import load_engine_params
from plant.scenarios import scenario

P = load_engine_params()


def test_every_firmware_law_but_dolmpc_is_selectable_over_can():
    assert governors("sil") == registry.ECU_GOVERNORS == ("DOLMMPC", "PID", "PID-GS", "PID-W")
    for name in governors("sil"):
        assert choice_value("SpeedReference", "Governor", name) == registry.spec(name).code
    # DOLMPC stays in the firmware for the paper's computation comparison only
    assert set(registry.FIRMWARE_NAMES) - set(governors("sil")) == {"DOLMPC"}


@pytest.mark.parametrize("name", ["start", "first_loading", "load_step", "steady"])
@pytest.mark.parametrize("governor", registry.ECU_GOVERNORS)
def test_a_sil_run_is_the_direct_run(governor, name):
    sc = scenario(name)
    bus = run_sil(governor, sc, 1, params=P)  # the lockstep bus (the SIL's default)
    direct = run_direct(governor, sc, 1, params=P)
    assert bus.run.t_s.size == direct.t_s.size > 100
    for col in ("t_s", "speed_rpm", "u_mg", "ref_rpm"):
        assert np.array_equal(getattr(bus.run, col), getattr(direct, col)), col
    assert bus.verdict.outcome == direct.verdict.outcome == "governed"
    assert bus.deadline_misses == 0
    assert sum(v for k, v in bus.ecu_counters.items() if k.startswith("bad")) == 0  # the Governor code accepted


def test_dieselgov_sil_runs_another_designs_firmware(tmp_path):
    """``dieselgov sil --design D --generated DIR`` (make sil's DOLMMPC-P run), in a process of its own:
    the ECU over the bus is DIR's firmware (the wave oscillator compiled in), the design in force untouched;
    without --design the command is refused in one line before anything is built."""
    import dataclasses
    import subprocess
    import sys

    from controllers.design_file import load_design
    from hil.cli.app import main
    from hil.host.build import DESIGN

    root = Path(__file__).resolve().parents[3]
    d = load_design(DESIGN)
    d = dataclasses.replace(d, params=d.params.replace(mpc_options={"disturbance_oscillator": 1, "scheduled_weights": 1}))
    path, gen, out = tmp_path / "predictive.json", tmp_path / "gen", tmp_path / "sil"
    path.write_text(d.to_json())
    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    code = ("import sys; from hil.cli.app import main; import hil.host.build as hb; "
            "rc = main(sys.argv[1:]); print('OSC', hasattr(hb.load('release').lib, 'DG_DOLMMPC_OSC'), rc)")
    proc = subprocess.run([sys.executable, "-c", code, "sil", "--design", str(path), "--generated", str(gen),
                           "--controllers", "DOLMMPC", "--scenarios", "steady", "--log", "none", "--out", str(out)],
                          capture_output=True, text=True, cwd=root, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "OSC True 0"
    assert (out / "DOLMMPC_steady_trace.csv").is_file() and not (tmp_path / "gen-ppc").exists()
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "sil", "--generated", str(gen), "--out", str(tmp_path / "x")],
                          capture_output=True, text=True, cwd=root, timeout=120)
    assert proc.returncode == 2 and "needs --design" in proc.stderr and not (tmp_path / "x").exists()
