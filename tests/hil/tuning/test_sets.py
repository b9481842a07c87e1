"""The tuning and evaluation sets (hil/tuning/sets.py): disjoint, explicit, drawn as documented, and
scored as the PID tuner scores a run."""

import math

import pytest

from controllers.design_file import load_design
from hil.tuning import sets, tune
from hil.tuning.tune import TuningError
from plant.params import load_engine_params, to_dict
from plant.scenarios import scenario


@pytest.fixture(scope="module")
def design():
    from hil.host.build import DESIGN

    return load_design(DESIGN)


@pytest.fixture(scope="module")
def both():
    return sets.tuning_set(), sets.evaluation_set()


def _value(eset, case):
    """A case by what it runs: the scenario, the seed and the engine's every parameter."""
    sc = eset.scenarios[case.scenario]
    eng = to_dict(eset.engines[case.engine])
    return (repr(sc), case.seed, repr(sorted((k, sorted(v.items())) for k, v in eng.items())))


def test_the_two_sets_share_no_scenario_seed_engine_triple(both):
    tu, ev = both
    assert not set(tu.cases) & set(ev.cases)
    assert not {_value(tu, c) for c in tu.cases} & {_value(ev, c) for c in ev.cases}  # nor by value
    assert not set(tu.seeds) & set(ev.seeds)
    # the drawn engines differ between the sets
    drawn_t = [e for n, e in tu.engines.items() if n != "nominal"]
    assert all(e != f for e in drawn_t for n, f in ev.engines.items() if n != "nominal")


def test_the_sets_are_the_documented_crosses(both):
    tu, ev = both
    assert tuple(tu.scenarios) == tune.DEFAULT_SCENARIOS
    assert tu.seeds == sets.TUNING_SEEDS and list(tu.engines) == ["nominal", "tuning-1", "tuning-2"]
    assert len(tu.cases) == 7 * 2 * 3 and tu.configurations == 6
    assert set(ev.scenarios) == set(tune.DEFAULT_SCENARIOS) | {"heavy_sea", "campaign_sea"}
    assert list(ev.engines) == ["nominal", "evaluation-1", "evaluation-2", "aged", "noisy"]
    assert len(ev.cases) == 9 * 2 * 5 and len(set(ev.cases)) == len(ev.cases)
    heavy = ev.scenarios["heavy_sea"].load
    assert heavy.periodic_fraction == 0.30 and heavy.periodic_period_s == 4.0
    assert all(c.scenario in sets.SCENARIO_CLASS for c in ev.cases)


def test_the_evaluation_engines_are_as_documented(both):
    _, ev = both
    base = load_engine_params()
    aged = ev.engines["aged"]
    assert aged.friction.kf1 == pytest.approx(1.3 * base.friction.kf1)
    assert aged.combustion.kt4 == pytest.approx(0.97 * base.combustion.kt4)
    assert aged.inertia.engine_kg_m2 == pytest.approx(1.1 * base.inertia.engine_kg_m2)
    assert aged.inertia.load_kg_m2 == pytest.approx(1.1 * base.inertia.load_kg_m2)
    noisy = ev.engines["noisy"]
    assert noisy.sensors.tooth_jitter_us == 6.0 > base.sensors.tooth_jitter_us  # the campaign's high end
    assert to_dict(noisy.replace(sensors={"tooth_jitter_us": base.sensors.tooth_jitter_us})) == to_dict(base)
    # drawn from the campaign's spread as the campaign draws it (hil.campaign.draws), the same every time
    from dataclasses import replace

    from hil.campaign.draws import variant_values
    from hil.campaign.spec import load_spec

    spec = replace(load_spec(sets.CAMPAIGN), seed=sets.EVALUATION_ENGINE_SEED)
    for i, name in enumerate(("evaluation-1", "evaluation-2")):
        e = ev.engines[name]
        for key, v in variant_values(spec, i)["engine"].items():
            sec, _, k = key.partition(".")
            assert getattr(getattr(e, sec), k) == v
            assert v != getattr(getattr(base, sec), k)
    assert ev.scenarios["campaign_sea"] == scenario(spec.scenario, **variant_values(spec, 0)["scenario"])
    tspec = replace(spec, seed=sets.TUNING_ENGINE_SEED)
    assert sets.tuning_set().engines["tuning-2"].friction.kf1 == variant_values(tspec, 1)["engine"]["friction.kf1"]
    again = sets.spread_engines(2, sets.EVALUATION_ENGINE_SEED, prefix="evaluation")
    assert again == {k: v for k, v in ev.engines.items() if k.startswith("evaluation")}


def test_a_bad_engines_file_is_refused_with_the_entry_named(tmp_path):
    f = tmp_path / "engines.toml"
    f.write_text('[old]\nscale = { "friction.kf9" = 1.3 }\n', encoding="utf-8")
    with pytest.raises(TuningError, match=r"\[old\] scale 'friction.kf9'"):
        sets.load_engine_changes(f)
    f.write_text('[old]\nscale = { "friction.kf1" = -1.0 }\n', encoding="utf-8")
    with pytest.raises(TuningError, match=r"\[old\]"):
        sets.load_engine_changes(f)
    f.write_text('[old]\nfactor = 2\n', encoding="utf-8")
    with pytest.raises(TuningError, match="takes description, scale and set"):
        sets.load_engine_changes(f)


def test_j_of_one_configuration_is_the_tuners_j_and_the_classes_average_the_runs(design):
    params = load_engine_params()
    scen = {"load_step": scenario("load_step", hold_s=1.5), "steady": scenario("steady", duration_s=3.0)}
    one = sets._cross("x", scen, (0,), {"nominal": params})
    s = sets.score_set("PID-GS", design, one)
    from controllers.pid import ScheduledPidController

    e = tune.evaluate(lambda: ScheduledPidController(design.params.speeds_rpm, design.pid_schedule), scen,
                      design=design, params=params, seed=0)
    assert s.objective == pytest.approx(e.objective, rel=1e-12)
    two = sets._cross("x", scen, (0, 1), {"nominal": params})
    s2 = sets.score_set("PID-GS", design, two)
    assert s2.objective == pytest.approx(math.fsum(s2.cost.values()) / 2)  # the mean over the two seeds
    cls = s2.by_class()
    assert set(cls) == {"transients", "steady"} and cls["transients"].runs == 2
    lsteps = [c for c in two.cases if c.scenario == "load_step"]
    assert cls["transients"].iae_rpm_s == pytest.approx(sum(s2.iae_rpm_s[c] for c in lsteps) / 2)


def test_the_figures_do_not_depend_on_the_worker_processes(design):
    params = load_engine_params()
    es = sets._cross("x", {"load_step": scenario("load_step", hold_s=1.5)}, (0, 1), {"nominal": params})
    a = sets.score_set("PID-GS", design, es, jobs=1)
    b = sets.score_set("PID-GS", design, es, jobs=2)
    assert a == b


def test_bad_requests_are_refused(design):
    es = sets._cross("x", {"steady": scenario("steady", duration_s=2.0)}, (0,), {"nominal": load_engine_params()})
    with pytest.raises(TuningError, match="unknown governor 'PID-X'"):
        sets.score_set("PID-X", design, es)
    with pytest.raises(TuningError, match="jobs = 0"):
        sets.score_set("PID-GS", design, es, jobs=0)
