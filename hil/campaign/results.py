"""A campaign's results as Parquet: one file per batch in ``DIR/results/``, every file of the one
schema the campaign file fixes (:func:`result_schema`), so that the folder is one dataset for any
reader (``pandas.read_parquet(DIR/results)``, ``pyarrow.dataset``, a duckdb glob), a batch whose
runs all failed included: its metric and verdict columns are there, null.

The columns, in order: ``run_id``, ``index``, ``governor``, ``seed``; ``p.<group>.<key>`` for every
key of the spread (the type its values have); ``m.<metric>`` (:data:`hil.campaign.spec.METRICS`);
``verdict``, ``verdict_causes``, ``verdict_pass``, the verdict's figures ``verdict_off_share``,
``verdict_off_time_share``, ``verdict_longest_excursion_s`` (:class:`hil.loop.verdict.Verdict`), ``sim_s``; with a type test, ``tt.<event>.<criterion>``
and its ``.ok`` (:data:`TYPETEST_CRITERIA`); ``c.<metric>.ok`` for each of the campaign's criteria;
``error``, ``traceback``, ``wall_s``.

A file that cannot be read (empty, cut short, not Parquet, another table) is a
:class:`CampaignError` naming it and the way out, never a reader's exception.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from hil.campaign.spec import METRICS, CampaignError, CampaignSpec
from hil.files import write_atomic

# the criteria hil.typetest.runner.judge gives an event of each kind
TYPETEST_CRITERIA = {"application": ("transient", "recovery", "steady"),
                     "rejection": ("transient", "recovery", "steady", "overspeed")}
_ARROW = {"bool": "bool_", "int": "int64", "float": "float64", "str": "string"}


def results_dir(out: Path) -> Path:
    return Path(out) / "results"


def result_schema(spec: CampaignSpec):
    """The one pyarrow schema of every result file of ``spec`` (see the module docstring).

    Parameters
    ----------
    spec : CampaignSpec
        the campaign.

    Returns
    -------
    pyarrow.Schema
        the columns in order.
    """
    import pyarrow as pa

    f = pa.field
    cols = [f("run_id", pa.string()), f("index", pa.int64()), f("governor", pa.string()), f("seed", pa.int64())]
    for group, ds in spec.dists.items():
        cols += [f(f"p.{group}.{k}", getattr(pa, _ARROW[d.value_type])()) for k, d in ds.items()]
    cols += [f(f"m.{m}", pa.float64()) for m in METRICS]
    cols += [f("verdict", pa.string()), f("verdict_causes", pa.string()), f("verdict_pass", pa.bool_()),
             f("verdict_off_share", pa.float64()), f("verdict_off_time_share", pa.float64()),
             f("verdict_longest_excursion_s", pa.float64()), f("sim_s", pa.float64())]
    if spec.typetest is not None:
        for e in spec.typetest.events:
            for c in TYPETEST_CRITERIA[e.kind]:
                cols += [f(f"tt.{e.name}.{c}", pa.float64()), f(f"tt.{e.name}.{c}.ok", pa.bool_())]
    cols += [f(f"c.{c.metric}.ok", pa.bool_()) for c in spec.criteria]
    cols += [f("error", pa.string()), f("traceback", pa.string()), f("wall_s", pa.float64())]
    return pa.schema(cols)


def write_batch(out: Path, spec: CampaignSpec, rows: list[dict]) -> Path:
    """One batch's rows as a Parquet file of the campaign's schema, written whole or not at all.

    Parameters
    ----------
    out : pathlib.Path
        the campaign folder.
    spec : CampaignSpec
        the campaign.
    rows : list of dict
        the rows (:func:`hil.campaign.runner.run_row`'s).

    Returns
    -------
    pathlib.Path
        the file written.

    Raises
    ------
    CampaignError
        a row with a column the schema does not have.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = result_schema(spec)
    extra = sorted({k for r in rows for k in r} - set(schema.names))
    if extra:  # a row the schema does not describe: the schema is out of step with the runner
        raise CampaignError(f"result columns {', '.join(extra)} are not in the campaign's schema "
                            "(hil.campaign.results.result_schema)")
    table = pa.Table.from_pylist(rows, schema=schema)
    name = hashlib.sha1(",".join(r["run_id"] for r in rows).encode()).hexdigest()[:12]
    path = results_dir(out) / f"batch-{rows[0]['run_id']}-{name}.parquet"
    return write_atomic(path, lambda tmp: pq.write_table(table, tmp))


def _read(path: Path, columns: list[str] | None = None):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError, KeyError, ValueError) as exc:
        why = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), type(exc).__name__)
        raise CampaignError(f"{path}: not a result file of a campaign ({why}): move it out of the folder; "
                            "`--resume` then runs its runs again") from None
    if "run_id" not in table.column_names:
        raise CampaignError(f"{path}: not a result file of a campaign (no run_id column): move it out of the folder")
    return table


def done_ids(out: Path) -> set[str]:
    """The run ids already in the results (a file being written is under a temporary name).

    Parameters
    ----------
    out : pathlib.Path
        the campaign folder.

    Returns
    -------
    set of str
        the run ids.

    Raises
    ------
    CampaignError
        a result file that cannot be read.
    """
    ids: set[str] = set()
    for f in sorted(results_dir(out).glob("*.parquet")):
        ids.update(_read(f).column("run_id").to_pylist())
    return ids


def read_results(out: Path):
    """Every result row of the campaign in ``out`` as one pyarrow Table, sorted by run id.

    A run found twice is an error (resumes never write one twice). Files of an older version's
    schema (a failed batch without the metric columns) are read too.

    Parameters
    ----------
    out : pathlib.Path
        the campaign folder.

    Returns
    -------
    pyarrow.Table
        the rows.

    Raises
    ------
    CampaignError
        no results, a file that cannot be read, files that do not make one table, a run twice.
    """
    import pyarrow as pa

    files = sorted(results_dir(out).glob("*.parquet"))
    if not files:
        raise CampaignError(f"{out}: no results (run `dieselgov campaign SPEC --out {out}` first)")
    try:
        table = pa.concat_tables([_read(f) for f in files], promote_options="permissive")
    except pa.ArrowException as exc:
        raise CampaignError(f"{out}: the result files do not make one table ({exc}): the folder holds files of "
                            "another campaign") from None
    ids = table.column("run_id").to_pylist()
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})[:5]
        raise CampaignError(f"{out}: run ids found twice in the results: {', '.join(dup)}")
    return table.take(pa.compute.sort_indices(table, [("run_id", "ascending")]))
