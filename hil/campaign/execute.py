"""Running a campaign on dask.distributed, and its results as Parquet.

The runs not yet in the results are cut into batches (tasks of several seconds: the per-task
overhead of the scheduler, a few ms, stays small) and submitted to a ``LocalCluster`` of worker
processes (one per core, one thread each) or to an existing scheduler (``scheduler=ADDRESS``, or
``DIESELGOV_SCHEDULER``). The batches are gathered as they complete (``as_completed``): each one's
rows are written at once as one Parquet file in ``DIR/results/`` and released, so memory stays
bounded and an interrupt loses at most the batches in flight. A resume reads the run ids of the
files there and submits only the others; a run that failed is a row with its error (it is not run
again on resume: it is a result, and ``dieselgov replay`` reruns it).

The campaign folder (written once the cluster is reached: a campaign file, a folder or a scheduler
refused leaves nothing behind)::

    DIR/spec.toml          the campaign file, as run (a resume must be given the same one)
    DIR/campaign.json      the command line's changes to it ({"runs": N} from --runs)
    DIR/results/*.parquet  one file per batch, one row per run, one schema (hil.campaign.results)
    DIR/traces/            per-run trace CSVs (keep_traces = true only)
    DIR/report.md, *.png   the report (hil.campaign.report)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from hil.campaign.results import done_ids, read_results, results_dir, write_batch  # noqa: F401 (re-exported)
from hil.campaign.spec import CampaignError, CampaignSpec, load_spec, with_runs
from hil.files import write_text

SCHEDULER_ENV = "DIESELGOV_SCHEDULER"
CONNECT_TIMEOUT_S = 30.0  # to reach an existing scheduler
SPEC_NAME = "spec.toml"
OVERRIDES_NAME = "campaign.json"  # what the command line changed: {"runs": N}
# The local cluster without what only a dashboard shows (there is none): the workers' sampling
# profiler (their task thread's stack every 10 ms) off, the system monitor, the event loops' tick
# and the memory monitor slower. On this 2-core machine they took about a quarter of a campaign's
# CPU (the scheduler's process 74 % less, the worker's 15 % less for the same runs; hil/README.md).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "2s",
}
TARGET_TASK_RUNS = 50  # runs per task at most (a 20 s firmware run is about 0.3 s: tasks of ~15 s)


def batch_size(spec: CampaignSpec, todo: int, workers: int) -> int:
    """Runs per task: the spec's, else enough tasks for every worker to get several (load balance)
    and never more than TARGET_TASK_RUNS (progress, and what an interrupt loses)."""
    if spec.batch_size is not None:
        return spec.batch_size
    return max(1, min(TARGET_TASK_RUNS, math.ceil(todo / max(1, workers * 6))))


def prepare(spec_path: Path, out: Path, *, resume: bool, runs: int | None = None) -> CampaignSpec:
    """Validate the spec and the folder, writing nothing.

    A new campaign needs an empty results folder, a resume the same campaign file as the one it
    continues (``runs`` may grow on a resume: more variants). :func:`run_campaign` writes the
    folder once the cluster is reached.

    Parameters
    ----------
    spec_path : pathlib.Path
        the campaign file.
    out : pathlib.Path
        the campaign folder.
    resume : bool
        continue the campaign in ``out``.
    runs : int, optional
        variants, in place of the file's ``campaign.runs``.

    Returns
    -------
    CampaignSpec
        the campaign to run, with its file's text.

    Raises
    ------
    CampaignError
        a malformed file, a folder that holds another campaign's results, a resume of another file.
    """
    spec = load_spec(spec_path)
    out = Path(out)
    text = Path(spec_path).read_text(encoding="utf-8")  # load_spec read it: UTF-8
    saved = out / SPEC_NAME
    have = list(results_dir(out).glob("*.parquet"))
    if have and not resume:
        raise CampaignError(f"{out} already holds {len(have)} result file(s): --resume to continue that campaign, "
                            "or another --out")
    if saved.exists() and resume and _read_text(saved) != text:
        raise CampaignError(f"{out}/{SPEC_NAME} differs from {spec_path}: a resume continues the same campaign file")
    if runs is None and resume:
        runs = _saved_runs(out)
    if runs is not None:
        spec = with_runs(spec, runs)
    if resume and have:
        done_ids(out)  # every result file readable before anything runs
    return dataclasses.replace(spec, text=text)


def write_folder(spec: CampaignSpec, out: Path) -> None:
    """The campaign folder's own files: the campaign file as run and the command line's changes."""
    out = Path(out)
    write_text(out / SPEC_NAME, spec.text)
    write_text(out / OVERRIDES_NAME, json.dumps({"runs": spec.runs}) + "\n")
    results_dir(out).mkdir(parents=True, exist_ok=True)


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CampaignError(f"{path}: not a UTF-8 text file: not a campaign folder's") from None


def _saved_runs(out: Path) -> int | None:
    """The runs the command line gave the campaign in ``out`` (its campaign.json), if any."""
    path = Path(out) / OVERRIDES_NAME
    if not path.exists():
        return None
    try:
        runs = json.loads(_read_text(path)).get("runs")
    except (json.JSONDecodeError, AttributeError):
        runs = "?"
    if runs is not None and (not isinstance(runs, int) or isinstance(runs, bool) or runs < 1):
        raise CampaignError(f"{path} is not what `dieselgov campaign` writes ({{\"runs\": N}}): write it so, or remove it "
                            "(the campaign file's runs then)")
    return runs


def load_campaign(out: Path) -> CampaignSpec:
    """The campaign of the folder ``out``: its kept file with the command line's changes.

    Parameters
    ----------
    out : pathlib.Path
        the campaign folder.

    Returns
    -------
    CampaignSpec
        the campaign.

    Raises
    ------
    CampaignError
        not a campaign folder.
    """
    out = Path(out)
    if not (out / SPEC_NAME).exists():
        raise CampaignError(f"{out}: no {SPEC_NAME}: not a campaign folder (dieselgov campaign SPEC --out {out})")
    spec = load_spec(out / SPEC_NAME)
    runs = _saved_runs(out)
    if runs is not None and runs != spec.runs:
        spec = with_runs(spec, runs)
    return spec


@contextlib.contextmanager
def client_for(scheduler: str | None, workers: int | None) -> Iterator:
    """A ``distributed.Client``: to ``scheduler`` (or ``$DIESELGOV_SCHEDULER``) when given, else
    to a new LocalCluster of ``workers`` processes (default: one per core), one thread each."""
    import logging

    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if address:
        try:
            client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except Exception as exc:  # OSError (refused, timed out), ValueError (a malformed address) and others
            why = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
            given = "--scheduler" if scheduler else f"${SCHEDULER_ENV}"
            raise CampaignError(f"cannot reach the Dask scheduler at {address} ({given}): {why}; start it (`dask "
                                f"scheduler`) or leave out --scheduler (and ${SCHEDULER_ENV}) for a local "
                                "cluster") from None
        with client:
            yield client
        return
    import dask

    n = workers or os.cpu_count() or 1
    logging.getLogger("distributed").setLevel(logging.WARNING)
    with dask.config.set(LOCAL_CLUSTER_CONFIG), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=logging.WARNING) as cluster, Client(cluster) as client:
        yield client


@dataclass
class Outcome:
    """How a campaign went.

    Attributes
    ----------
    total, skipped, ran, failed : int
        the campaign's runs, those already in the results, those run now, those that failed with an error.
    wall_s : float
        the wall time from the cluster being up to the last batch written, s.
    workers, batch_size : int
        the cluster's workers, runs per task.
    startup_s : float
        starting the local cluster (or reaching the scheduler), s.
    """

    total: int
    skipped: int
    ran: int
    failed: int
    wall_s: float
    workers: int
    batch_size: int
    startup_s: float = 0.0  # starting the local cluster (or reaching the scheduler)

    @property
    def runs_per_hour(self) -> float:
        """Runs per hour of wall time (nan when nothing ran)."""
        return self.ran / self.wall_s * 3600.0 if self.wall_s > 0 else math.nan


def run_campaign(spec: CampaignSpec, out: Path, *, workers: int | None = None, scheduler: str | None = None,
                 progress: bool = True, max_batches: int | None = None) -> Outcome:
    """Run every run of ``spec`` not yet in ``out``'s results.

    Parameters
    ----------
    spec : CampaignSpec
        the campaign (:func:`prepare`'s).
    out : pathlib.Path
        the campaign folder.
    workers : int, optional
        worker processes of the local cluster (default one per core).
    scheduler : str, optional
        an existing Dask scheduler's address (default ``$DIESELGOV_SCHEDULER``, else a local cluster).
    progress : bool
        a progress bar.
    max_batches : int, optional
        stop after that many batches are written (an interrupt, for the tests).

    Returns
    -------
    Outcome
        the counts and the wall time.

    Raises
    ------
    CampaignError
        the scheduler cannot be reached, or a result file cannot be read.
    """
    from distributed import as_completed
    from tqdm import tqdm

    from hil.campaign.runner import run_batch

    out = Path(out)
    done = done_ids(out)
    ids = spec.run_ids()
    todo = [r for r in ids if r not in done]
    trace_dir = out / "traces" if spec.keep_traces else None
    t_start = time.perf_counter()
    ran = failed = 0
    with client_for(scheduler, workers) as client:
        t0 = time.perf_counter()  # the cluster is up: the campaign's own wall time from here
        if spec.text:  # made by prepare: the folder is written now that the cluster is reached
            write_folder(spec, out)
        results_dir(out).mkdir(parents=True, exist_ok=True)
        if trace_dir is not None:
            trace_dir.mkdir(exist_ok=True)
        n_workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"])) if todo else 0
        size = batch_size(spec, len(todo), n_workers)
        batches = [todo[i:i + size] for i in range(0, len(todo), size)]
        if not batches:
            return Outcome(len(ids), len(done), 0, 0, 0.0, n_workers, size, t0 - t_start)
        spec_f = client.scatter(spec, broadcast=True)
        futures = [client.submit(run_batch, spec_f, b, str(trace_dir) if trace_dir else None, pure=False,
                                 key=f"campaign-{spec.name}-{b[0]}-{time.time_ns()}") for b in batches]
        bar = tqdm(total=len(todo), unit="run", desc=spec.name, disable=not progress, smoothing=0.1)
        written = 0
        ac = as_completed(futures)
        try:
            for fut in ac:
                rows = fut.result()
                fut.release()
                write_batch(out, spec, rows)
                ran += len(rows)
                failed += sum(r.get("error") is not None for r in rows)
                bar.update(len(rows))
                bar.set_postfix(failed=failed)
                written += 1
                if max_batches is not None and written >= max_batches:
                    break
            wall = time.perf_counter() - t0
        finally:
            bar.close()
            for f in futures:
                f.cancel()
    return Outcome(len(ids), len(done), ran, failed, wall, n_workers, size, t0 - t_start)
