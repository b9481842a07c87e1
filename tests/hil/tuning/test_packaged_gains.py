"""The packaged PID-GS schedule (controllers/pid_gains.toml) is the global tuner's, and it beats the
schedule it replaced on the EVALUATION set (hil/tuning/sets.py): a baseline is only ever replaced by
a better one, judged on runs the tuner never saw (issue 24)."""

from dataclasses import replace

import pytest

from controllers.design_file import load_design
from hil.tuning import sets

# the schedule shipped before issue 24 (Powell one reference speed at a time, nominal engine, seed 0):
# (speed r/min, K_p mg per r/min, T_i s)
BEFORE = ((600.0, 1.0371769448520116, 0.1635732764901399), (900.0, 1.2751574141182476, 0.09175102457875306),
          (1200.0, 1.5260680042147776, 0.06703544935474275), (1500.0, 2.085942614530308, 0.07247154513395854))


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


def test_the_packaged_schedule_beats_the_one_it_replaced_on_the_evaluation_set(design):
    assert [s for s, _, _ in BEFORE] == list(design.params.speeds_rpm)
    old = replace(design, pid_schedule=tuple(replace(g, kp=kp, ti_s=ti)
                                             for g, (_, kp, ti) in zip(design.pid_schedule, BEFORE)))
    assert old.pid_schedule != design.pid_schedule
    ev = sets.evaluation_set()
    with sets.SetRunner(2) as r:
        new_s, old_s = r.score("PID-GS", [design, old], ev)
    assert new_s.objective < old_s.objective
    assert len(new_s.failed) <= len(old_s.failed)


def test_the_packaged_window_pid_beats_its_start_and_the_packaged_pid_gs_on_the_evaluation_set(design):
    """PID-W was tuned from the packaged PID-GS schedule with a 15 r/min window and a gain ratio of 2;
    the tuned one beats that start and PID-GS itself on runs the tuner never saw."""
    from controllers.design import PidWindow

    start = replace(design, pid_window_schedule=design.pid_schedule, pid_window=PidWindow(15.0, 2.0))
    assert start.pid_window != design.pid_window
    ev = sets.evaluation_set()
    with sets.SetRunner(2) as r:
        tuned_s, start_s = r.score("PID-W", [design, start], ev)
        (gs,) = r.score("PID-GS", [design], ev)
    assert tuned_s.objective < start_s.objective
    assert tuned_s.objective < gs.objective
    assert len(tuned_s.failed) <= len(gs.failed)


def test_the_packaged_window_pid_beats_the_150_evaluation_one_it_replaced(design):
    """PID-W was re-tuned with 540 evaluations from the 150-evaluation one, which hil/tuning/pid_gains_150.toml
    keeps (make claim's extra baseline): the packaged one is better on J on runs the tuner never saw."""
    from pathlib import Path

    from controllers.design_file import attach_gains

    before = attach_gains(design, Path(__file__).resolve().parents[3] / "hil" / "tuning" / "pid_gains_150.toml")
    old = replace(design, pid_window_schedule=before.pid_window_schedule, pid_window=before.pid_window)
    assert old.pid_window != design.pid_window and old.pid_schedule == design.pid_schedule
    ev = sets.evaluation_set()
    with sets.SetRunner(2) as r:
        new_s, old_s = r.score("PID-W", [design, old], ev)
    assert new_s.objective < old_s.objective
    assert len(new_s.failed) <= len(old_s.failed)
