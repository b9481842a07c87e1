"""The limiter's bound on the IAE (hil/study/bound.py): the events it reads from a scenario, the
limit governor riding the limiter in its windows, and the bound below what real governors get."""

import numpy as np
import pytest

from controllers.design_file import load_design
from plant.scenarios import Scenario, Telegraph, LoadSchedule, scenario

from hil.loop.record import Run
from hil.study.bound import disturbance_events, iae_rpm_s, limited_share, limiter_bound, load_event_times
from hil.study.runs import simulate


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


def test_the_events_and_their_directions():
    assert disturbance_events(scenario("load_step")) == [(2.0, 1), (7.0, -1), (12.0, -1), (17.0, 1)]
    assert disturbance_events(scenario("start")) == [(None, 1)]
    assert disturbance_events(scenario("first_loading")) == [(2.5, 1)]
    assert [d for _, d in disturbance_events(scenario("accel_decel"))] == [1, 1, 1, -1, -1, -1]
    assert disturbance_events(scenario("genset_rejection")) == [(2.0, -1)]
    assert disturbance_events(scenario("steady")) == [] and disturbance_events(scenario("periodic_load")) == []
    held = Scenario("held", "a command to the speed it is at", 4.0, Telegraph(900.0, ((1.0, 900.0),), 100.0),
                    LoadSchedule())
    assert disturbance_events(held) == []  # no move, no event


def test_no_bound_without_events(design):
    assert limiter_bound(scenario("steady"), 0, design=design) is None


@pytest.fixture(scope="module")
def load_step(design):
    return limiter_bound(scenario("load_step"), 0, design=design)


def test_the_limit_governor_rides_the_limiter_in_its_windows(load_step):
    b, run = load_step, load_step.run
    assert len(b.windows) == 4 and all(t1 > t0 for t0, t1, _ in b.windows)
    t0, t1, d = b.windows[0]
    assert (t0, d) == (2.0, 1) and 2.2 < t1 < 4.0  # the load step's dip lasts a few tenths
    inside = (run.t_s > t0 + 0.02) & (run.t_s < t1)
    assert inside.sum() > 10
    assert np.all(run.u_mg[inside] == run.u_lmt_mg[inside])  # full fuel: the limit, every firing
    t0, t1, d = b.windows[1]  # the load thrown off: no fuel until the speed is back
    inside = (run.t_s > t0) & (run.t_s < t1)
    assert d == -1 and inside.any() and np.all(run.u_mg[inside] == 0.0)
    assert b.bound_iae_rpm_s == pytest.approx(iae_rpm_s(run, b.windows, deficit=True))
    assert b.bound_iae_rpm_s <= iae_rpm_s(run, b.windows)


@pytest.mark.parametrize("governor", ["PID", "PID-T", "PID-GS", "DOLMMPC"])
def test_no_governor_beats_the_bound(design, load_step, governor):
    run = simulate(governor, scenario("load_step"), 0, design=design)
    assert load_step.in_windows(run) >= 0.98 * load_step.bound_iae_rpm_s
    assert iae_rpm_s(run) >= load_step.bound_iae_rpm_s


def test_the_start_is_bound_by_the_limiter(design):
    # the start's run-up from 300 r/min to idle is on the smoke limit for every governor: the best
    # tuned PID's IAE is within a few per cent of the bound, so no governor reaches 0.7 x it (the
    # figure of issue 13's note)
    b = limiter_bound(scenario("start"), 0, design=design)
    best = min(iae_rpm_s(simulate(g, scenario("start"), 0, design=design)) for g in ("PID-T", "PID-GS"))
    assert len(b.windows) == 1 and b.bound_iae_rpm_s > 0.7 * best


def test_loads_are_told_from_commands():
    assert load_event_times(scenario("load_step")) == frozenset({2.0, 7.0, 12.0, 17.0})
    assert load_event_times(scenario("accel_decel")) == frozenset()  # telegraph moves: commanded
    assert load_event_times(scenario("start")) == frozenset()  # the closed-loop entry: commanded
    assert load_event_times(scenario("first_loading")) == frozenset({2.5})  # the gearbox engaging


@pytest.fixture(scope="module")
def causal_step(design):
    return limiter_bound(scenario("load_step"), 0, design=design, causal=True)


def test_the_causal_bound_waits_for_the_load_to_show(load_step, causal_step):
    # the same windows from the same events, full fuel only once the error has left the noise: a later
    # recovery, so a larger deficit, and still below what the governors get
    assert [(t0, d) for t0, _, d in causal_step.windows] == [(t0, d) for t0, _, d in load_step.windows]
    assert causal_step.bound_iae_rpm_s > 1.2 * load_step.bound_iae_rpm_s
    run = causal_step.run
    t0, t1, _ = causal_step.windows[0]
    first = run.t_s[(run.t_s >= t0) & (run.u_mg == run.u_lmt_mg)][0]
    assert t0 + 0.01 < first < t0 + 0.1  # one or two firings after the load, not at its control point
    oracle = load_step.run
    assert oracle.t_s[(oracle.t_s >= t0) & (oracle.u_mg == oracle.u_lmt_mg)][0] < first


@pytest.mark.parametrize("governor", ["PID-GS", "PID-W", "DOLMMPC"])
def test_no_governor_beats_the_causal_bound(design, causal_step, governor):
    run = simulate(governor, scenario("load_step"), 0, design=design)
    assert causal_step.in_windows(run) >= 0.98 * causal_step.bound_iae_rpm_s


def _run(e, u, lmt):
    n = len(e)
    cols = {"t_s": np.arange(1, n + 1) * 0.01, "ref_rpm": np.full(n, 1000.0), "speed_rpm": 1000.0 - np.asarray(e, float),
            "u_mg": np.asarray(u, float), "u_lmt_mg": np.asarray(lmt, float), "closed_loop": np.ones(n, bool)}
    return Run("x", scenario("steady"), 0, cols)


def test_the_share_of_the_iae_at_the_limit():
    # (the first firing has no time before it) behind at the limit (2), ahead with no fuel (1), behind
    # below the limit (1): 3 of 4 at the limit
    assert limited_share(_run([0, 2, -1, 1], [0, 100, 0, 50], [100, 100, 100, 100])) == pytest.approx(0.75)
    # ahead at the limit, or behind with no fuel: the fuel could still go the way needed
    assert limited_share(_run([0, -1, 1], [0, 100, 0], [100, 100, 100])) == 0.0
    assert np.isnan(limited_share(_run([0, 0], [1, 1], [100, 100])))  # no IAE
    assert np.isnan(limited_share(_run([1, 1], [1, 1], [np.nan, np.nan])))  # the bound not recorded


def test_a_heavy_sea_is_mostly_at_the_limit(design):
    heavy = scenario("periodic_load", amplitude_fraction=0.30)
    assert limited_share(simulate("PID-W", heavy, 0, design=design)) > 0.6
    assert limited_share(simulate("PID-W", scenario("periodic_load"), 0, design=design)) < 0.1
