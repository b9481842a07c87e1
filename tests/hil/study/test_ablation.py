"""The ablation of DOLMMPC's options (hil/study/ablation.py): its rows, its table and its command's errors."""

import json

import pytest

from hil.study.ablation import (CHOSEN, OPTIONS, AblationError, ablation_markdown, configurations, main,
                                run_ablation)
from plant.scenarios import scenario


@pytest.fixture(scope="module")
def design():
    from controllers.design_file import GAINS_PATH, attach_gains
    from controllers.identification import identify

    return attach_gains(identify(seed=0), GAINS_PATH)  # PID-GS, as `dieselgov identify` attaches it


def test_each_row_switches_what_its_name_says(design):
    rows = configurations(design)
    assert len(rows) == len(OPTIONS) + 3
    assert all(getattr(rows["DOLMMPC (all off)"].params, k) == 0 for k in OPTIONS)
    for key, label in OPTIONS.items():
        on = {k for k in OPTIONS if getattr(rows[f"+ {label}"].params, k)}
        assert on == {key}
    assert all(getattr(rows["all on"].params, k) == 1 for k in OPTIONS)
    chosen = next(d for n, d in rows.items() if n.startswith("chosen"))
    assert {k for k in OPTIONS if getattr(chosen.params, k)} == set(CHOSEN)


def test_a_small_ablation_gives_figures_and_ratios(design):
    rows = {"DOLMMPC (all off)": configurations(design)["DOLMMPC (all off)"]}
    res = run_ablation(design, seeds=(1,), scenarios={"steady": scenario("steady", duration_s=3.0)}, rows=rows)
    assert set(res["rows"]) == {"PID-GS", "PID-W", "best PID", "DOLMMPC (all off)"}
    cell = res["rows"]["DOLMMPC (all off)"]["steady"]
    assert cell["iae_rpm_s"] > 0 and cell["fuel_activity_mg"] > 0 and cell["failed"] == 0
    # the reference: the tuned PID of the lower IAE, named in its cell
    best = res["rows"]["best PID"]["steady"]
    pid = min(("PID-GS", "PID-W"), key=lambda n: res["rows"][n]["steady"]["iae_rpm_s"])
    assert best["pid"] == pid and best["iae_rpm_s"] == res["rows"][pid]["steady"]["iae_rpm_s"]
    text = ablation_markdown(res)
    ratio = cell["iae_rpm_s"] / best["iae_rpm_s"]
    assert f"| ↳ vs best PID | {ratio:.2f} /" in text and f"({pid})" in text
    gs = ablation_markdown(res, reference="PID-GS")
    assert f"| ↳ vs PID-GS | {cell['iae_rpm_s'] / res['rows']['PID-GS']['steady']['iae_rpm_s']:.2f} /" in gs
    json.dumps(res)  # the .json file's content


def test_no_seeds_or_no_schedule_is_refused(design):
    import dataclasses

    with pytest.raises(AblationError, match="no seeds"):
        run_ablation(design, seeds=())
    with pytest.raises(AblationError, match="no pid_schedule"):
        run_ablation(dataclasses.replace(design, pid_schedule=None), seeds=(1,))


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0,1"], "seed 0 is the tuners'"),
    (["--seeds", "1,x"], "give whole numbers"),
    (["--design", "/nonexistent/design.json"], "cannot read design file"),
])
def test_the_command_refuses_bad_input_in_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()  # nothing half-written
