"""The campaign report: ``DIR/report.md`` and its PNG plots (matplotlib, Agg).

- runs, failures (each with its error), verdicts per governor;
- the distribution of each metric per governor (box plots; median, 5th and 95th percentile);
- the pass rate of each criterion per governor (the verdict, the campaign's metric limits, each
  type-test criterion) with its 95 % Wilson score interval;
- sensitivity: Spearman's rank correlation of each metric with each varied parameter, per governor
  (a heat map), the strongest named;
- the worst runs of each metric and of each criterion, with the ``dieselgov replay`` that reruns them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hil.campaign.spec import METRICS, CampaignSpec
from hil.files import write_text

Z95 = 1.959963984540054
# metrics where larger is worse (all of METRICS); the worst run of each is its largest value
UNITS = {"iae_rpm_s": "r/min s", "overshoot_pct": "%", "settling_s": "s", "max_dev_rpm": "r/min", "recovery_s": "s",
         "fluct_std_rpm": "r/min", "fluct_p2p_rpm": "r/min", "fuel_g": "g", "fuel_activity_mg": "mg",
         "max_transient_pct": "% of rated", "at_limit_pct": "%"}


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n (95 % by default); (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation of the finite pairs (average ranks for ties); nan when fewer than
    three pairs or either is constant."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return math.nan
    return float(spearmanr(x[ok], y[ok]).statistic)


def replay_command(rid: str, out: Path) -> str:
    return f"dieselgov replay {rid} --campaign {out}"


def _criteria_columns(cols: list[str]) -> list[str]:
    return ["verdict_pass"] + [c for c in cols if c.endswith(".ok")]


def _label(col: str) -> str:
    if col == "verdict_pass":
        return "verdict governed"
    if col.startswith("c."):
        return col[2:-3]
    return col[3:-3] if col.startswith("tt.") else col


def _value_col(col: str) -> str | None:
    """The value a criterion judges (its worst run is the largest), if any."""
    if col.startswith("tt."):
        return col[:-3]
    if col.startswith("c."):
        return "m." + col[2:-3]
    return None


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


class _Results:
    """The result table as columns (lists), with what every section asks of it."""

    def __init__(self, spec: CampaignSpec, t):
        self.df = df = {c: t.column(c).to_pylist() for c in t.column_names}
        self.n = n = t.num_rows
        self.gov_all = np.array(df["governor"])
        self.err = np.array([e is not None for e in df.get("error", [None] * n)])
        self.governors = [g for g in spec.governors if g in set(self.gov_all)]
        self.rid = np.array(df["run_id"])
        self.varied = [f"p.{k}" for k in spec.varied if f"p.{k}" in df]
        self.metrics = [m for m in METRICS if f"m.{m}" in df]
        self.crit = [c for c in _criteria_columns(list(df)) if c in df]

    def col(self, name: str, g: str | None = None, *, ok_only: bool = True) -> np.ndarray:
        """Column ``name`` as floats (None: nan), of governor ``g``'s runs (None: all), without the
        runs that failed with an error (``ok_only``)."""
        v = np.array([np.nan if x is None else x for x in self.df.get(name, [None] * self.n)], dtype=float)
        sel = np.ones(self.n, bool) if g is None else self.gov_all == g
        if ok_only:
            sel &= ~self.err
        return v[sel]


def write_report(spec: CampaignSpec, out: Path, table=None) -> list[Path]:
    """Write the report of the campaign in ``out``.

    Parameters
    ----------
    spec : CampaignSpec
        the campaign.
    out : pathlib.Path
        its folder: ``report.md`` and the PNG plots are written there.
    table : pyarrow.Table, optional
        its results (default: read from ``out``, :func:`hil.campaign.results.read_results`).

    Returns
    -------
    list of pathlib.Path
        the files written, ``report.md`` first.

    Raises
    ------
    CampaignError
        no results in ``out`` or result files that cannot be read.
    """
    import matplotlib

    matplotlib.use("Agg")
    from hil.campaign.execute import read_results

    out = Path(out)
    r = _Results(spec, read_results(out) if table is None else table)
    lines = _head_lines(spec, r)
    lines += _failure_lines(r, out)
    lines += _verdict_lines(r)
    lines += _pass_rate_lines(r)
    written: list[Path] = []
    if r.metrics and r.governors:
        written += _metric_plots(spec, r, out)
        lines += _distribution_lines(r)
    if r.varied and r.metrics and r.governors:
        sens_lines, p = _sensitivity(r, out)
        lines += sens_lines
        written.append(p)
    lines += _worst_lines(r, out)
    lines += _cost_lines(spec, r)
    p = out / "report.md"
    write_text(p, "\n".join(lines))
    return [p, *written]


def _head_lines(spec: CampaignSpec, r: _Results) -> list[str]:
    lines = [f"# Campaign {spec.name}", "",
             f"{spec.source}: {spec.runs} variants x {len(spec.governors)} governors ({', '.join(spec.governors)}), "
             f"transport {spec.transport}, scenario {spec.scenario}, master seed {spec.seed}.", "",
             f"Results: {r.n} of {spec.runs * len(spec.governors)} runs, {int(r.err.sum())} failed with an error.", ""]
    if r.varied:
        lines += ["Varied: " + ", ".join(f"`{v[2:]}`" for v in r.varied) + ".", ""]
    return lines


def _failure_lines(r: _Results, out: Path) -> list[str]:
    err, rid = r.err, r.rid
    if not err.any():
        return []
    lines = ["## Runs that failed with an error", "", "| run | error | replay |", "| --- | --- | --- |"]
    errs = np.array(r.df["error"], dtype=object)
    for i in np.flatnonzero(err)[:50]:
        lines.append(f"| {rid[i]} | {str(errs[i]).replace('|', '/')[:200]} | `{replay_command(rid[i], out)}` |")
    if err.sum() > 50:
        lines.append(f"| ... | {int(err.sum()) - 50} more | |")
    lines.append("")
    return lines


def _verdict_lines(r: _Results) -> list[str]:
    lines = ["## Verdicts", "", "| governor | runs | governed | degraded | lost | error |",
             "| --- | --- | --- | --- | --- | --- |"]
    verdicts = np.array([v if v is not None else "error" for v in r.df.get("verdict", [None] * r.n)], dtype=object)
    for g in r.governors:
        s = r.gov_all == g
        c = {k: int(np.sum(verdicts[s] == k)) for k in ("governed", "degraded", "lost", "error")}
        lines.append(f"| {g} | {int(s.sum())} | {c['governed']} | {c['degraded']} | {c['lost']} | {c['error']} |")
    lines.append("")
    return lines


def _pass_rate_lines(r: _Results) -> list[str]:
    governors = r.governors
    lines = ["## Pass rate per criterion (95 % Wilson interval)", "",
             "A run that failed with an error fails every criterion; a criterion without a limit in the class is "
             "not judged and not counted.", "",
             "| criterion | " + " | ".join(governors) + " |", "| --- |" + " --- |" * len(governors)]
    for c in r.crit:
        cells = []
        for g in governors:
            s = r.gov_all == g
            vals = [r.df[c][i] for i in np.flatnonzero(s)]
            judged = [(v is True) for v, e in zip(vals, r.err[s]) if e or v is not None]
            k, m = sum(judged), len(judged)
            lo, hi = wilson(k, m)
            cells.append(f"{k}/{m} = {100 * k / m:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]" if m else "not judged")
        lines.append(f"| {_label(c)} | " + " | ".join(cells) + " |")
    lines.append("")
    return lines


def _metric_plots(spec: CampaignSpec, r: _Results, out: Path) -> list[Path]:
    """The box plots of every metric and the histograms of the headline ones."""
    import matplotlib.pyplot as plt

    metrics, governors = r.metrics, r.governors
    k = len(metrics)
    ncol = 4
    nrow = math.ceil(k / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4 * ncol, 3 * nrow), squeeze=False)
    for ax, m in zip(axes.flat, metrics):
        data = [r.col(f"m.{m}", g) for g in governors]
        data = [d[np.isfinite(d)] for d in data]
        if any(d.size for d in data):
            ax.boxplot([d if d.size else [np.nan] for d in data], tick_labels=governors, showfliers=True)
        ax.set_title(f"{m} ({UNITS.get(m, '')})", fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[k:]:
        ax.axis("off")
    fig.suptitle(f"{spec.name}: metrics per governor ({r.n} runs)")
    fig.tight_layout()
    box = out / "metrics_box.png"
    fig.savefig(box, dpi=90)
    plt.close(fig)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.2))
    for ax, m in zip(axes, [x for x in ("iae_rpm_s", "max_dev_rpm", "fuel_activity_mg") if x in metrics]):
        for g in governors:
            d = r.col(f"m.{m}", g)
            d = d[np.isfinite(d)]
            if d.size:
                ax.hist(d, bins=min(40, max(5, d.size // 5)), alpha=0.55, label=g)
        ax.set_xlabel(f"{m} ({UNITS.get(m, '')})")
        ax.set_ylabel("runs")
        if ax.get_legend_handles_labels()[0]:  # no finite value of any governor (every run failed): no legend
            ax.legend(fontsize=8)
    fig.tight_layout()
    hist = out / "metrics_hist.png"
    fig.savefig(hist, dpi=90)
    plt.close(fig)
    return [box, hist]


def _distribution_lines(r: _Results) -> list[str]:
    lines = ["## Distributions of the metrics", "", "![box plots](metrics_box.png)", "",
             "![histograms](metrics_hist.png)", "",
             "| metric | governor | median | p5 | p95 | worst | worst run |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for m in r.metrics:
        for g in r.governors:
            d = r.col(f"m.{m}", g)
            ids = r.rid[(r.gov_all == g) & ~r.err]
            fin = np.isfinite(d)
            if not fin.any():
                lines.append(f"| {m} | {g} | - | - | - | - | |")
                continue
            w = int(np.nanargmax(np.where(fin, d, -np.inf)))
            if np.ptp(d[fin]) == 0:  # the same in every run: no worst one
                lines.append(f"| {m} ({UNITS.get(m, '')}) | {g} | {d[w]:.4g} in every run | | | | |")
                continue
            lines.append(f"| {m} ({UNITS.get(m, '')}) | {g} | {np.median(d[fin]):.4g} | {np.percentile(d[fin], 5):.4g} | "
                         f"{np.percentile(d[fin], 95):.4g} | {d[w]:.4g} | {ids[w]} |")
    lines.append("")
    return lines


def _sensitivity(r: _Results, out: Path) -> tuple[list[str], Path]:
    """Spearman's rho of each metric with each varied parameter per governor: the lines and the heat map."""
    import matplotlib.pyplot as plt

    varied, metrics, governors = r.varied, r.metrics, r.governors
    lines = ["## Sensitivity (Spearman rank correlation)", "",
             "Rank correlation of each metric with each varied parameter over the runs of each governor "
             "(|rho| near 1: the metric follows the parameter; the strongest per metric below).", ""]
    fig, axes = plt.subplots(1, len(governors), figsize=(1.2 + 0.9 * len(varied) * len(governors) + 3,
                                                         1.2 + 0.45 * len(metrics)), squeeze=False)
    for ax, g in zip(axes.flat, governors):
        rho = np.array([[spearman(r.col(p, g), r.col(f"m.{m}", g)) for p in varied] for m in metrics])
        im = ax.imshow(np.nan_to_num(rho), vmin=-1, vmax=1, cmap="RdBu_r", aspect="auto")
        ax.set_xticks(range(len(varied)), [v[2:].split(".", 1)[1] for v in varied], rotation=60, ha="right",
                      fontsize=7)
        ax.set_yticks(range(len(metrics)), metrics, fontsize=7)
        for i in range(len(metrics)):
            for j in range(len(varied)):
                if np.isfinite(rho[i, j]):
                    ax.text(j, i, f"{rho[i, j]:.2f}", ha="center", va="center", fontsize=6)
        ax.set_title(g)
        lines += [f"**{g}**", "", "| metric | strongest parameter | rho |", "| --- | --- | --- |"]
        for i, m in enumerate(metrics):
            row = rho[i]
            if np.isfinite(row).any():
                j = int(np.nanargmax(np.abs(np.where(np.isfinite(row), row, 0))))
                lines.append(f"| {m} | `{varied[j][2:]}` | {row[j]:+.2f} |")
        lines.append("")
    fig.colorbar(im, ax=list(axes.flat), shrink=0.8, label="Spearman rho")
    p = out / "sensitivity.png"
    fig.savefig(p, dpi=90, bbox_inches="tight")
    plt.close(fig)
    lines += ["![sensitivity](sensitivity.png)", ""]
    return lines, p


def _worst_of(r: _Results, c: str, s: np.ndarray) -> tuple[int, object] | None:
    """The worst of the runs ``s`` (indices) for criterion ``c`` and the value shown: the largest of
    the value it judges, or for the verdict the largest deviation among those that did not pass."""
    df, n = r.df, r.n
    vcol = _value_col(c)
    if vcol is not None and vcol in df:
        vals = np.array([np.nan if df[vcol][i] is None else df[vcol][i] for i in s], float)
        if not np.isfinite(vals).any():
            return None
        w = s[int(np.nanargmax(np.where(np.isfinite(vals), vals, -np.inf)))]
        return w, df[vcol][w]
    bad = np.array([i for i in s if df[c][i] is False], int)
    pool = bad if bad.size else s
    dev = np.array([np.nan if df.get("m.max_dev_rpm", [None] * n)[i] is None else df["m.max_dev_rpm"][i]
                    for i in pool], float)
    w = pool[int(np.nanargmax(np.where(np.isfinite(dev), dev, -np.inf)))] if np.isfinite(dev).any() else pool[0]
    return w, df.get("verdict_causes", [None] * n)[w]


def _worst_lines(r: _Results, out: Path) -> list[str]:
    lines = ["## Worst runs", "", "The worst run of each criterion per governor (a failing run where there is one), "
             "and the run that replays it.", "",
             "| criterion | governor | run | value | passed | replay |", "| --- | --- | --- | --- | --- | --- |"]
    for c in r.crit:
        for g in r.governors:
            s = np.flatnonzero((r.gov_all == g) & ~r.err)
            if not s.size:
                continue
            worst = _worst_of(r, c, s)
            if worst is None:
                continue
            w, value = worst
            lines.append(f"| {_label(c)} | {g} | {r.rid[w]} | {_fmt(value)} | {_fmt(r.df[c][w])} | "
                         f"`{replay_command(r.rid[w], out)}` |")
    lines.append("")
    return lines


def _cost_lines(spec: CampaignSpec, r: _Results) -> list[str]:
    if "wall_s" not in r.df:
        return []
    w = np.array(r.df["wall_s"], float)
    sim = r.col("sim_s")
    return ["## Cost", "", f"{w.sum():.0f} s of worker time for {r.n} runs ({w.mean():.3f} s a run"
            + (f", {np.nansum(sim) / w.sum():.0f}x real time per worker over the campaign's scenario"
               + (" (the type-test events' closed loops not counted in the simulated time)" if spec.typetest else "")
               if sim.size else "") + ").", ""]
