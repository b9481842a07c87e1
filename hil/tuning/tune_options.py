"""The scheduled weights of DOLMMPC (option c of ``[mpc_options]``, :mod:`controllers.predictive`) tuned
on the MPC tuner's objective and tuning set over a grid: where the values of ``gamma_u_transient``,
``gamma_u_steady``, ``blend_error_rpm`` and ``blend_hold_s`` in ``controllers/design.toml`` come from.

``python -m hil.tuning.tune_options --design build/design/design.json`` prints J per point and the best.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

from controllers.config import DesignError
from controllers.design import Design
from controllers.mpc import DOLMMPC
from plant.params import EngineParams, load_engine_params

from hil.study.ablation import OPTIONS, with_options
from hil.tuning.tune import evaluate, tuning_set

# the grid the scheduled weights' values in design.toml come from (:func:`tune_weights`)
WEIGHT_GRID = {"gamma_u_transient": (0.2, 0.4, 0.8, 1.4), "gamma_u_steady": (3.0, 6.0, 12.0, 24.0),
               "blend_error_rpm": (5.0, 10.0, 15.0, 25.0, 40.0), "blend_hold_s": (0.25, 0.5, 2.0)}


def tune_weights(design: Design, *, grid=None, params: EngineParams | None = None, seed: int = 0,
                 progress=None) -> list[tuple[float, dict]]:
    """The scheduled weights (option c) on the MPC tuner's objective and tuning set, over a grid.

    J = Σ (IAE + 20 fuel activity) over :func:`hil.tuning.tune.tuning_set` with its penalties
    (:func:`hil.tuning.tune.evaluate`), seed 0: the tuners' set and seed, never the reporting seeds.

    Parameters
    ----------
    design : Design
        The design (its DOLMMPC, the other options off).
    grid : dict, optional
        Key -> values (default :data:`WEIGHT_GRID`, 240 points).
    params : EngineParams, optional
        The engine.
    seed : int
        The plant's seed.
    progress : callable, optional
        Called with (J, values) after each point.

    Returns
    -------
    list of (float, dict)
        (J, the point's values), best first.
    """
    grid = grid if grid is not None else WEIGHT_GRID
    params = params if params is not None else load_engine_params()
    scenarios = tuning_set()
    off = {k: 0 for k in OPTIONS}
    out = []
    keys = list(grid)
    for values in itertools.product(*(grid[k] for k in keys)):
        point = dict(zip(keys, values))
        d = with_options(design, **off, scheduled_weights=1, **point)
        j = evaluate(lambda: DOLMMPC(d), scenarios, design=d, params=params, seed=seed).objective
        out.append((j, point))
        if progress is not None:
            progress(j, point)
    return sorted(out, key=lambda r: r[0])


def main(argv=None) -> int:
    """``python -m hil.tuning.tune_options``: the grid, J per point, the five best."""
    ap = argparse.ArgumentParser(prog="python -m hil.tuning.tune_options", description=__doc__.split("\n")[0])
    ap.add_argument("--design", type=Path, default=Path("build/design/design.json"), help="the design file")
    a = ap.parse_args(argv)
    from controllers.design_file import load_design

    try:
        design = load_design(a.design)
    except DesignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ranked = tune_weights(design, progress=lambda j, pt: print(f"J = {j:8.1f}  {pt}", flush=True))
    print("best:", *(f"J = {j:.1f} {pt}" for j, pt in ranked[:5]), sep="\n  ")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
