"""DOLMMPC's wave oscillator in the firmware (mpc_options.disturbance_oscillator, codegen/options.py,
dg_law_dolmmpc.c): what codegen renders held to the float estimator's design (controllers/predictive.py),
builds generated from a design with the switch on, alone and with the scheduled weights (DOLMMPC-P,
controllers/design-predictive.toml), held to the float DOLMMPC of that design, and a design with the
switch off rendering the C it always did. The builds run in their own processes (dolmmpc_osc_runner.py:
one host build per process, in its own folder)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codegen.generate import generate

from .test_dolmmpc_options import _masked, with_switches

RUNNER = Path(__file__).with_name("dolmmpc_osc_runner.py")
ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ["steady", "load_step", "periodic_load", "heavy_sea", "sea_move"]
WAVES = ("periodic_load", "heavy_sea", "sea_move")  # sea_move: the heavy sea with a telegraph move (the runner's)


def predictive(design, **more):
    """DOLMMPC-P: the design with the wave oscillator and the scheduled weights on (design-predictive.toml)."""
    return with_switches(design, disturbance_oscillator=1, scheduled_weights=1, **more)


def run_osc(tmp_path, design, scenarios, sil=(), env=None):
    path = tmp_path / "design.json"
    path.write_text(design.to_json())
    gen = tmp_path / "generated"
    from hil.cli.app import main

    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    env = dict(env or os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, str(RUNNER), str(tmp_path / "ecu"), str(gen), str(path), ",".join(scenarios),
                           ",".join(sil)], capture_output=True, text=True, env=env, cwd=ROOT, timeout=1500)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_design_without_the_oscillator_renders_the_c_it_always_did(design):
    """The oscillator's parameters (not the switch) changed, with and without the scheduled weights: the
    same C but for the banners' digests, and none of the oscillator's."""
    for base in (design, with_switches(design, scheduled_weights=1)):
        other = with_switches(base, oscillator_q_ratio=0.05, wave_period_min_s=3.0, wave_period_max_s=9.0,
                              wave_share=0.9)
        a, b = _masked(generate(base)), _masked(generate(other))
        a.pop("dg_context.json"), b.pop("dg_context.json")
        assert a == b
        assert "DG_DOLMMPC_OSC" not in a["dg_tables.h"] and "dg_osc_bins" not in a["dg_tables.c"]


def test_the_rendered_estimator_is_the_float_one(design):
    """Per table and period bin: cos, sin and the gain as the float HarmonicPredictor designs them (within
    their LSB); the bin edges give the float law's period_bin for every period of a fine sweep; the
    move's coefficients on (c, s) give the float law's -k T_d increments for any (c, s)."""
    from controllers.predictive import HarmonicPredictor, MpcOptions, option_table, period_bin

    d = predictive(design)
    ctx = json.loads(generate(d)["dg_context.json"])
    osc, fmt = ctx["dolmmpc_osc"], ctx["formats"]
    opt = MpcOptions.of(d.params)
    tables = d.gain_tables()
    pred = HarmonicPredictor(opt, [t.h_s for t in tables])
    f_ko, f_kw = fmt["KO"]["frac"], fmt["KW"]["frac"]
    assert len(osc["bins"]) == len(tables) and {len(r) for r in osc["bins"]} == {16}
    rng = np.random.default_rng(24)
    worst_move = 0.0
    for ti, (t, row) in enumerate(zip(tables, osc["bins"])):
        ext = option_table(t, d.params, opt)
        for b, q in enumerate(row):
            des = pred.designs[ti][b]
            assert abs(q["cos"] / 2**30 - des.cos_theta) <= 2**-31 and abs(q["sin"] / 2**30 - des.sin_theta) <= 2**-31
            assert np.max(np.abs(np.array(q["gain"]) / 2**f_ko - des.gain)) <= 2.0**-f_ko
            for c, s in rng.normal(0.0, 50.0, size=(4, 2)):
                pred.started, pred.period_valid, pred.bin = True, True, b
                pred.xi = np.array([0.0, c, s])
                inc = pred.increments(d.params.prediction_horizon, ti)
                for k, (w_c, w_s) in zip((ext.k_steady, ext.k_transient), q["wave"]):
                    worst_move = max(worst_move, abs((w_c * c + w_s * s) / 2**f_kw - k @ ext.t_d @ inc))
    assert worst_move < 1e-6, worst_move  # mg, for |c|, |s| ~ 50 r/min/s
    edges = np.array(osc["edges"]) / 2.0 ** osc["f_p"] / 1e6
    for period_s in np.geomspace(opt.wave_period_min_s, opt.wave_period_max_s, 2001)[1:-1]:
        p_q = math.floor(period_s * 1e6 * 2 ** osc["f_p"])
        fw = int(np.sum(np.array(osc["edges"]) <= p_q))
        near = np.min(np.abs(edges - period_s)) < 1e-8 * period_s  # on an edge (to its Q F_P us) either way
        assert near or fw == period_bin(opt, period_s), period_s
    assert osc["rows"] == 2 and json.loads(generate(with_switches(design, disturbance_oscillator=1))["dg_context.json"]
                                           )["dolmmpc_osc"]["rows"] == 1
    # the states' format holds the l1 gain times the disturbance's bound
    assert fmt["OSC"]["bound"] == pytest.approx(osc["l1"] * fmt["D"]["bound"], rel=1e-5)
    assert abs(osc["d_lim"] - fmt["D"]["bound"] * 2 ** fmt["D"]["frac"]) <= 1.0  # (the context's bound has 9 digits)


def _check(res, *, sil=()):
    for name, r in res.items():
        # the firmware's law on the float run's inputs and applied fuel (tests.support.replay, as the
        # scheduled weights' test): within the fixed point at every closed-loop firing
        assert r["replay_steps"] > 500 and r["replay_max"] < 1e-4, (name, r)
        # stepped beside the float law's closed loop on its measurements (its own applied fuel): the
        # same wave at the same steps and bins, commands within 1e-4 of u_max
        assert r["steps"] > 500 and r["wave_differ"] == 0 and r["f_wave"] == r["c_wave"], (name, r)
        assert r["step_max"] <= 1e-4 * 330.0, (name, r)
        if name in WAVES:  # the sea is tracked (a test that could fail: no wave, no prediction)
            assert r["f_wave"] > 300, (name, r)
        else:
            assert r["f_wave"] == 0, (name, r)
        # the closed loops, float and firmware on ECU inputs: the speed RMS over the firings they measure
        # alike (a true speed 6e-5 r/min apart can round to another whole-us period: test_pid_window.py)
        assert r["alike"] > 50 and r["speed_rms"] <= 0.05, (name, r)
        assert r["verdicts"][0] == r["verdicts"][1] and (name == "sea_move" or r["verdicts"][0] == "governed"), (name, r)
        assert r["wave_moving"] == 0, (name, r)  # no wave predicted while the reference moves
    move = res.get("sea_move")
    if move is not None:  # the wave tracked before the move, forgotten at it, tracked again after it
        assert move["moving"] > 50 and move["held"] >= 1 and move["wave_after_moves"] > 100, move
        assert r["arith"] == r["loop_arith"] == r["replay_arith"] == 0, (name, r)
    for name in sil:  # the same firmware over the bus (SIL) is its direct calls
        r = res[name]
        assert r["sil_dn"] == 0 and r["sil_speed_max"] == 0.0 and r["sil_fuel_max"] == 0.0, (name, r)


def test_dolmmpc_p_in_the_firmware_follows_the_float_law(tmp_path, design):
    """The wave oscillator and the scheduled weights (DOLMMPC-P) over steady, load_step, periodic_load
    and a heavy sea; SIL identical to direct on load_step and periodic_load."""
    sil = ("load_step", "periodic_load")
    _check(run_osc(tmp_path, predictive(design), SCENARIOS, sil), sil=sil)


def test_the_oscillator_alone_in_the_firmware_follows_the_float_law(tmp_path, design):
    """The wave oscillator on the folded row (scheduled weights off)."""
    _check(run_osc(tmp_path, with_switches(design, disturbance_oscillator=1), SCENARIOS))


def test_the_oscillator_firmware_never_fails_on_inputs_no_engine_gives(tmp_path, design):
    """Seeded random periods and references, a speed jump whose one-step disturbance is beyond D's bound
    (saturated: DG_FAULT_ARITH), a corrupted period bin (repaired: DG_FAULT_ARITH): every command within
    [0, u_lmt], no fault on plausible running, governing again after a restart; on the
    -fsanitize=address,undefined build (any finding aborts the runner)."""
    from hil.host.build import sanitizer_env

    from .test_crank import _libasan

    if not _libasan():
        pytest.skip("libasan not found (gcc -print-file-name=libasan.so gives no path): install libasan")
    r = run_osc(tmp_path, predictive(design), ["robust"], sil=("sanitize",), env=sanitizer_env())
    assert r["variant"] == "sanitize", r
    assert r["steps"] > 3500 and r["outside"] == 0, r
    assert r["status_plausible"] == 0 and r["arith_after_jump"] != 0, r
    assert r["status_before_bin"] == 0 and r["bin_repaired"] and r["arith_after_bin"] != 0, r
    assert r["status_after"] == 0 and r["settled_spread_mg"] < 5.0, r


def test_the_firmware_with_dolmmpc_ps_options_has_no_blocking_misra_finding(tmp_path, design):
    """`make check` checks the build of the design in force (the options off); DOLMMPC-P's C (the
    oscillator and the blend compiled in) is held to the same rule: no Mandatory or Required MISRA C:2012
    finding in the hand-written firmware (the blend had 10.1, 10.4 and 10.8 before)."""
    import shutil

    from hil.cli.app import main
    from hil.host import misra

    if shutil.which("cppcheck") is None:
        pytest.skip("cppcheck not installed (apt-get install cppcheck)")
    path, gen = tmp_path / "design.json", tmp_path / "generated"
    path.write_text(predictive(design).to_json())
    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    args = ["--std=c99", "--quiet", f"-I{ROOT / 'firmware' / 'include'}", f"-I{ROOT / 'firmware' / 'src'}", f"-I{gen}",
            f"-I{ROOT / 'build' / 'xcp'}", str(ROOT / "firmware" / "src"), str(gen / "dg_tables.c"), str(gen / "dg_laws.c")]
    proc = subprocess.run(["cppcheck", "--addon=misra", *args], capture_output=True, text=True, cwd=ROOT, timeout=900)
    found = misra.parse(proc.stderr)
    assert any(f.file == "firmware/src/dg_law_dolmmpc.c" for f in found)  # the addon ran on it (advisories)
    blocking = misra.blocking(found)
    assert not blocking, [str(f) for f in blocking]
