"""The tuner's trade-off: IAE against fuel activity, one point per evaluated design, the Pareto
front marked (``pareto.png``, ``pareto.csv`` in the tune output folder)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from hil.files import write_text
from hil.tuning.tune_mpc import Point

PARETO_FILES = ("pareto.png", "pareto.csv")


def pareto_mask(xy) -> np.ndarray:
    """Which of the points ``xy`` (n, 2), both coordinates to be minimised, lie on the Pareto front:
    no other point is at least as good in both and better in one. Equal points are all kept."""
    a = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(a)
    keep = np.ones(n, dtype=bool)
    for i in range(n):
        dominated = np.all(a <= a[i], axis=1) & np.any(a < a[i], axis=1)
        keep[i] = not dominated.any()
    return keep


def pareto_csv(points: list[Point], chosen: Point | None = None) -> str:
    """One row per point: kind (search / reference), label, IAE, fuel activity, J, on the front,
    chosen; the MPC params as columns where the point has them."""
    front = pareto_mask([(p.iae_rpm_s, p.fuel_activity_mg) for p in points]) if points else []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["kind", "label", "iae_rpm_s", "fuel_activity_mg", "objective", "pareto", "chosen",
                "gamma_u", "k_h", "c", "prediction_horizon"])
    for p, on in zip(points, front):
        mp = p.params
        w.writerow(["search" if mp is not None else "reference", p.label, f"{p.iae_rpm_s:.4f}",
                    f"{p.fuel_activity_mg:.5f}", f"{p.objective:.4f}", int(bool(on)), int(p == chosen),
                    *(["", "", "", ""] if mp is None else
                      [f"{mp.gamma_u:.6g}", f"{mp.k_h:.6g}", f"{mp.c:.6g}", mp.prediction_horizon])])
    return buf.getvalue()


def plot_pareto(path: Path, search: list[Point], references: list[Point], chosen: Point, *, title: str) -> Path:
    """All searched points, their Pareto front (over the searched and the reference points), the
    references (the paper's weights, the PIDs) labelled, the chosen design highlighted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil.study.figures import save_figure

    allp = list(search) + list(references)
    mask = pareto_mask([(p.iae_rpm_s, p.fuel_activity_mg) for p in allp])
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    ax.scatter([p.fuel_activity_mg for p in search], [p.iae_rpm_s for p in search], s=14, c="0.6",
               label="DOLMMPC designs evaluated")
    front = sorted((p for p, m in zip(allp, mask) if m), key=lambda p: p.fuel_activity_mg)
    ax.plot([p.fuel_activity_mg for p in front], [p.iae_rpm_s for p in front], "-o", color="tab:red", ms=5,
            mfc="none", label="Pareto front")
    markers = {"DOLMMPC (paper)": ("s", "tab:blue"), "PID (SIMC)": ("v", "tab:brown"), "PID-T": ("^", "tab:green"),
               "PID-GS": ("D", "tab:purple")}
    for p in references:
        m, col = markers.get(p.label, ("x", "k"))
        ax.scatter([p.fuel_activity_mg], [p.iae_rpm_s], marker=m, s=60, color=col, zorder=3, label=p.label)
    ax.scatter([chosen.fuel_activity_mg], [chosen.iae_rpm_s], marker="*", s=260, color="gold", edgecolor="k",
               zorder=4, label=f"chosen: {chosen.label}")
    ax.set_xscale("log")
    ax.set_xlabel("mean fuel activity over the set, mg per firing (log)")
    ax.set_ylabel("IAE summed over the set, r/min s")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save_figure(fig, Path(path))


def write_pareto(folder: Path, search: list[Point], references: list[Point], chosen: Point, *, title: str) -> list[Path]:
    """``pareto.png`` and ``pareto.csv`` into ``folder`` (the caller's output folder)."""
    rows = list(search) + list(references)
    return [plot_pareto(folder / "pareto.png", search, references, chosen, title=title),
            write_text(folder / "pareto.csv", pareto_csv(rows, chosen))]
