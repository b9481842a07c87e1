"""Issue 24's trade-off plane: each governor family's front of IAE against fuel activity per class of
scenario, on the EVALUATION set (``python -m hil.tuning.fronts``, ``make fronts``).

A family's points are designs its own tuning knob makes:

* the PIDs (PID-GS, PID-W): the global tuner (:func:`hil.tuning.cmaes.tune_family`) at the fuel weights
  :data:`WEIGHTS` of its objective J = Σ IAE + w · fuel activity, each from the packaged gains (one
  restart, a small budget: the packaged gains themselves are the w = 20 point, tuned with the full one);
* DOLMMPC with the paper's weights: γ_u over :data:`GAMMAS` (the weight the MPC tuner moves most);
* DOLMMPC-P (``controllers/design-predictive.toml``): its steady weight γ_u,steady over
  :data:`STEADY_GAMMAS`, the transient weight and the rest as packaged.

Each point is scored on the evaluation set (:mod:`hil.tuning.sets`) per class (transients, sea,
steady, genset): the mean IAE and fuel activity per run. The packaged design of each family is
marked as the chosen one. Written: ``fronts.md`` (every point), ``fronts.csv`` and ``fronts.png`` (a
panel per class, each family's points joined in order of fuel activity, its own non-dominated
points filled).
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from controllers.design import Design
from controllers.design_file import load_design

from hil.tuning import sets
from hil.tuning.pareto import pareto_mask

WEIGHTS = (5.0, 80.0)  # the PID tuner's fuel weights beside the packaged 20
GAMMAS = (0.2, 0.4, 1.0, 2.5, 6.0, 15.0)  # DOLMMPC's gamma_u (the paper's is 0.4)
STEADY_GAMMAS = (3.0, 6.0, 12.0, 24.0, 48.0)  # DOLMMPC-P's gamma_u_steady (packaged 12)
FRONT_BUDGET = 40  # CMA-ES evaluations of the tuning set per off-packaged PID point
FRONT_REFINE = 10


@dataclass(frozen=True)
class FrontPoint:
    """One design of a family on the plane: its label, per class (IAE, fuel activity), chosen or not."""

    family: str
    label: str
    by_class: dict[str, tuple[float, float]]
    chosen: bool


def pid_designs(name: str, design: Design, weights=WEIGHTS, *, budget: int = FRONT_BUDGET,
                refine: int = FRONT_REFINE, jobs: int = 2) -> list[tuple[str, Design, bool]]:
    """The PID family ``name``'s points: the packaged design (w = 20) and one tuning per weight."""
    from hil.tuning.cmaes import tune_family
    from hil.tuning.families import family

    out = [(f"w = {sets.FUEL_WEIGHT:g} (packaged)", design, True)]
    for w in weights:
        t = tune_family(family(name, design), design, sets.tuning_set(), sets.evaluation_set(), weight=w,
                        restarts=1, budget=budget, refine_evals=refine, jobs=jobs, progress=False)
        out.append((f"w = {w:g}", t.design, False))
    return out


def gamma_designs(design: Design, gammas=GAMMAS) -> list[tuple[str, Design, bool]]:
    """DOLMMPC's points over γ_u (the design's own value marked chosen)."""
    own = design.params.gamma_u
    return [(f"gamma_u = {g:g} (packaged)", design, True) if g == own else
            (f"gamma_u = {g:g}", replace(design, params=design.params.replace(mpc={"gamma_u": float(g)})), False)
            for g in sorted({*gammas, own})]


def steady_gamma_designs(design: Design, gammas=STEADY_GAMMAS) -> list[tuple[str, Design, bool]]:
    """DOLMMPC-P's points over γ_u,steady (the design's own value marked chosen)."""
    own = design.params.to_dict()["mpc_options"]["gamma_u_steady"]
    return [(f"gamma_u_steady = {g:g} (packaged)", design, True) if g == own else
            (f"gamma_u_steady = {g:g}",
             replace(design, params=design.params.replace(mpc_options={"gamma_u_steady": float(g)})), False)
            for g in sorted({*gammas, own})]


def score(families: dict[str, tuple[str, list[tuple[str, Design, bool]]]], jobs: int = 2) -> list[FrontPoint]:
    """Every family's points on the evaluation set: ``{family: (registry law, [(label, design, chosen)])}``."""
    ev = sets.evaluation_set()
    out = []
    with sets.SetRunner(jobs) as r:
        for fam, (law, pts) in families.items():
            scores = r.score(law, [d for _, d, _ in pts], ev)
            for (label, _, chosen), s in zip(pts, scores):
                out.append(FrontPoint(fam, label, {k: (c.iae_rpm_s, c.fuel_activity_mg)
                                                   for k, c in s.by_class().items()}, chosen))
    return out


def write(folder: Path, points: list[FrontPoint]) -> list[Path]:
    """``fronts.md``, ``fronts.csv`` and ``fronts.png`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    classes = [k for k in sets.CLASSES if any(k in p.by_class for p in points)]
    md = ["| class | family | design | IAE r/min s | fuel activity mg | on its family's front |",
          "| --- | --- | --- | ---: | ---: | --- |"]
    rows = []
    for k in classes:
        for fam in dict.fromkeys(p.family for p in points):
            pts = [p for p in points if p.family == fam and k in p.by_class]
            mask = pareto_mask([p.by_class[k] for p in pts])
            for p, on in zip(pts, mask):
                iae, fa = p.by_class[k]
                name = f"**{p.label}**" if p.chosen else p.label
                md.append(f"| {k} | {fam} | {name} | {iae:.1f} | {fa:.2f} | {'yes' if on else ''} |")
                rows.append({"class": k, "family": fam, "design": p.label, "chosen": p.chosen,
                             "iae_rpm_s": iae, "fuel_activity_mg": fa, "on_front": bool(on)})
    paths = [folder / "fronts.md", folder / "fronts.csv", folder / "fronts.png"]
    paths[0].write_text("\n".join(md) + "\n")
    with paths[1].open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    _plot(paths[2], points, classes)
    return paths


def _plot(path: Path, points: list[FrontPoint], classes: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.study.figures import save_figure

    fig, axes = plt.subplots(1, len(classes), figsize=(4.2 * len(classes), 4.2), squeeze=False)
    for ax, k in zip(axes[0], classes):
        for fam in dict.fromkeys(p.family for p in points):
            pts = sorted((p for p in points if p.family == fam and k in p.by_class), key=lambda p: p.by_class[k][1])
            xy = [p.by_class[k][::-1] for p in pts]  # (fuel activity, IAE)
            line, = ax.plot([x for x, _ in xy], [y for _, y in xy], "o-", ms=4, lw=1, label=fam)
            for p, (x, y) in zip(pts, xy):
                if p.chosen:
                    ax.plot([x], [y], "*", ms=14, color=line.get_color(), mec="k")
        ax.set_title(k)
        ax.set_xlabel("fuel activity, mg per firing")
        ax.set_ylabel("IAE, r/min s (mean per run)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Evaluation set: IAE against fuel activity per class (star: the packaged design)")
    save_figure(fig, path)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.tuning.fronts", description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", type=Path, default=Path("build/design/design.json"),
                    help="the packaged design (PID-GS, PID-W, their gains)")
    ap.add_argument("--paper", type=Path, default=Path("build/design/paper.json"), help="DOLMMPC with the paper's weights")
    ap.add_argument("--predictive", type=Path, default=Path("build/design/predictive.json"), help="DOLMMPC-P's design")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--out", type=Path, default=Path("build/fronts"), help="output folder (default build/fronts)")
    args = ap.parse_args(argv)
    for p in (args.design, args.paper, args.predictive):
        if not p.is_file():
            ap.error(f"no design file {p}: make claim (or make fronts) identifies them")
    if args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: need at least 1")
    base = load_design(args.design)
    fams = {"PID-GS": ("PID-GS", pid_designs("PID-GS", base, jobs=args.jobs)),
            "PID-W": ("PID-W", pid_designs("PID-W", base, jobs=args.jobs)),
            "DOLMMPC paper": ("DOLMMPC", gamma_designs(load_design(args.paper))),
            "DOLMMPC-P": ("DOLMMPC", steady_gamma_designs(load_design(args.predictive)))}
    for p in write(args.out, score(fams, args.jobs)):
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
