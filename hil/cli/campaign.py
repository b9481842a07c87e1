"""``dieselgov campaign SPEC.toml`` and ``dieselgov replay RUN_ID --campaign DIR``: the command line
parses and prints; :mod:`hil.campaign` runs, stores and reports."""

from __future__ import annotations

import os
import sys
from pathlib import Path

MAX_WORKERS = 4 * (os.cpu_count() or 1)  # local worker processes: past a few per core they only contend


def cmd_campaign(args) -> int:
    from hil.campaign.execute import prepare, read_results, run_campaign
    from hil.campaign.report import write_report

    out = args.out if args.out is not None else Path("build/campaign") / Path(args.spec).stem
    spec = prepare(args.spec, out, resume=args.resume, runs=args.runs)
    print(f"campaign {spec.name}: {spec.runs} variants x {len(spec.governors)} governors = "
          f"{spec.runs * len(spec.governors)} runs ({spec.transport}, {spec.scenario}) into {out}")
    try:  # SIGTERM (`kill`) stops it as Ctrl-C does (hil.cli.app): cleanly
        o = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    except KeyboardInterrupt:
        from hil.campaign.execute import done_ids

        print(f"dieselgov campaign: interrupted with {len(done_ids(out))} of {spec.runs * len(spec.governors)} runs "
              f"in {out}; `dieselgov campaign {args.spec} --out {out} --resume` continues", file=sys.stderr)
        return 130
    if o.skipped:
        print(f"resumed: {o.skipped} runs already done, skipped")
    if o.ran:
        print(f"ran {o.ran} runs on {o.workers} worker(s), {o.batch_size} per task, in {o.wall_s:.1f} s: "
              f"{o.runs_per_hour:.0f} runs per hour; {o.failed} failed with an error")
    table = read_results(out)
    for p in write_report(spec, out, table):
        print(f"wrote {p}")
    missing = o.total - table.num_rows
    if missing:
        print(f"dieselgov campaign: {missing} runs not done (--resume continues)", file=sys.stderr)
        return 1
    errors = [e for e in table.column("error").to_pylist() if e is not None]
    if errors and len(errors) == table.num_rows:  # no result at all: the campaign itself failed
        print(f"dieselgov campaign: all {len(errors)} runs failed with an error (the first: {errors[0]}); "
              f"{out / 'report.md'} lists them, `dieselgov replay RUN_ID --campaign {out}` reruns one", file=sys.stderr)
        return 1
    return 0


def cmd_replay(args) -> int:
    from hil.campaign.replay import replay

    r = replay(args.campaign, args.run_id, args.out)
    row = r.row
    if row.get("error") is not None:
        print(f"{args.run_id}: failed: {row['error']}")
        print(row.get("traceback", ""))
    else:
        print(f"{args.run_id}: seed {row['seed']}, verdict {row['verdict_causes']}, IAE {row['m.iae_rpm_s']:.3f} r/min s, "
              f"largest deviation {row['m.max_dev_rpm']:.2f} r/min")
    for p in r.written:
        print(f"wrote {p}")
    if r.stored is None:
        print(f"{args.run_id} is not in the campaign's results yet: nothing to compare")
        return 0
    bad = r.mismatches()
    if bad:
        print("dieselgov replay: the replay differs from the campaign's row:\n  " + "\n  ".join(bad), file=sys.stderr)
        return 1
    print("the replay reproduces the campaign's row exactly (metrics, verdict, criteria)")
    return 0


def add_parsers(sub, t) -> None:
    """The two commands' parsers (``t``: hil.cli.argtypes)."""
    from hil.campaign.execute import SCHEDULER_ENV

    c = sub.add_parser("campaign", help="a robustness campaign: the governors over thousands of engine, design, sea "
                                        "and fault variants on dask.distributed; Parquet results and a report")
    c.add_argument("spec", type=t.input_file("campaign file"), metavar="SPEC.toml",
                   help="the campaign file (campaigns/*.toml)")
    c.add_argument("--out", type=t.output_folder, default=None,
                   help="the campaign folder (default build/campaign/<spec name>)")
    c.add_argument("--workers", type=t.int_in(1, MAX_WORKERS, what="a number of worker processes"), default=None,
                   help=f"worker processes of the local cluster, at most {MAX_WORKERS} (4 per core; more machines: "
                        "--scheduler) (default one per core)")
    c.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help=f"an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (default ${SCHEDULER_ENV}, else a "
                        "local cluster); its workers must see this tree (PYTHONPATH) and build the firmware themselves")
    c.add_argument("--resume", action="store_true", help="continue the campaign in --out: skip the runs done")
    c.add_argument("--runs", type=t.positive_int, default=None,
                   help="variants, in place of the file's campaign.runs (the first N of the same draws)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    r = sub.add_parser("replay", help="rerun one campaign run exactly: its full trace (CSV, MDF4) and plot, its "
                                      "metrics checked against the campaign's row")
    r.add_argument("run_id", metavar="RUN_ID", help="e.g. 00017-DOLMMPC (the report's worst runs name theirs)")
    r.add_argument("--campaign", type=t.input_folder("campaign folder"), required=True, metavar="DIR",
                   help="the campaign folder")
    r.add_argument("--out", type=t.output_folder, default=None, help="where the trace goes (default DIR/replay/RUN_ID)")
