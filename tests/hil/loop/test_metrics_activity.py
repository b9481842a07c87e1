"""The fuel activity and largest transient metrics (hil/loop/metrics.py) on records with known answers."""

import math

import numpy as np

from hil.loop.metrics import fuel_activity_mg, max_transient_pct


def test_fuel_activity_is_the_mean_step_over_consecutive_closed_loop_firings():
    u = np.array([100.0, 50.0, 52.0, 48.0, 48.0, 60.0])
    cl = np.array([False, True, True, True, True, True])
    assert fuel_activity_mg(u, cl) == (2.0 + 4.0 + 0.0 + 12.0) / 4  # the open-loop jump 100 -> 50 is not counted
    assert math.isnan(fuel_activity_mg(u, np.zeros(6, bool)))
    assert fuel_activity_mg(np.full(6, 200.0), np.ones(6, bool)) == 0.0


def test_the_largest_transient_counts_from_the_first_firing_in_the_band():
    ref = np.full(8, 1500.0)
    xm = np.array([600.0, 1200.0, 1495.0, 1500.0, 1440.0, 1490.0, 1530.0, 1500.0])  # a run-up, then a dip of 60
    cl = np.ones(8, bool)
    assert max_transient_pct(xm, ref, cl, 1500.0) == 60.0 / 1500.0 * 100.0
    assert math.isnan(max_transient_pct(np.full(8, 1000.0), ref, cl, 1500.0))  # never within 1 %


def test_a_run_that_ends_before_the_sea_starts_has_metrics():
    """periodic_load shorter than its start (2 s): no deviation from the sea, not a crash."""
    from hil.sil.run import run_direct
    from hil.loop.metrics import compute
    from plant.scenarios import scenario

    m = compute(run_direct("DOLMMPC", scenario("periodic_load", duration_s=1.5), 0))
    assert m.max_dev_rpm == 0.0 and np.isfinite(m.iae_rpm_s)
