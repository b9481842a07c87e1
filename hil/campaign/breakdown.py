"""Where a campaign run's time goes: ``python -m hil.campaign.bench SPEC --breakdown`` (``make
campaign-breakdown``).

The first N variants of the campaign file run in this process, once without and once under
:mod:`cProfile`; every function's own time is put in the part of the tree it belongs to (the engine
model's Python, its compiled kernel, the firmware's C, the firmware's Python wrapper and the
loop...) and a built-in's own time (a numpy or a cffi call) in its callers' parts, in proportion to
what each caller spent in it. The shares are the profile's; the milliseconds are those shares of
the run's time measured without the profiler (the profiler's cost per call weighs the parts with
many small calls more: the figures say where the time goes, to within that).
"""

from __future__ import annotations

import cProfile
import pstats
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# (part, how a function is recognised): the first that matches; a path is relative to the tree
PARTS = (
    ("engine model: compiled kernel", lambda f, n: f == "~" and "pk_" in n),
    ("firmware (C, through cffi)", lambda f, n: f == "~" and "dg_" in n),
    ("engine model (Python, numpy)", lambda f, n: f.startswith("plant/")),
    ("firmware wrapper (hil/host)", lambda f, n: f.startswith("hil/host/")),
    ("closed loop (hil/loop, hil/sil)", lambda f, n: f.startswith(("hil/loop/", "hil/sil/", "hil/canbus/"))),
    ("campaign run: draws, calibration, metrics row", lambda f, n: f.startswith(("hil/campaign/", "hil/typetest/",
                                                                                  "codegen/", "controllers/"))),
)
OTHER = "other (Python library, interpreter)"


def _part(key: tuple) -> str | None:
    filename, _, name = key
    if filename == "~":
        for part, match in PARTS[:2]:
            if match(filename, name):
                return part
        return None  # another built-in: its callers' parts
    try:
        rel = Path(filename).resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return OTHER
    for part, match in PARTS[2:]:
        if match(rel, name):
            return part
    return OTHER


def attribute(stats: pstats.Stats) -> dict[str, float]:
    """Seconds of own time per part (a built-in's own time split over its callers' parts)."""
    raw = stats.stats  # key -> (cc, nc, tt, ct, callers)
    parts: dict[str, float] = {}
    for key, (_, _, tt, _, callers) in raw.items():
        part = _part(key)
        if part is not None:
            parts[part] = parts.get(part, 0.0) + tt
            continue
        spent = {c: v[2] for c, v in callers.items()}  # the time this built-in spent for each caller
        total = sum(spent.values())
        for caller, t in spent.items():
            p = _part(caller) or OTHER
            parts[p] = parts.get(p, 0.0) + (tt * t / total if total > 0 else 0.0)
        if not callers:
            parts[OTHER] = parts.get(OTHER, 0.0) + tt
    return parts


def breakdown(spec, variants: int) -> tuple[float, dict[str, float]]:
    """(a run's wall time s without the profiler, {part: share}) over the first ``variants`` variants
    (both governors each), run in this process after one warm-up pair."""
    from hil.campaign.runner import run_batch
    from hil.campaign.spec import run_id

    ids = [run_id(i, g) for i in range(variants) for g in spec.governors]
    run_batch(spec, [run_id(variants, g) for g in spec.governors])  # builds, caches, imports
    t0 = time.perf_counter()
    rows = run_batch(spec, ids)
    per_run = (time.perf_counter() - t0) / len(ids)
    failed = [r["error"] for r in rows if r["error"]]
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed: {failed[0]}")
    prof = cProfile.Profile()
    prof.enable()
    run_batch(spec, ids)
    prof.disable()
    parts = attribute(pstats.Stats(prof))
    total = sum(parts.values())
    return per_run, {p: t / total for p, t in parts.items()}


def print_breakdown(spec, variants: int) -> None:
    per_run, shares = breakdown(spec, variants)
    print(f"a run's time in this process: {per_run * 1e3:.1f} ms ({variants} variants x {len(spec.governors)} "
          f"governors, after a warm-up pair); by part (cProfile's shares of it):")
    print("| part | ms per run | share |\n| --- | ---: | ---: |")
    for part, share in sorted(shares.items(), key=lambda kv: -kv[1]):
        print(f"| {part} | {share * per_run * 1e3:.1f} | {share * 100:.1f} % |")
