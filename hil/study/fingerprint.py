"""Digests of closed-loop records, to show that a change to the loop or the plant leaves every
number where it was (a speed-up must be bit-identical: same seed, same record).

A run's digest is a SHA-256 over every column of its record (name, dtype and bytes), its
counters and its verdict; a float controller's ``compute_s`` (the wall time of its step) is left
out, being the one column that is not a function of the seed. The crank-angle trace of an open-loop
engine run (:meth:`plant.engine.CylinderEngine.trace`) is digested the same way.

``python -m hil.study.fingerprint [--write FILE | --check FILE] [--short]`` prints one line per
case, writes the digests to a JSON file, or checks them against one (exit 1 on any difference).
"""

from __future__ import annotations

import hashlib
import json
import sys
from typing import Callable

import numpy as np

# (name, what runs it): the firmware called directly on the campaign's scenarios, a float
# controller at the control point, the bus, a start from rest, the generator set
CASES: tuple[tuple[str, str, str, dict], ...] = (
    ("direct", "DOLMMPC", "periodic_load", {"duration_s": 20.0}),
    ("direct", "PID", "periodic_load", {"duration_s": 20.0}),
    ("direct", "DOLMMPC", "load_step", {}),
    ("direct", "PID", "load_step", {}),
    ("direct", "DOLMMPC", "start", {}),
    ("direct", "DOLMMPC", "accel_decel", {}),
    ("direct", "DOLMMPC", "genset_load", {}),
    ("float", "DOLMMPC", "load_step", {}),
    ("float", "PID", "start", {}),
    ("sil", "DOLMMPC", "steady", {"duration_s": 3.0}),
)
SHORT_S = 3.0  # --short: every case cut to this many simulated seconds


def digest_columns(columns: dict[str, np.ndarray], extra: object = None, skip: tuple[str, ...] = ()) -> str:
    h = hashlib.sha256()
    for name in sorted(columns):
        if name in skip:
            continue
        a = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    if extra is not None:
        h.update(repr(extra).encode())
    return h.hexdigest()


def digest_run(run, *, skip: tuple[str, ...] = ()) -> str:
    """A :class:`hil.loop.record.Run`'s digest: its columns, counters and verdict."""
    return digest_columns(run.columns, (sorted(run.counters.items()), str(run.verdict)), skip)


def run_case(kind: str, controller: str, name: str, changes: dict, seed: int = 0, *,
             short: bool = False) -> str:
    from plant.scenarios import scenario

    sc = scenario(name, **changes)
    if short:
        sc = sc.with_(duration_s=min(sc.duration_s, SHORT_S))
    if kind == "direct":
        from hil.sil.run import run_direct

        return digest_run(run_direct(controller, sc, seed))
    if kind == "sil":
        from hil.sil.run import run_sil

        return digest_run(run_sil(controller, sc, seed).run)
    if kind == "float":
        from controllers.design_file import load_design
        from hil.host.build import DESIGN
        from hil.study.runs import simulate

        return digest_run(simulate(controller, sc, seed, design=load_design(DESIGN)), skip=("compute_s",))
    raise ValueError(f"unknown kind {kind!r}")


def plant_trace_digest(seconds: float = 2.0, seed: int = 0) -> str:
    """The crank-angle trace of the engine open loop at rated fuel with noise (one command per firing)."""
    from plant.engine import CylinderEngine
    from plant.loads import LoadState
    from plant.mvem import equilibrium_fuel_mg
    from plant.params import load_engine_params

    p = load_engine_params()
    fuel, _ = equilibrium_fuel_mg(p, p.rated.speed_rpm, LoadState())
    eng = CylinderEngine(p, seed=seed, fuel_mg=fuel, record=True)
    k = 0
    while eng.time_s < seconds:
        eng.inject(eng.next_cylinder, p.injector.soi_nominal_deg, fuel_mg=fuel * (1.0 + 0.05 * ((k % 7) - 3)))
        eng.advance(120.0 if k % 5 else 6.0)  # odd steps too
        k += 1
    return digest_columns(eng.trace(), (eng.counters,))


def case_key(kind: str, controller: str, name: str, changes: dict) -> str:
    return f"{kind}:{controller}:{name}" + "".join(f":{k}={v}" for k, v in sorted(changes.items()))


def digests(*, short: bool = False, progress: Callable[[str, str], None] | None = None) -> dict[str, str]:
    out = {}
    for case in CASES:
        key = case_key(*case)
        out[key] = run_case(*case, short=short)
        if progress is not None:
            progress(key, out[key])
    out["plant:trace"] = plant_trace_digest()
    if progress is not None:
        progress("plant:trace", out["plant:trace"])
    return out


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m hil.study.fingerprint", description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", help="write the digests to this JSON file")
    g.add_argument("--check", help="compare with the digests of this JSON file")
    ap.add_argument("--short", action="store_true", help=f"every case cut to {SHORT_S:g} s simulated")
    args = ap.parse_args(argv)
    d = digests(short=args.short, progress=lambda k, v: print(f"{v[:16]}  {k}", flush=True))
    if args.write:
        with open(args.write, "w", encoding="utf-8") as f:
            json.dump(d, f, indent=1, sort_keys=True)
            f.write("\n")
    if args.check:
        with open(args.check, encoding="utf-8") as f:
            ref = json.load(f)
        bad = [k for k in ref if d.get(k) != ref[k]]
        print("bit-identical" if not bad else "DIFFERENT: " + ", ".join(bad))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(_main())
