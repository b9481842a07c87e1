"""The families (hil/tuning/families.py) and the global tuner (hil/tuning/cmaes.py): a family's vector
and design round trip, the search is reproducible for a seed and reports every restart on both sets,
and a bad request is refused before any run."""

from dataclasses import replace

import numpy as np
import pytest

from controllers.design_file import load_design
from controllers.registry import ALL_NAMES
from hil.tuning import cmaes, families, sets
from hil.tuning.tune import TuningError
from plant.params import load_engine_params
from plant.scenarios import scenario


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


@pytest.fixture(scope="module")
def tiny():
    """A one-run tuning set and a one-run evaluation set (a short load step, other seeds)."""
    p = load_engine_params()
    sc = {"load_step": scenario("load_step", hold_s=1.5)}
    return sets._cross("tuning", sc, (0,), {"nominal": p}), sets._cross("evaluation", sc, (100,), {"nominal": p})


def test_the_pid_gs_family_round_trips(design):
    fam = families.family("PID-GS", design)
    assert fam.dimension == 8 and fam.names[:2] == ("log_kp@600", "log_ti_s@600")
    x = fam.from_design(design)
    assert np.allclose(np.exp(x[0::2]), [g.kp for g in design.pid_schedule])
    assert np.allclose(np.exp(x[1::2]), [g.ti_s for g in design.pid_schedule])
    y = fam.lower + np.linspace(0.1, 0.9, fam.dimension) * (fam.upper - fam.lower)
    d2 = fam.to_design(design, y)
    assert np.allclose(fam.from_design(d2), y, rtol=0, atol=1e-12)
    assert replace(d2, pid_schedule=design.pid_schedule) == design  # nothing else changed
    assert all(g.td_s == 0.0 and g.tf_s == h.tf_s for g, h in zip(d2.pid_schedule, design.pid_schedule))
    assert np.allclose(fam.from_unit(fam.to_unit(y)), y)
    fd = families.family("PID-GS", design, derivative=True)
    assert fd.dimension == 12 and fd.names[2] == "td_s@600"
    yd = fd.lower + 0.5 * (fd.upper - fd.lower)
    assert np.allclose(fd.from_design(fd.to_design(design, yd)), yd)


def test_a_vector_out_of_the_family_is_refused(design):
    fam = families.family("PID-GS", design)
    with pytest.raises(TuningError, match="outside the family's bounds"):
        fam.to_design(design, fam.upper + 1.0)
    with pytest.raises(TuningError, match="a parameter vector of 8"):
        fam.to_design(design, np.zeros(3))
    with pytest.raises(TuningError, match="unknown family 'PID-Q'"):
        families.family("PID-Q", design)


@pytest.mark.skipif("PID-W" in ALL_NAMES, reason="the PID-W law is merged: its round trip test runs")
def test_pid_w_without_its_law_is_refused_with_a_note(design):
    with pytest.raises(TuningError, match="no law 'PID-W' yet"):
        families.family("PID-W", design)


@pytest.mark.skipif("PID-W" not in ALL_NAMES, reason="needs the PID-W law (issue 24 part B, branch i24-pidwin)")
def test_the_pid_w_family_round_trips_and_g_1_is_pid_gs(design, tiny):
    fam = families.family("PID-W", design)
    assert fam.dimension == 10 and fam.names[-2:] == ("log_window_rpm", "gain_ratio")
    y = fam.lower + np.linspace(0.1, 0.9, fam.dimension) * (fam.upper - fam.lower)
    assert np.allclose(fam.from_design(fam.to_design(design, y)), y, rtol=0, atol=1e-12)
    gs = families.family("PID-GS", design)
    x = gs.from_design(design)
    one = fam.to_design(design, np.append(x, [np.log(10.0), 1.0]))  # g = 1: PID-GS exactly
    tu, _ = tiny
    assert sets.score_set("PID-W", one, tu).objective == sets.score_set("PID-GS", design, tu).objective


def test_the_tuner_is_reproducible_and_reports_every_restart(design, tiny):
    tu, ev = tiny
    fam = families.family("PID-GS", design)
    kw = dict(seed=3, restarts=2, budget=8, refine_evals=4, progress=False)
    a = cmaes.tune_family(fam, design, tu, ev, **kw)
    b = cmaes.tune_family(fam, design, tu, ev, **kw)
    assert np.array_equal(a.final_x, b.final_x) and a.final_tuning == b.final_tuning
    assert [r.x.tolist() for r in a.restarts] == [r.x.tolist() for r in b.restarts]
    assert len(a.restarts) == 2 and [r.origin for r in a.restarts] == ["design", "random"]
    assert np.allclose(a.restarts[0].x0, fam.from_design(design))
    assert sum(r.evaluations for r in a.restarts) == 8 and a.refine_evaluations <= 4
    assert a.evaluations == 1 + 8 + a.refine_evaluations
    for r in a.restarts:  # each restart scored on both sets, its best no worse than where it started
        assert r.tuning.objective > 0 and r.evaluation.objective > 0 and r.evaluation != r.tuning
    assert a.final_tuning.objective <= min(r.tuning.objective for r in a.restarts) <= a.start_tuning.objective
    assert a.design.pid_schedule == fam.to_design(design, a.final_x).pid_schedule
    rows = cmaes.convergence_rows(a)
    assert [r["row"] for r in rows] == ["today", "restart 1", "restart 2", "Powell", "final"]
    text = cmaes.format_convergence(a)
    assert "restart 2" in text and "J on the evaluation set" in text
    c = cmaes.tune_family(fam, design, tu, ev, **{**kw, "seed": 4})
    assert not np.array_equal(c.restarts[1].x0, a.restarts[1].x0)  # another seed, another random start


@pytest.mark.parametrize("kw, msg", [({"budget": 0}, "budget = 0"), ({"budget": 3, "restarts": 2}, "budget = 3"),
                                     ({"restarts": 0}, "restarts = 0"), ({"refine_evals": -1}, "refine_evals = -1"),
                                     ({"weight": -1.0}, "fuel weight"), ({"jobs": 0}, "jobs = 0")])
def test_a_bad_request_is_refused_before_any_run(design, tiny, kw, msg):
    tu, ev = tiny
    fam = families.family("PID-GS", design)
    with pytest.raises(TuningError, match=msg):
        cmaes.tune_family(fam, design, tu, ev, progress=False, **{"budget": 4, "restarts": 1, **kw})


def test_dieselgov_tune_family_writes_the_design_the_table_and_refuses_bad_options(design, tmp_path, capsys,
                                                                                   monkeypatch):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    full = sets.evaluation_set
    # the evaluation set cut to its first scenario's runs on two engines: the CLI's wiring, in seconds
    monkeypatch.setattr(sets, "evaluation_set", lambda **kw: (lambda e: replace(
        e, cases=tuple(c for c in e.cases if c.scenario == "load_step" and c.engine in ("nominal", "aged"))))(full(**kw)))
    out, gains, plots = tmp_path / "tuned.json", tmp_path / "gains.toml", tmp_path / "tune"
    rc = main(["tune", "--family", "PID-GS", "--design", str(DESIGN), "--out", str(out), "--gains-out", str(gains),
               "--plots", str(plots), "--scenarios", "load_step", "--budget", "2", "--restarts", "1",
               "--refine-evals", "0", "--jobs", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "restart 1" in text and "J on the evaluation set" in text
    assert (plots / "convergence_pid_gs.csv").read_text().splitlines()[0].startswith("row,start,evaluations,j_tuning")
    tuned = load_design(out)
    assert len(tuned.pid_schedule) == 4
    if "(better)" in text:
        assert gains.is_file() and "CMA-ES" in gains.read_text()
    else:
        assert "not written" in text and not gains.exists()
    assert main(["tune", "--family", "PID-GS", "--mpc", "--design", str(DESIGN), "--out", str(out)]) == 2
    assert "give one" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["tune", "--family", "PID-GS", "--budget", "0", "--design", str(DESIGN)])


def test_the_command_lines_defaults_are_the_tuners():
    import argparse

    from hil.cli.parser import build_parser

    parser = build_parser()
    a = parser.parse_args(["tune", "--family", "PID-GS"])
    assert a.restarts == cmaes.RESTARTS and a.refine_evals == cmaes.REFINE_EVALS and a.budget is None
    sub = next(x for x in parser._actions if isinstance(x, argparse._SubParsersAction)).choices["tune"]
    budget = next(x for x in sub._actions if x.dest == "budget")
    assert f"--family: the CMA-ES evaluations of the tuning set over all restarts (default {cmaes.BUDGET})" \
        in " ".join(budget.help.split())


@pytest.fixture(scope="module")
def predictive(design):
    """The design with DOLMMPC-P's two options on (what controllers/design-predictive.toml switches on)."""
    return replace(design, params=design.params.replace(mpc_options={"disturbance_oscillator": 1, "scheduled_weights": 1}))


def test_the_predictive_family_round_trips_and_moves_the_law(design, predictive, tiny):
    fam = families.family("DOLMMPC-P", predictive)
    assert fam.law == "DOLMMPC" and fam.dimension == len(families.PREDICTIVE_RANGES)
    y = fam.lower + np.linspace(0.1, 0.9, fam.dimension) * (fam.upper - fam.lower)
    moved = fam.to_design(predictive, y)
    assert np.allclose(fam.from_design(moved), y, rtol=0, atol=1e-12)
    assert moved.params.observer_linear.k_h == pytest.approx(np.exp(y[-1]))
    assert moved.params.gamma_u_steady == pytest.approx(np.exp(y[1]))
    tu, _ = tiny
    # the parameters reach the law: another vector, another J
    assert sets.score_set("DOLMMPC", moved, tu).objective != sets.score_set("DOLMMPC", predictive, tu).objective
    with pytest.raises(TuningError, match="start from build/design/predictive.json"):
        fam.from_design(design)  # the options off: nothing of the family to tune
    with pytest.raises(TuningError, match="no derivative"):
        families.family("DOLMMPC-P", predictive, derivative=True)


def test_dieselgov_tune_predictive_refuses_a_design_without_its_options(design, predictive, tmp_path, capsys):
    from hil.cli.app import main
    from hil.host.build import DESIGN

    assert main(["tune", "--family", "DOLMMPC-P", "--design", str(DESIGN), "--out", str(tmp_path / "t.json")]) == 2
    assert "start from build/design/predictive.json" in capsys.readouterr().err
    path = tmp_path / "predictive.json"
    path.write_text(predictive.to_json())
    assert main(["tune", "--family", "DOLMMPC-P", "--design", str(path), "--out", str(tmp_path / "t.json"),
                 "--gains-out", str(tmp_path / "g.toml")]) == 2
    assert "--gains-out writes PID gains" in capsys.readouterr().err
    assert not (tmp_path / "t.json").exists() and not (tmp_path / "g.toml").exists()
