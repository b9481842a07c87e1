"""``python -m hil.campaign.bench SPEC [--runs N] [--workers 1,2]``: how a campaign scales with
workers (``make campaign-scaling``). The first N variants of the campaign file are run afresh on a
LocalCluster of each worker count (the cluster's start-up timed apart); printed: wall time, runs
per hour, speed-up and efficiency against one worker, and the wall time projected for the file's
whole campaign. A benchmark, not a test: the figures depend on the machine and its load."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from hil.campaign.execute import prepare, read_results, run_campaign
    from hil.campaign.spec import load_spec, variant_values
    from plant.scenarios import scenario

    ap = argparse.ArgumentParser(prog="python -m hil.campaign.bench", description=main.__doc__)
    ap.add_argument("spec", type=Path)
    ap.add_argument("--runs", type=int, default=100, help="variants (x governors = runs) per measurement (default 100)")
    ap.add_argument("--workers", default=f"1,{os.cpu_count() or 1}", help="worker counts, comma-separated")
    ap.add_argument("--repeat", type=int, default=1, help="measure each worker count this many times")
    ap.add_argument("--breakdown", action="store_true",
                    help="instead: where a run's time goes, by part of the tree (in this process, cProfile)")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error(f"--runs {args.runs}: need at least 1 variant")
    full = load_spec(args.spec)
    if args.breakdown:
        from hil.campaign.breakdown import print_breakdown

        print_breakdown(full, args.runs)
        return 0
    total = full.runs * len(full.governors)
    base = None
    sim_s = scenario(full.scenario, **variant_values(full, 0)["scenario"]).duration_s  # simulated s a run
    print(f"{args.spec}: {args.runs} variants x {len(full.governors)} governors per measurement, "
          f"{os.cpu_count()} cores; the whole campaign has {total} runs")
    for n in [int(x) for x in args.workers.split(",") if x] * args.repeat:
        out = Path(tempfile.mkdtemp(prefix=f"dg-campaign-{n}w-"))
        try:
            spec = prepare(args.spec, out, resume=False, runs=args.runs)
            o = run_campaign(spec, out, workers=n, progress=False)
            run_wall = sum(read_results(out).column("wall_s").to_pylist())
        finally:
            shutil.rmtree(out, ignore_errors=True)
        rate = o.ran / o.wall_s
        base = base or rate
        print(f"  {n} worker(s): {o.ran} runs in {o.wall_s:.1f} s (+ {o.startup_s:.1f} s cluster start), "
              f"{rate * 3600:.0f} runs per hour, speed-up {rate / base:.2f}, efficiency {rate / base / n * 100:.0f} %, "
              f"{o.failed} failed; {total} runs projected {total / rate / 60:.1f} min")
        # the workers' busy share: the runs' own wall time over the workers' wall time (what the
        # scheduling, the batches' transfer and the Parquet writing leave idle); a run's mean time
        # rising with the workers is the cores' contention (another load, shared caches, clocks)
        print(f"      a run {run_wall / o.ran:.3f} s in its worker ({sim_s / (run_wall / o.ran):.0f}x real time), workers "
              f"busy {run_wall / (o.wall_s * n) * 100:.0f} % of the wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
