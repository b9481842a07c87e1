"""PID-W in the firmware (DG_GOV_PID_W, dg_law_pid_w.c): its schedule and window as codegen renders them
from the design, held to the float law (controllers/pid_window.py) step by step and in closed loop, and
at g = 1 PID-GS's firmware bit for bit."""

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from codegen.generate import generate
from controllers.base import Measurement
from controllers.design import PidGains, PidWindow, step_speed_rpm
from controllers.registry import make_controller
from hil.host.ecu import CGovernor
from hil.study.runs import simulate
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario

RUNNER = Path(__file__).with_name("pid_window_runner.py")
GAINS = Path(__file__).resolve().parents[2] / "controllers" / "pid_gains.toml"


def _packaged_window() -> tuple[float, float]:
    """(window_rpm, gain_ratio) as controllers/pid_gains.toml ships them."""
    import tomllib

    t = tomllib.loads(GAINS.read_text())["pid_window"]
    return float(t["window_rpm"]), float(t["gain_ratio"])
ROOT = Path(__file__).resolve().parents[2]
P = load_engine_params()


def _one_step(law, *, h_us, ref_rpm, u0_mg=100.0):
    """The fuel command of one closed-loop step from rest at the speed h_us gives (float: ECU inputs)."""
    x = step_speed_rpm(h_us * 1e-6)
    law.start(x, u0_mg)
    if isinstance(law, CGovernor):
        out = law.step_raw(h_us=h_us, ref_rpm=ref_rpm, target_rpm=ref_rpm, ramp_rpm_per_s=0.0, boost_pa=300_000)
        return out.u_cmd / 2.0**law.fu
    return law.step(Measurement(0.0, x, h_us * 1e-6, u0_mg, 330.0, np.full(15, ref_rpm), ref_rpm, ref_rpm, 0.0,
                                300_000.0))


def test_the_firmware_shapes_the_error_as_the_float_law(design, firmware):
    """One step at errors across the window and far outside it, at each reference speed and between:
    the firmware's command is the float law's within 1e-5 of u_max (the gains' and e_w's rounding),
    and the window's edge is continuous in the firmware too."""
    w = design.window().window_rpm
    c, f = CGovernor("PID-W"), make_controller("PID-W", design)
    worst, n_out = 0.0, 0
    for ref in (600.0, 750.0, 1200.0, 1500.0):
        for e in np.concatenate([np.linspace(-6 * w, 6 * w, 61), [w - 0.01, w + 0.01, -w - 0.01, -w + 0.01]]):
            h_us = round(20e6 / (ref - e))
            e_true = ref - step_speed_rpm(h_us * 1e-6)
            n_out += abs(e_true) > w
            worst = max(worst, abs(_one_step(c, h_us=h_us, ref_rpm=ref) - _one_step(f, h_us=h_us, ref_rpm=ref)))
    assert n_out > 150 and worst < 1e-5 * design.params.u_max_mg, worst
    # continuity at the edge: 0.2 r/min across it (h in whole us: 0.04 r/min steps at 900 r/min) moves the
    # command by about K_p (1 + g) 0.1, not by the (g - 1) w K_p = 19 mg a jump to g |e| would make
    kp, g = design.pid_window_schedule[1].kp, design.window().gain_ratio  # 900 r/min
    lo = _one_step(c, h_us=round(20e6 / (900.0 - (w - 0.1))), ref_rpm=900.0)
    hi = _one_step(c, h_us=round(20e6 / (900.0 - (w + 0.1))), ref_rpm=900.0)
    assert 0.0 < hi - lo < kp * (1.0 + g) * 0.15, (lo, hi)


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_the_firmware_follows_the_float_law_in_closed_loop(design, firmware, name):
    """The firmware's PID-W (the governor task, fixed point) in the float loop beside the float law, the
    same ECU inputs: the speed RMS difference <= 0.05 r/min over each of the study's scenarios while the
    two loops measure the same whole-microsecond periods, no arithmetic fault, the same verdict.

    From the first firing whose period the two loops measure a microsecond apart (a true speed 6e-5
    r/min apart can round either way) the ECU inputs differ by a whole step of the speed (0.07 r/min at
    1200 r/min) and the loops by K_p times that: with the re-tuned gains that happens within 31 firings
    of steady running (0.21 r/min RMS over the run after it), with the start's gains it did not within the
    run. What follows it is the measurement's quantisation, not the law: the law's own difference over
    the whole run is held by test_the_firmware_law_steps_as_the_float_law_on_the_same_inputs. (Over the
    direct transport the two loops also differ by the injector pulse's whole microseconds and the decoder:
    0.77 .. 1.56 r/min for PID-W, PID-GS and DOLMMPC alike; hil/README.md.)"""
    sc = scenario(name)
    f = simulate("PID-W", sc, 1, design=design, params=P, ecu_inputs=True)
    cg = CGovernor("PID-W")
    c = simulate(cg, sc, 1, design=design, params=P, ecu_inputs=True)
    assert f.t_s.size == c.t_s.size > 100
    same = np.round(np.asarray(f.h_s) * 1e6) == np.round(np.asarray(c.h_s) * 1e6)
    n = int(np.argmin(same)) if not same.all() else same.size  # firings measured alike
    assert n > 0
    rms = float(np.sqrt(np.mean((f.speed_rpm[:n] - c.speed_rpm[:n]) ** 2)))
    assert rms <= 0.05, rms
    assert cg.status & cg.lib.DG_FAULT_ARITH == 0
    assert f.verdict.outcome == c.verdict.outcome == "governed"


@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_the_firmware_law_steps_as_the_float_law_on_the_same_inputs(design, firmware, name):
    """The float law's closed loop, the firmware's law stepped beside it on every one of its
    measurements: the fuel commands within 1e-4 of u_max at every firing of the run (the gains' and
    e_w's rounding and the integrator's drift: measured at most 4.4e-3 mg, 1.3e-5 of u_max, over the
    study's scenarios), no arithmetic fault."""
    f, c = make_controller("PID-W", design), CGovernor("PID-W")
    f_start, f_step = f.start, f.step
    worst = [0.0, 0]

    def start(x, u):
        f_start(x, u)
        c.start(x, u)

    def step(m):
        a = f_step(m)
        worst[0] = max(worst[0], abs(a - c.step(m)))
        worst[1] += 1
        return a

    f.start, f.step = start, step
    simulate(f, scenario(name), 1, design=design, params=P, ecu_inputs=True)
    assert worst[1] > 100 and worst[0] <= 1e-4 * design.params.u_max_mg, worst
    assert c.status & c.lib.DG_FAULT_ARITH == 0


def test_the_packaged_window_is_rendered(design, firmware):
    _, lib = firmware
    ctx = json.loads(generate(design)["dg_context.json"])
    pw, fmt = ctx["pid_window"], ctx["formats"]
    w, g = _packaged_window()
    assert (pw["window_rpm"], pw["gain_ratio"], pw["tuned"]) == (w, g, True)
    assert pw["window_x"] == round(w * 2 ** fmt["EW"]["frac"]) == lib.DG_PIDW_WINDOW_X
    assert pw["gain_m1"] == round((g - 1.0) * 2 ** fmt["GW"]["frac"]) == lib.DG_PIDW_GAIN_M1
    # e_w's format holds g x the speed bound with a guard bit: ceil(log2 g) bits coarser than the speed's
    assert fmt["EW"]["bound"] == pytest.approx(g * fmt["X"]["bound"])
    assert fmt["EW"]["frac"] == fmt["X"]["frac"] - math.ceil(math.log2(g))
    assert [r["speed_rpm"] for r in pw["rows"]] == list(design.params.speeds_rpm) and lib.DG_PIDW_SCHED_N == 4
    # PID-W's own gain formats: the PID's and PID-GS's are what they were without it
    assert fmt["KPW"]["bound"] == pytest.approx(max(r.kp for r in design.pid_window_schedule))
    assert fmt["KIW"]["bound"] == pytest.approx(max(r.kp / r.ti_s for r in design.pid_window_schedule))
    bare = replace(design, pid_window_schedule=None, pid_window=None)
    big = replace(design, pid_window_schedule=tuple(replace(g, kp=40.0 * g.kp) for g in design.pid_window_schedule))
    for other in (bare, big):
        o = json.loads(generate(other)["dg_context.json"])["formats"]
        assert {k: o[k] for k in ("KP", "KI", "KPS", "KIS")} == {k: fmt[k] for k in ("KP", "KI", "KPS", "KIS")}
    assert json.loads(generate(big)["dg_context.json"])["formats"]["KPW"]["frac"] < fmt["KPW"]["frac"]


def test_codegen_refuses_a_derivative_in_the_window_schedule(design):
    from controllers.config import DesignError

    d = replace(design, pid_window_schedule=design.pid_window_schedule[:1] + (PidGains(1.0, 0.3, 0.01, 0.02),)
                + design.pid_window_schedule[2:])
    with pytest.raises(DesignError, match=r"pid_window_schedule\[1\]\.td_s = 0.01: the firmware's gain-scheduled "
                                          r"governors are PIs") as exc:
        generate(d)
    assert "\n" not in str(exc.value)


def test_at_g_1_the_firmware_pid_w_is_its_pid_gs_bit_for_bit(tmp_path, design, firmware):
    """A build of the design with PID-W's window at g = 1 (its e_w format is then the speed's): on a ramp
    with errors to 3 windows out, PID-W and PID-GS of that build give the same fuel and integrator at
    every step; at g = 2 they differ wherever the error left the window."""
    from hil.cli.app import main

    def run(gain_ratio: float) -> dict:  # a build of its own, in its own process
        d = replace(design, pid_window=PidWindow(design.window().window_rpm, gain_ratio),
                    pid_window_schedule=design.pid_schedule)  # PID-GS's gains: at g = 1 the same law
        folder = tmp_path / f"g{gain_ratio:g}"
        folder.mkdir()
        path = folder / "design.json"
        path.write_text(d.to_json())
        gen = folder / "generated"
        assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        proc = subprocess.run([sys.executable, str(RUNNER), str(folder / "ecu"), str(gen), str(path)],
                              capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.strip().splitlines()[-1])

    one = run(1.0)
    assert one["outside"] > 300 and one["differ"] == 0 and one["f_ew"] == one["f_x"] and one["gain_m1"] == 0
    # the session's build (g = 2): they differ wherever the error left the window
    sys.path.insert(0, str(RUNNER.parent))
    from pid_window_runner import ramp_differences

    two = ramp_differences(firmware[1], design.window().window_rpm)
    assert design.window().gain_ratio > 1.0 and two["differ"] >= two["outside"] == one["outside"]
