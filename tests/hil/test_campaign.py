"""Robustness campaigns (hil/campaign/): the spec's validation, the derived seeds and draws, a tiny
campaign on a LocalCluster and on a scheduler started separately (identical rows), resume after an
interrupt, a failing run recorded, the replay of a row, the report."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from hil.campaign.execute import done_ids, prepare, read_results, run_campaign
from hil.campaign.spec import CampaignError, load_spec, run_seed, spec_from_dict, variant_values

ROOT = Path(__file__).resolve().parents[2]
TINY = ROOT / "campaigns" / "tiny.toml"
# a run's wall time and traceback are the only fields that may differ between two executions
VOLATILE = ("wall_s", "traceback")


def tiny_text(**campaign: str) -> str:
    text = TINY.read_text()
    extra = "".join(f"{k} = {v}\n" for k, v in campaign.items())
    return text.replace("[campaign]\n", "[campaign]\n" + extra, 1)


def write_spec(tmp_path: Path, name: str = "tiny.toml", **campaign: str) -> Path:
    p = tmp_path / name
    p.write_text(tiny_text(**campaign))
    return p


def rows(out: Path) -> dict[str, dict]:
    t = read_results(out)
    cols = [c for c in t.column_names if c not in VOLATILE]
    return {r["run_id"]: r for r in t.select(cols).to_pylist()}


def raw_tiny() -> dict:
    return tomllib.loads(TINY.read_text())


# ---------------------------------------------------------------------------- the spec --
@pytest.mark.parametrize("change, message", [
    (lambda r: r.update(extra={}), "unknown key(s) extra"),
    (lambda r: r["campaign"].update(workers=3), "[campaign] has unknown key(s) workers"),
    (lambda r: r["engine"].update({"inertia.engine_kg_m2": {"dist": "beta", "a": 1}}), "dist = 'beta'"),
    (lambda r: r["engine"].update({"inertia.engine_kg_m2": {"dist": "uniform", "low": 7.0, "high": 5.0}}),
     "must be below high"),
    (lambda r: r["engine"].update({"inertia.engine_kg_m2": {"dist": "normal", "mean": 6.0}}), "missing: std"),
    (lambda r: r["engine"].update({"inertia.flywheel": 1.0}), "not a key of plant/engine.toml"),
    (lambda r: r["engine"].update({"friction.kf1": {"dist": "uniform", "low": 0.03, "high": 1e9}}),
     "friction.kf1 = 1000000000.0 is out of range"),
    (lambda r: r["design"].update({"mpc.prediction_horizon": 12}), "calibration values of its working page"),
    (lambda r: r["design"].update({"observer_linear.k_h": {"dist": "uniform", "low": 5.0, "high": 30.0}}),
     "outside its write range"),
    (lambda r: r["campaign"].update(governors=["DONMPC"]), "the firmware has no DONMPC"),
    (lambda r: r["campaign"].update(fail_runs=[99]), "campaign.fail_runs"),
    (lambda r: r["scenario"]["params"].update(wave_height_m=2.0), "its parameters are"),
    (lambda r: r.update(faults={"frame_loss": 0.01}), "needs the bus"),
])
def test_spec_refuses_naming_the_key(change, message):
    raw = raw_tiny()
    change(raw)
    with pytest.raises(CampaignError) as err:
        spec_from_dict(raw, source="t.toml")
    assert message in str(err.value)


def test_sample_specs_are_valid():
    for p in (ROOT / "campaigns").glob("*.toml"):
        load_spec(p)


def test_seeds_and_draws_are_derived_and_reproducible():
    spec = load_spec(TINY)
    assert [run_seed(7, i) for i in range(4)] == [run_seed(7, i) for i in range(4)]
    assert len({run_seed(7, i) for i in range(100)}) == 100
    assert run_seed(7, 3) != run_seed(8, 3)
    a = [variant_values(spec, i) for i in range(4)]
    assert a == [variant_values(spec, i) for i in range(4)]
    assert a[0]["engine"] != a[1]["engine"]
    # another key leaves the other keys' draws as they were
    raw = raw_tiny()
    raw["engine"]["friction.kf1"] = {"dist": "uniform", "low": 0.03, "high": 0.04}
    more = spec_from_dict(raw)
    for i in range(4):
        v = variant_values(more, i)
        assert v["engine"]["inertia.engine_kg_m2"] == a[i]["engine"]["inertia.engine_kg_m2"]
        assert v["scenario"] == a[i]["scenario"]


def test_grids_walk_their_full_factorial():
    raw = raw_tiny()
    raw["engine"] = {"inertia.engine_kg_m2": {"dist": "grid", "values": [5.5, 6.5]},
                     "combustion.kt4": {"dist": "grid", "values": [0.90, 0.92]}}
    spec = spec_from_dict(raw)
    got = {(variant_values(spec, i)["engine"]["inertia.engine_kg_m2"], variant_values(spec, i)["engine"]["combustion.kt4"])
           for i in range(4)}
    assert got == {(5.5, 0.90), (6.5, 0.90), (5.5, 0.92), (6.5, 0.92)}
    raw["campaign"]["runs"] = 3
    with pytest.raises(CampaignError, match="not a multiple"):
        spec_from_dict(raw)


# ------------------------------------------------------------------------- running it --
@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The tiny campaign with one variant failing on purpose, on a LocalCluster of 2 processes."""
    tmp = tmp_path_factory.mktemp("campaign")
    spec_path = write_spec(tmp, fail_runs="[1]")
    out = tmp / "local"
    spec = prepare(spec_path, out, resume=False)
    outcome = run_campaign(spec, out, workers=2, progress=False)
    return spec_path, out, outcome


def test_every_run_is_in_the_results_and_the_failing_one_has_its_error(local_run):
    _, out, outcome = local_run
    r = rows(out)
    assert outcome.ran == 8 and len(r) == 8
    assert sorted(r) == load_spec(out / "spec.toml").run_ids()
    for rid, row in r.items():
        if rid.startswith("00001-"):
            assert "DeliberateFailure" in row["error"] and row["verdict"] is None
        else:
            assert row["error"] is None and row["verdict"] == "governed", row
            assert row["m.iae_rpm_s"] > 0
    assert outcome.failed == 2
    assert r["00000-DOLMMPC"]["seed"] == r["00000-PID-GS"]["seed"] == run_seed(7, 0)


def test_resume_after_an_interrupt_gives_the_same_table(local_run, tmp_path):
    spec_path, out, _ = local_run
    part = tmp_path / "part"
    spec = prepare(spec_path, part, resume=False)
    first = run_campaign(spec, part, workers=1, progress=False, max_batches=1)  # interrupted after one batch
    have = done_ids(part)
    assert first.ran == len(have) == 2
    with pytest.raises(CampaignError, match="--resume"):
        prepare(spec_path, part, resume=False)
    spec = prepare(spec_path, part, resume=True)
    second = run_campaign(spec, part, workers=1, progress=False)
    assert second.skipped == 2 and second.ran == 6
    assert rows(part) == rows(out)  # read_results refuses a run id found twice
    other = tmp_path / "other.toml"
    other.write_text(tiny_text(fail_runs="[2]"))
    with pytest.raises(CampaignError, match="differs"):
        prepare(other, part, resume=True)


def test_replay_reproduces_the_row_exactly(local_run, tmp_path):
    from hil.campaign.replay import replay

    _, out, _ = local_run
    r = replay(out, "00002-PID-GS", tmp_path)
    assert r.stored is not None and r.mismatches() == []
    assert r.row["m.iae_rpm_s"] == r.stored["m.iae_rpm_s"]
    names = sorted(p.name for p in r.written)
    assert names == ["00002-PID-GS.png", "00002-PID-GS_trace.csv", "00002-PID-GS_trace.mf4"]
    failed = replay(out, "00001-DOLMMPC", tmp_path / "f")
    assert "DeliberateFailure" in failed.row["error"] and failed.mismatches() == []


def test_report_renders(local_run):
    from hil.campaign.report import wilson, write_report

    spec_path, out, _ = local_run
    written = write_report(load_spec(out / "spec.toml"), out)
    text = (out / "report.md").read_text()
    for heading in ("## Runs that failed with an error", "## Pass rate per criterion", "## Sensitivity",
                    "## Worst runs", "dieselgov replay 0000"):
        assert heading in text
    assert "verdict governed | 3/4 = 75.0 %" in text  # the failing variant fails every criterion
    assert all(p.exists() and p.stat().st_size > 0 for p in written)
    lo, hi = wilson(3, 4)
    assert 0.30 < lo < 0.31 and 0.95 < hi < 0.96


def test_a_scheduler_started_apart_gives_identical_rows(local_run, tmp_path):
    """`dask scheduler` and `dask worker` as processes of their own; the same rows as the LocalCluster."""
    spec_path, out, _ = local_run
    dask = Path(sys.executable).with_name("dask")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(dask), "scheduler", "--scheduler-file", str(sched_file), "--no-dashboard",
                               "--port", "0"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(300):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([str(dask), "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        remote = tmp_path / "remote"
        spec = prepare(spec_path, remote, resume=False)
        o = run_campaign(spec, remote, scheduler=address, progress=False)
        assert o.workers == 2 and o.ran == 8
        assert rows(remote) == rows(out)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_cli_campaign_and_replay(local_run, tmp_path, capsys):
    from hil.cli.app import main

    spec_path, out, _ = local_run
    assert main(["replay", "00003-DOLMMPC", "--campaign", str(out), "--out", str(tmp_path)]) == 0
    assert "reproduces the campaign's row exactly" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.read_text() + "\n[sea]\nheight_m = 2\n")
    assert main(["campaign", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "unknown key(s) sea" in capsys.readouterr().err


def test_type_test_events_give_each_criterion_and_its_pass_rate(tmp_path):
    """A campaign with the rejection of rated load: each criterion's value and pass/fail per run,
    and a pass rate per criterion in the report."""
    from hil.campaign.execute import write_batch
    from hil.campaign.report import write_report
    from hil.campaign.runner import run_row

    raw = raw_tiny()
    raw["campaign"]["runs"] = 2
    raw["typetest"] = {"class": "G2", "events": [{"name": "rejection", "kind": "rejection", "initial_pct": 100.0,
                                                  "final_pct": 0.0, "t_event_s": 1.0, "duration_s": 5.5}]}
    spec = spec_from_dict(raw, source="tt.toml")
    got = [run_row(spec, i, g) for i in range(2) for g in spec.governors]
    for r in got:
        assert r["error"] is None
        for c in ("transient", "recovery", "steady", "overspeed"):
            assert r[f"tt.rejection.{c}"] > 0 and r[f"tt.rejection.{c}.ok"] in (True, False)
        assert 1.0 < r["tt.rejection.overspeed"] < 1.15
    write_batch(tmp_path, got)
    write_report(spec, tmp_path)
    text = (tmp_path / "report.md").read_text()
    assert "| rejection.overspeed |" in text and "| rejection.transient |" in text
    raw["typetest"]["events"][0]["kind"] = "application"
    with pytest.raises(CampaignError, match="wrong way"):
        spec_from_dict(raw)


def test_calibration_is_written_per_run_and_never_leaks(tmp_path):
    """A firmware variant over a calibration value needs no rebuild: it is written into the working
    page after the ECU is made; the next run's ECU starts from the released calibration again."""
    from hil.campaign.runner import run_row

    raw = raw_tiny()
    raw["design"] = {}
    plain = spec_from_dict(raw)
    raw["calibration"] = {"cal.k_h": 31.5}
    tuned = spec_from_dict(raw)
    a = run_row(plain, 0, "DOLMMPC")
    b = run_row(tuned, 0, "DOLMMPC")
    c = run_row(plain, 0, "DOLMMPC")
    assert a["error"] is b["error"] is None
    assert b["m.iae_rpm_s"] != a["m.iae_rpm_s"]
    assert c["m.iae_rpm_s"] == a["m.iae_rpm_s"]
    raw["calibration"] = {"cal.k_x": 1.0}
    with pytest.raises(CampaignError, match="not a writable scalar"):
        spec_from_dict(raw)


def test_runs_from_the_command_line_keep_the_first_draws(tmp_path):
    from hil.campaign.execute import load_campaign

    spec_path = write_spec(tmp_path)
    spec = prepare(spec_path, tmp_path / "c", resume=False, runs=6)
    assert spec.runs == 6 and load_campaign(tmp_path / "c").runs == 6
    small = load_spec(spec_path)
    assert [variant_values(spec, i) for i in range(4)] == [variant_values(small, i) for i in range(4)]


def test_keep_traces_writes_one_trace_per_run_and_none_by_default(tmp_path):
    from hil.campaign.runner import run_batch

    raw = raw_tiny()
    spec = spec_from_dict(raw)
    assert not spec.keep_traces
    got = run_batch(spec, ["00000-DOLMMPC"], str(tmp_path))
    assert got[0]["error"] is None
    assert [p.name for p in tmp_path.iterdir()] == ["00000-DOLMMPC.csv"]
