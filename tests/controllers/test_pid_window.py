"""PID-W, the PID with a gain window (controllers/pid_window.py): the shaping of the error, g = 1 as
PID-GS bit for bit, the window's keys in design.toml, the design file and the tuned-gains file."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controllers import registry
from controllers.base import Measurement
from controllers.config import DesignError, load_design_params
from controllers.design import PidGains, PidWindow
from controllers.design_file import GAINS_PATH, attach_gains, design_from_json, gains_toml, load_design
from controllers.pid import ScheduledPidController
from controllers.pid_window import WindowPidController, window_error, window_slope

SPEEDS = (600.0, 900.0, 1200.0, 1500.0)
# with a derivative term, so that g = 1 is checked on all three actions
SCHEDULE = (PidGains(1.0, 0.2, 0.004, 0.02), PidGains(1.6, 0.1, 0.0, 0.02), PidGains(2.2, 0.08, 0.01, 0.02),
            PidGains(1.3, 0.05, 0.002, 0.03))


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


@pytest.mark.parametrize("w, g", [(15.0, 2.0), (0.5, 8.0), (40.0, 1.0), (3.0, 1.37)])
def test_the_window_is_the_law_continuous_and_odd(w, g):
    rng = np.random.default_rng(1)
    for e in np.concatenate([rng.uniform(-5 * w, 5 * w, 2000), [0.0, w, -w, 2 * w, -3 * w]]):
        ew = window_error(e, w, g)
        want = e if abs(e) <= w else math.copysign(w + g * (abs(e) - w), e)
        assert ew == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert window_error(-e, w, g) == -ew  # odd
        assert window_slope(e, w, g) == (1.0 if abs(e) <= w else g)
    # continuous at the window's edges: the two sides meet at +/- w, the slope jumps from 1 to g
    for edge in (w, -w):
        for eps in (1e-6, 1e-9):
            assert window_error(edge + eps, w, g) == pytest.approx(edge + eps * (g if edge > 0 else 1.0), abs=1e-9)
            assert window_error(edge - eps, w, g) == pytest.approx(edge - eps * (1.0 if edge > 0 else g), abs=1e-9)
    assert window_error(w, w, g) == w and window_error(-w, w, g) == -w
    # monotonic: a larger error is never answered with a smaller shaped one
    e = np.linspace(-6 * w, 6 * w, 4001)
    assert np.all(np.diff([window_error(x, w, g) for x in e]) > 0)


def _measurements(n: int, seed: int):
    """Steps with errors inside and far outside any window, a moving reference and limits that bind."""
    rng = np.random.default_rng(seed)
    t, x = 0.0, 900.0
    for k in range(n):
        ref = 600.0 + 900.0 * (0.5 + 0.5 * math.sin(k / 37.0))
        x = ref + rng.normal(0.0, 4.0) + (80.0 if k % 97 < 5 else 0.0) * rng.choice([-1.0, 1.0])
        h = 20.0 / x
        t += h
        yield Measurement(t, x, h, 100.0, 330.0 if k % 53 else 60.0, np.full(15, ref))


def test_g_1_is_pid_gs_bit_for_bit_on_every_action():
    gs = ScheduledPidController(SPEEDS, SCHEDULE)
    pw = WindowPidController(SPEEDS, SCHEDULE, PidWindow(window_rpm=5.0, gain_ratio=1.0))
    for c in (gs, pw):
        c.start(905.0, 120.0)
    outside = 0
    for m in _measurements(3000, 7):
        outside += abs(float(m.x_ref_rpm[0]) - m.x_rpm) > 5.0
        assert pw.step(m) == gs.step(m)  # exactly: the same float, not approximately
        assert (pw.integral, pw.deriv, pw.x_prev) == (gs.integral, gs.deriv, gs.x_prev)
    assert outside > 500  # the steps left the window often: the shaping ran and added an exact zero


def test_outside_the_window_the_actions_act_on_the_shaped_error():
    """One step, no history: u = K_p e_w + I, the integrator moved by K_p h / T_i e_w; the derivative
    scaled by the window's slope (-K_p T_d g dx/dt)."""
    g1 = (PidGains(2.0, 0.1, 0.05, 0.02),) * 4
    win = PidWindow(10.0, 3.0)
    c = WindowPidController(SPEEDS, g1, win)
    c.start(880.0, 100.0)
    m = Measurement(0.0, 870.0, 0.02, 100.0, 1000.0, np.full(15, 900.0))  # e = 30: e_w = 10 + 3 * 20 = 70
    u = c.step(m)
    alpha = 0.02 / (0.02 + 0.02)
    deriv = alpha * (-2.0 * 0.05 * 3.0 * (870.0 - 880.0) / 0.02)
    integ = 100.0 + 2.0 * 0.02 / 0.1 * 70.0
    assert c.integral == pytest.approx(integ, rel=1e-12)
    assert u == pytest.approx(2.0 * 70.0 + integ + deriv, rel=1e-12)
    inside = WindowPidController(SPEEDS, g1, win)
    inside.start(895.0, 100.0)
    ref = ScheduledPidController(SPEEDS, g1)
    ref.start(895.0, 100.0)
    m = Measurement(0.0, 893.0, 0.02, 100.0, 1000.0, np.full(15, 900.0))  # e = 7: inside, the PID-GS step
    assert inside.step(m) == ref.step(m)


@pytest.mark.parametrize("w, g", [(0.0, 2.0), (-1.0, 2.0), (10.0, 0.99), (math.nan, 2.0), (10.0, math.inf)])
def test_a_window_the_law_cannot_take_is_refused(w, g):
    with pytest.raises(ValueError, match="need window_rpm > 0 and gain_ratio >= 1"):
        WindowPidController(SPEEDS, SCHEDULE, PidWindow(w, g))


def test_the_window_keys_are_design_toml_s_validated_on_load(tmp_path):
    p = load_design_params()
    assert (p.pid_window_rpm, p.pid_gain_ratio) == (15.0, 2.0)
    text = (GAINS_PATH.parent / "design.toml").read_text(encoding="utf-8")
    for old, new, words in (("gain_ratio = 2.0 ", "gain_ratio = 0.5 ", r"pid_window\.gain_ratio = 0\.5 is out of range; allowed \[1, 8\]"),
                            ("window_rpm = 15.0 ", "window_rpm = 0.0 ", r"pid_window\.window_rpm = 0\.0 is out of range; allowed \[0\.1, 500\]"),
                            ("gain_ratio = 2.0 ", "", r"missing key\(s\) pid_window\.gain_ratio \[1, 8\]")):
        bad = tmp_path / "design.toml"
        bad.write_text(text.replace(old, new, 1), encoding="utf-8")
        with pytest.raises(DesignError, match=words) as exc:
            load_design_params(bad)
        assert "\n" not in str(exc.value)


def test_the_registry_makes_pid_w_from_the_packaged_gains(design):
    s = registry.spec("PID-W")
    assert (s.in_firmware, s.on_ecu, s.study, s.code, s.observer) == (True, True, False, 4, None)
    c = registry.make_controller("PID-W", design)
    assert isinstance(c, WindowPidController) and c.name == "PID-W"
    # the packaged PID-W: its own schedule and window from controllers/pid_gains.toml
    import tomllib

    t = tomllib.loads((Path(__file__).resolve().parents[2] / "controllers" / "pid_gains.toml").read_text())
    assert c.schedule == design.pid_window_schedule
    assert [(v, g.kp, g.ti_s) for v, g in zip(design.params.speeds_rpm, c.schedule)] == [
        (r["speed_rpm"], r["kp"], r["ti_s"]) for r in t["pid_window_schedule"]]
    assert c.window == design.window() == PidWindow(t["pid_window"]["window_rpm"], t["pid_window"]["gain_ratio"])
    with pytest.raises(DesignError, match="no pid_window_schedule.*pid_gains.toml") as exc:
        registry.make_controller("PID-W", replace(design, pid_window_schedule=None))
    assert "\n" not in str(exc.value)
    # without a window of record PID-W takes design.toml's [pid_window]
    d = replace(design, pid_window=None, params=design.params.replace(pid_window={"window_rpm": 7.5, "gain_ratio": 3.0}))
    assert registry.make_controller("PID-W", d).window == PidWindow(7.5, 3.0)


def test_the_window_and_its_schedule_round_trip_through_the_design_file_and_the_gains_file(design, tmp_path):
    d = replace(design, pid_window_schedule=SCHEDULE, pid_window=PidWindow(12.5, 2.5))
    back = design_from_json(d.to_json())
    assert back.pid_window_schedule == SCHEDULE and back.pid_window == PidWindow(12.5, 2.5)
    assert back.to_json() == d.to_json()
    path = tmp_path / "gains.toml"
    path.write_text(gains_toml(d, header="test"), encoding="utf-8")
    bare = replace(design, pid_window_schedule=None, pid_window=None)
    again = attach_gains(bare, path)
    assert again.pid_window_schedule == SCHEDULE and again.pid_window == PidWindow(12.5, 2.5)
    # a design without them writes no such keys (a file from before reads and writes as it did)
    doc = replace(design, pid_window_schedule=None, pid_window=None).to_json_dict()
    assert "pid_window_schedule" not in doc and "pid_window" not in doc


@pytest.mark.parametrize("edit, words", [
    (lambda doc: doc["pid_window"].update(gain_ratio=9.0), r"pid_window\.gain_ratio = 9\.0 is out of range; allowed \[1, 8\]"),
    (lambda doc: doc["pid_window"].pop("window_rpm"), r"pid_window: missing key\(s\) window_rpm"),
    (lambda doc: doc["pid_window_schedule"].pop(), r"pid_window_schedule: expected 4 gain sets"),
    (lambda doc: doc["pid_window_schedule"][1].update(ti_s=0.0), r"pid_window_schedule\[1\]\.ti_s = 0\.0 is out of range"),
    (lambda doc: doc["pid_window_schedule"][2].update(speed_rpm=1000.0), r"pid_window_schedule\[2\]\.speed_rpm = 1000\.0 is not"),
])
def test_a_bad_window_in_a_design_file_is_one_line_naming_it(design, edit, words):
    import json

    doc = json.loads(replace(design, pid_window_schedule=SCHEDULE, pid_window=PidWindow(12.5, 2.5)).to_json())
    edit(doc)
    with pytest.raises(DesignError, match=words) as exc:
        design_from_json(json.dumps(doc), source="bad.json")
    assert str(exc.value).startswith("bad.json: ") and "\n" not in str(exc.value)
