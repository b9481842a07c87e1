"""DOLMMPC's predictive options (controllers/predictive.py, controllers/kalman.py): each part against an
independent computation, and the law with each switch against the law without."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from controllers.base import Measurement
from controllers.config import DesignError, load_design_params
from controllers.kalman import KalmanObserver, NoiseError, identify_noise, kalman_gain
from controllers.models import LinearModel, gain_table, prediction_matrices
from controllers.mpc import DOLMMPC
from controllers.predictive import (PERIOD_BINS, HarmonicPredictor, MpcOptions, WeightBlend, box_qp,
                                    disturbance_toeplitz, period_bin, period_grid_s)

OPTION_KEYS = ("disturbance_oscillator", "disturbance_ramp", "constrained_moves", "scheduled_weights", "kalman_observer")


def _options(**changes):
    return MpcOptions.of(load_design_params().replace(mpc_options=changes))


# ------------------------------------------------------------------------------ (b) the QP --
@pytest.mark.parametrize("seed", range(20))
def test_box_qp_is_the_exact_minimiser(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    hess = a @ a.T + 0.1 * np.eye(3)
    grad = rng.normal(size=3) * 3
    lo, hi = -rng.uniform(0, 1, 3), rng.uniform(0, 1, 3)
    v = box_qp(hess, grad, lo, hi)
    assert np.all(v >= lo) and np.all(v <= hi)
    cost = lambda x: 0.5 * x @ hess @ x - grad @ x  # noqa: E731
    ref = minimize(cost, np.zeros(3), jac=lambda x: hess @ x - grad, bounds=list(zip(lo, hi)), method="L-BFGS-B",
                   options={"ftol": 1e-15, "gtol": 1e-12})
    assert cost(v) <= ref.fun + 1e-9
    # and no point of a fine grid of the box is better
    grid = np.array(list(itertools.product(*[np.linspace(l, h, 9) for l, h in zip(lo, hi)])))
    assert cost(v) <= min(cost(g) for g in grid) + 1e-12


def test_box_qp_without_active_bounds_is_the_unconstrained_solution():
    hess = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    grad = np.array([0.3, -0.2, 0.1])
    assert np.allclose(box_qp(hess, grad, np.full(3, -10.0), np.full(3, 10.0)), np.linalg.solve(hess, grad), atol=1e-12)


# -------------------------------------------------------------------- (a) the disturbance --
def test_the_toeplitz_of_s_d_predicts_the_model_with_a_changing_disturbance():
    """The incremental linear model stepped with disturbance increments at every step of the horizon
    gives x + S_x Δx + S_u ΔU + s_prev Δu(k-1) + T_d ΔD exactly (its first column is eq 44's S_d)."""
    b, c, h, p, m = -2.15, 6.46, 1 / 60, 10, 3
    s_x, s_u, s_d, s_prev = prediction_matrices(b, c, h, p, m, 1)
    t_d = disturbance_toeplitz(s_d)
    assert np.array_equal(t_d[:, 0], s_d)
    rng = np.random.default_rng(1)
    x, dx, du_prev = 1200.0, 0.7, 0.4
    du = rng.normal(size=m)
    dd = rng.normal(size=p) * 30
    a = 1 + b * h
    xs, xc, dxc = [], x, dx
    for j in range(p):
        inc = du_prev if j == 0 else (du[j - 1] if j - 1 < m else 0.0)
        dxc = a * dxc + h * (c * inc + dd[j])  # the velocity form of (39) with the input delay
        xc += dxc
        xs.append(xc)
    pred = x + s_x * dx + s_u @ du + s_prev * du_prev + t_d @ dd
    assert np.allclose(pred, xs, rtol=0, atol=1e-9)


def _feed(pred, signal, h):
    for d in signal:
        pred.update(float(d), h, 0)


def test_the_harmonic_predictor_finds_a_wave_and_predicts_its_increments():
    opt = _options(disturbance_oscillator=1)
    h = 1 / 60
    pred = HarmonicPredictor(opt, [h])
    rng = np.random.default_rng(0)
    period = 6.0
    t = np.arange(int(40 / h)) * h
    wave = 300.0 * np.sin(2 * np.pi * t / period)
    _feed(pred, 500.0 + wave + rng.normal(0, 40, t.size), h)
    assert pred.period_valid
    assert pred.bin == period_bin(opt, period)
    grid = period_grid_s(opt)
    assert abs(math.log(grid[pred.bin] / period)) <= 0.5 * math.log(grid[1] / grid[0]) + 1e-12
    inc = pred.increments(10, 0)
    future = 300.0 * np.sin(2 * np.pi * (t[-1] + np.arange(10) * h) / period)
    true_inc = np.concatenate(([0.0], np.diff(future)))
    assert inc[0] == 0.0
    assert np.corrcoef(inc[1:], true_inc[1:])[0, 1] > 0.95
    assert np.sum(inc) == pytest.approx(np.sum(true_inc), rel=0.3)


def test_a_load_step_or_regular_telegraph_moves_are_no_wave():
    h = 1 / 60
    pred = HarmonicPredictor(_options(disturbance_oscillator=1), [h])
    step = np.concatenate((np.full(120, 100.0), np.full(600, 900.0)))
    _feed(pred, step, h)
    assert not pred.period_valid and not np.any(pred.increments(10, 0))
    pred.hold()
    assert pred.last_up_s is None and not pred.period_valid


def test_the_grid_spans_the_period_range():
    opt = _options()
    grid = period_grid_s(opt)
    assert grid.size == PERIOD_BINS and grid[0] == opt.wave_period_min_s and grid[-1] == pytest.approx(opt.wave_period_max_s)
    assert [period_bin(opt, float(g)) for g in grid] == list(range(PERIOD_BINS))


# ---------------------------------------------------------------------- (c) the weights --
def test_the_blend_holds_the_error_and_releases_it_linearly():
    opt = _options(scheduled_weights=1, blend_error_rpm=20.0, blend_hold_s=0.5)
    bl = WeightBlend(opt)
    ref = np.full(10, 1200.0)
    assert bl.share(ref, 1200.0, 0.01) == 0.0
    assert bl.share(ref, 1160.0, 0.01) == 1.0  # 40 r/min off: fully transient
    shares = [bl.share(ref, 1200.0, 0.01) for _ in range(100)]
    # held at 40, falling by 20 r/min per 0.5 s (0.4 per 0.01 s step): 1 down to 20 r/min, 0 at 0 r/min
    assert shares[0] == 1.0 and shares[60] == pytest.approx((40 - 0.4 * 61) / 20, abs=1e-12)
    assert shares[-1] == pytest.approx(0.0, abs=1e-12) and shares[-1] >= 0.0
    assert bl.share(np.r_[np.full(9, 1200.0), 1300.0], 1200.0, 0.01) == 1.0  # the previewed telegraph move


# ---------------------------------------------------------------------- (d) the observer --
def test_the_kalman_gain_is_the_limit_of_the_riccati_recursion():
    h, q, r = 1 / 60, 131.0, 0.05
    f, hm, qm = np.array([[1, h], [0, 1]]), np.array([[1.0, 0.0]]), np.diag([0.0, q])
    p = np.eye(2)
    for _ in range(20000):
        p = f @ p @ f.T + qm
        k = p @ hm.T / (hm @ p @ hm.T + r)
        p = (np.eye(2) - k @ hm) @ p
    assert np.allclose(kalman_gain(h, q, r), k[:, 0], rtol=1e-6)


def test_identify_noise_recovers_the_noise_of_synthetic_data():
    rng = np.random.default_rng(3)
    q, r = 120.0, 0.06
    segments = []
    for speed in (600.0, 1200.0):
        h = 20.0 / speed
        n = 20000
        d = np.cumsum(rng.normal(0, math.sqrt(q), n))
        d -= np.linspace(d[0], d[-1], n)  # a random walk held near zero (as a governed load)
        x = np.empty(n)
        x[0] = speed
        for k in range(n - 1):
            x[k + 1] = x[k] + h * d[k]
        segments.append((x + rng.normal(0, math.sqrt(r), n), np.full(n, h), np.zeros(n)))
    q_hat, r_hat = identify_noise(segments)
    assert q_hat == pytest.approx(q, rel=0.1) and r_hat == pytest.approx(r, rel=0.1)
    with pytest.raises(NoiseError, match="at least 50 firings"):
        identify_noise([(np.zeros(10), np.zeros(10), np.zeros(10))])


def test_the_kalman_observer_estimates_a_constant_disturbance():
    h, b, c, u, dist = 1 / 60, -2.0, 6.0, 100.0, 250.0
    obs = KalmanObserver([kalman_gain(h, 131.0, 0.05)], lambda x, uu: b * x + c * uu, lambda: 0)
    x = 1200.0
    obs.start(x)
    for _ in range(600):
        obs.correct(x)
        obs.predict(x, u, h)
        x = x + h * (b * x + c * u + dist)
    assert obs.correct(x)[0] == pytest.approx(dist, rel=1e-3)


# ------------------------------------------------------------------------- the law itself --
def test_the_switches_are_validated():
    dp = load_design_params()
    with pytest.raises(DesignError, match="wave_period_min_s .* must be below"):
        dp.replace(mpc_options={"wave_period_min_s": 20.0, "wave_period_max_s": 10.0})
    with pytest.raises(DesignError, match="constrained_moves = 1 .*control_horizon <= 4"):
        dp.replace(mpc_options={"constrained_moves": 1}, mpc={"control_horizon": 5})
    with pytest.raises(DesignError, match="mpc_options.scheduled_weights = 2 is out of range"):
        dp.replace(mpc_options={"scheduled_weights": 2})


def test_the_packaged_designs_have_every_option_off():
    from controllers.config import PAPER_PATH

    for dp in (load_design_params(), load_design_params(PAPER_PATH)):
        assert all(getattr(dp, k) == 0 for k in OPTION_KEYS)


def _design(**switches):
    """A design of the packaged parameters without identification: the linear models identified today."""
    from controllers.design import Design, PidGains
    from controllers.models import NonlinearModel

    dp = load_design_params().replace(mpc_options=switches)
    lin = tuple(LinearModel(s, b, c) for s, b, c in zip(dp.speeds_rpm, (-0.9, -1.5, -2.15, -3.23), (5.3, 5.9, 6.46, 6.99)))
    return Design(dp, NonlinearModel(-1e-3, 0.5, 6.0), lin, PidGains(1.0, 0.4, 0.0, 0.02), {})


def _moves(design, steps=200, u_lmt=330.0, seed=0):
    """The law's commands over a fixed synthetic input sequence (a load step seen in the speed)."""
    ctrl = DOLMMPC(design)
    rng = np.random.default_rng(seed)
    p = design.params.prediction_horizon
    x, u = 1200.0, 150.0
    ctrl.start(x, u)
    out = []
    for k in range(steps):
        x = x - (8.0 if k == 50 else 0.0) + rng.normal(0, 0.3) + 0.02 * (u - 150.0)
        m = Measurement(k / 60, x, 1 / 60, u, u_lmt, np.full(p, 1200.0))
        u = min(max(ctrl.step(m), 0.0), u_lmt)
        out.append(u)
    return np.array(out)


def test_all_switches_off_is_the_folded_row():
    d = _design()
    ctrl = DOLMMPC(d)
    assert ctrl._ext is None and type(ctrl.observer).__name__ == "DisturbanceObserver"


def test_the_option_path_with_equal_weights_and_loose_limits_is_the_folded_row():
    """Scheduled weights with γ_u transient = steady = the design's, and the QP whose bounds never bind,
    give the folded row's moves (the option path computes E_p and the QP from the same tables)."""
    gu = load_design_params().gamma_u
    base = _moves(_design())
    same = _moves(_design(scheduled_weights=1, gamma_u_transient=gu, gamma_u_steady=gu))
    qp = _moves(_design(constrained_moves=1))
    assert np.allclose(same, base, rtol=0, atol=1e-9)
    assert np.allclose(qp, base, rtol=0, atol=1e-9)


def test_the_qp_keeps_every_move_within_the_limit_and_differs_from_the_clip_when_it_binds():
    base = _moves(_design(), u_lmt=152.0)
    qp = _moves(_design(constrained_moves=1), u_lmt=152.0)
    assert np.all(qp <= 152.0) and not np.allclose(qp, base)


# --------------------------------------------------------------- the options on the engine --
def _simulate(design, name, **kw):
    from hil.study.runs import simulate
    from plant.scenarios import scenario

    ctrl = DOLMMPC(design)
    return simulate(ctrl, scenario(name, **kw), 1, design=design), ctrl


@pytest.fixture(scope="module")
def identified():
    from controllers.identification import identify
    from plant.params import load_engine_params

    return identify(load_engine_params(), load_design_params())


def test_regular_telegraph_moves_are_not_taken_for_a_sea(identified):
    """accel_decel moves the telegraph every 6 s: before the estimator forgot the wave while the reference
    moves, it took the moves' disturbance for a 6 s sea and the IAE doubled (24.0 -> 53.0 r/min s)."""
    from hil.loop.metrics import iae_rpm_s

    off, _ = _simulate(_with(identified), "accel_decel")
    osc, _ = _simulate(_with(identified, disturbance_oscillator=1), "accel_decel")
    assert iae_rpm_s(osc) == pytest.approx(iae_rpm_s(off), rel=0.02)


def test_a_sea_is_found_and_predicted_and_counts_as_transient(identified):
    from hil.loop.metrics import iae_rpm_s

    off, _ = _simulate(_with(identified), "periodic_load")
    run, ctrl = _simulate(_with(identified, disturbance_oscillator=1, scheduled_weights=1), "periodic_load")
    assert ctrl._predictor.period_valid and ctrl._share >= ctrl.options.wave_share > 0.0
    assert ctrl._predictor.grid_s[ctrl._predictor.bin] == pytest.approx(4.0, rel=0.1)  # the scenario's 4 s period
    assert iae_rpm_s(run) < 0.8 * iae_rpm_s(off)


def _with(design, **switches):
    return dataclasses.replace(design, params=design.params.replace(mpc_options=switches))
