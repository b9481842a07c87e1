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
from tests.support.cli import one_line, run

ROOT = Path(__file__).resolve().parents[3]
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
    (lambda r: (r["campaign"].update(transport="float"), r["design"].update({"pid_window.gain_ratio": 3.0})),
     "[design] pid_window.gain_ratio: PID-W runs on the window of record the design carries"),
])
def test_spec_refuses_naming_the_key(change, message):
    raw = raw_tiny()
    change(raw)
    with pytest.raises(CampaignError) as err:
        spec_from_dict(raw, source="t.toml")
    assert message in str(err.value)


def test_sample_specs_are_valid(pipeline, monkeypatch):
    """Every shipped campaign file loads; one that names a design file made by make (claim_sea.toml:
    build/design/predictive.json, ``make claim-campaign``) gets it made the same way first."""
    from hil.cli.app import main

    monkeypatch.chdir(ROOT)  # a campaign's relative paths are from the folder it runs in
    for p in sorted((ROOT / "campaigns").glob("*.toml")):
        design_file = tomllib.loads(p.read_text())["campaign"].get("design_file")
        if design_file == "build/design/predictive.json" and not (ROOT / design_file).is_file():
            assert main(["identify", "--design-params", str(ROOT / "controllers" / "design-predictive.toml"),
                         "--out", str(ROOT / design_file)]) == 0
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
    write_batch(tmp_path, spec, got)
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
    from hil.campaign.execute import load_campaign, write_folder

    spec_path = write_spec(tmp_path)
    spec = prepare(spec_path, tmp_path / "c", resume=False, runs=6)
    assert not (tmp_path / "c").exists()  # prepare only checks; run_campaign writes the folder
    write_folder(spec, tmp_path / "c")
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


# ------------------------------------------------- issue 22: bad input, and one dataset --
@pytest.mark.parametrize("change, message", [
    (lambda r: r.update(faults={"frame_loss": 1.5}), "faults.frame_loss = 1.5"),
    (lambda r: r.update(faults={"frame_loss": {"dist": "uniform", "low": 0.0, "high": 1.5}}), "[0, 1)"),
    (lambda r: r.update(faults={"corrupt": -0.1}), "faults.corrupt"),
    (lambda r: r.update(faults={"missing_tooth_every": {"dist": "uniform", "low": 10, "high": 40}}),
     "whole numbers"),
    (lambda r: r.update(faults={"cam_loss": 1}), "true or false"),
    (lambda r: r.update(faults={"command_delay_s": "soon"}), "faults.command_delay_s"),
    (lambda r: r.update(effects={"jitter_s": -1e-3}), "effects.jitter_s"),
    (lambda r: r.update(effects={"timer_quantum_us": 0}), "effects.timer_quantum_us"),
    (lambda r: r["campaign"].update(design_file="no/such/design.json"), "design_file"),
    (lambda r: r["scenario"]["params"].update(period_s={"dist": "choice", "values": [1.0, "two"]}), "one type"),
])
def test_spec_refuses_faults_effects_and_files_naming_the_key(change, message):
    raw = raw_tiny()
    raw["campaign"]["transport"] = "sil"
    raw["campaign"]["governors"] = ["DOLMMPC", "PID"]
    change(raw)
    with pytest.raises(CampaignError) as err:
        spec_from_dict(raw, source="t.toml")
    assert message in str(err.value)


def test_a_design_file_is_read_by_the_float_transport_only(tmp_path):
    from hil.host.build import DESIGN

    raw = raw_tiny()
    raw["design"] = {}
    raw["campaign"].update(governors=["DOLMMPC", "PID"], transport="float", design_file=str(DESIGN))
    assert spec_from_dict(raw).design_file == str(DESIGN)
    (tmp_path / "bad.json").write_text("{not json")
    raw["campaign"]["design_file"] = str(tmp_path / "bad.json")
    with pytest.raises(CampaignError, match="design_file"):
        spec_from_dict(raw)
    raw["campaign"].update(transport="direct", governors=["DOLMMPC", "PID-GS"], design_file=str(DESIGN))
    with pytest.raises(CampaignError, match="design_file.*float"):
        spec_from_dict(raw)


@pytest.mark.parametrize("content, says", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a UTF-8 text file"),
    (b"", "campaign.runs"),
    (b"[campaign\nruns = 2\n", "not valid TOML"),
])
def test_an_unreadable_campaign_file_is_one_line_and_makes_no_folder(content, says, tmp_path, capsys):
    spec = tmp_path / "c.toml"
    spec.write_bytes(content)
    rc, _, err = run(["campaign", str(spec), "--out", str(tmp_path / "out")], capsys)
    one_line(rc, err, "dieselgov campaign: error:", str(spec), says)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_frame_loss_out_of_range_is_refused_on_load_by_the_command(tmp_path, capsys):
    spec = tmp_path / "c.toml"
    spec.write_text(TINY.read_text().replace('transport = "direct"', 'transport = "sil"')
                    .replace('"PID-GS"', '"PID"') + "\n[faults]\nframe_loss = 1.5\n")
    rc, _, err = run(["campaign", str(spec), "--out", str(tmp_path / "out")], capsys)
    one_line(rc, err, "faults.frame_loss = 1.5", "[0, 1)")
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_one_line_and_makes_no_folder(tmp_path, capsys, monkeypatch):
    import socket

    import hil.campaign.execute as ex

    monkeypatch.setattr(ex, "CONNECT_TIMEOUT_S", 3.0)
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    rc, _, err = run(["campaign", str(write_spec(tmp_path)), "--out", str(out), "--scheduler",
                      f"tcp://127.0.0.1:{port}", "--quiet"], capsys)
    one_line(rc, err, f"tcp://127.0.0.1:{port}", "--scheduler")
    assert not out.exists()


@pytest.mark.parametrize("bad", [b"", b"PAR1 this is not parquet", b"\x00" * 64])
def test_a_corrupt_result_file_is_one_line_on_resume_and_on_replay(bad, local_run, tmp_path, capsys):
    import shutil

    _, out, _ = local_run
    copy = tmp_path / "c"
    shutil.copytree(out, copy)
    broken = copy / "results" / "batch-zzz.parquet"
    broken.write_bytes(bad)
    rc, _, err = run(["campaign", str(copy / "spec.toml"), "--out", str(copy), "--resume", "--quiet"], capsys)
    one_line(rc, err, str(broken), "--resume")
    rc, _, err = run(["replay", "00002-PID-GS", "--campaign", str(copy), "--out", str(tmp_path / "r")], capsys)
    one_line(rc, err, str(broken))
    assert not (tmp_path / "r").exists() and broken.read_bytes() == bad


def test_a_campaign_whose_runs_all_fail_exits_nonzero_and_says_so(tmp_path, capsys):
    spec = tmp_path / "failing.toml"
    spec.write_text(tiny_text(fail_runs="[0, 1]").replace("runs = 4\n", "runs = 2\n"))
    rc, out, err = run(["campaign", str(spec), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"], capsys)
    assert rc == 1
    assert "all 4 runs failed with an error" in err and "DeliberateFailure" in err, err
    assert (tmp_path / "out" / "report.md").is_file()  # the report says which and why


def test_a_folder_with_a_failed_batch_is_one_dataset(local_run):
    """Every batch has the one schema of the campaign: pandas, pyarrow.dataset and duckdb read the
    results folder whole, a failed batch's rows beside the others (issue 22)."""
    import duckdb
    import pandas as pd
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    from hil.campaign.results import result_schema

    _, out, _ = local_run
    folder = out / "results"
    files = sorted(folder.glob("*.parquet"))
    schemas = {str(pq.read_schema(f)) for f in files}
    assert len(files) == 4 and len(schemas) == 1  # the failed batch (variant 1) included
    assert pq.read_schema(files[0]).equals(result_schema(load_spec(out / "spec.toml")))
    frame = pd.read_parquet(folder)
    assert len(frame) == 8 and frame["error"].notna().sum() == 2 and frame["m.iae_rpm_s"].notna().sum() == 6
    table = ds.dataset(folder, format="parquet").to_table()
    assert table.num_rows == 8 and table.schema.field("error").type == "string"
    con = duckdb.connect()
    n, failed, governed = con.execute(
        f"select count(*), count(error), count(*) filter (where verdict = 'governed') "
        f"from read_parquet('{folder}/*.parquet')").fetchone()
    assert (n, failed, governed) == (8, 2, 6)


def test_a_campaign_applies_every_calibration_write_range_exactly_as_the_a2l_states_it():
    """[calibration] values are refused by the same inclusive limits as xcp --list and the A2L show:
    each end accepted (its raw end), anything beyond refused, nan too."""
    import math

    from hil.campaign.runner import calibration_objects, to_raw
    from hil.xcp.names import physical_limits

    scalars = [o for o in calibration_objects().values() if o["writable"] and o["count"] == 1]
    assert len(scalars) > 15
    for o in scalars:
        lo, hi = physical_limits(o["raw_min"], o["raw_max"], o["frac"])
        assert (to_raw(o["name"], lo), to_raw(o["name"], hi)) == (o["raw_min"], o["raw_max"]), o["name"]
        for v in (math.nextafter(hi, math.inf), math.nextafter(lo, -math.inf), math.nan):
            with pytest.raises(CampaignError, match="outside its write range"):
                to_raw(o["name"], v)


def test_the_local_clusters_workers_run_without_the_dashboards_monitors():
    """The workers of the local cluster get LOCAL_CLUSTER_CONFIG (the sampling profiler off, the
    monitors slower): about a quarter of a campaign's CPU on a 2-core machine went to them."""
    import dask

    from hil.campaign.execute import LOCAL_CLUSTER_CONFIG, client_for

    keys = sorted(LOCAL_CLUSTER_CONFIG)
    with client_for(None, 1) as client:
        seen = list(client.run(lambda: [dask.config.get(k) for k in keys]).values())
    assert seen == [[LOCAL_CLUSTER_CONFIG[k] for k in keys]]
    assert dask.config.get("distributed.worker.profile.enabled") is True  # this process's config left as it was
