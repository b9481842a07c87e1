"""The software-study report: every controller over every scenario, a metrics table (Markdown
and CSV) and figures in the manner of the paper's Figs. 7–11."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

from controllers.design import Design
from plant.params import EngineParams
from plant.scenarios import SCENARIO_NAMES, scenario

from hil.canbus import load_database
from hil.files import write_text
from hil.loop.metrics import Metrics, compute
from hil.loop.record import write_mdf
from hil.loop.verdict import Verdict

from hil.study.figures import plt, save_figure
from hil.study.runs import CONTROLLER_NAMES, SIMC_LABEL, TUNED_PIDS, Run, simulate

COLUMNS = (
    ("controller", "controller", "{}"), ("scenario", "scenario", "{}"),
    ("iae_rpm_s", "IAE (r/min s)", "{:.1f}"), ("overshoot_pct", "overshoot (%)", "{:.2f}"),
    ("settling_s", "settling (s)", "{:.2f}"), ("max_dev_rpm", "max deviation (r/min)", "{:.1f}"),
    ("recovery_s", "recovery (s)", "{:.2f}"), ("fluct_std_rpm", "fluctuation std (r/min)", "{:.2f}"),
    ("fluct_p2p_rpm", "fluctuation p-p (r/min)", "{:.2f}"), ("fuel_g", "fuel (g)", "{:.1f}"),
    ("fuel_activity_mg", "fuel activity (mg/firing)", "{:.2f}"), ("max_transient_pct", "max transient (% rated)", "{:.2f}"),
    ("at_limit_pct", "at limit (%)", "{:.1f}"), ("compute_us_mean", "compute mean (us)", "{:.1f}"),
    ("compute_us_max", "compute max (us)", "{:.1f}"),
)
COLORS = {"PID": "tab:gray", "DONMPC": "tab:blue", "DOLMPC": "tab:green", "DOLMMPC": "tab:red",
          "PID-T": "tab:olive", "PID-GS": "tab:brown"}
# with a tuned PID in the runs: each row's IAE against the best tuned PID's on its scenario (after
# every other column, so that the table of a design without tuned PIDs stays as it was)
TUNED_COLUMNS = (("iae_vs_best_tuned", "IAE / best tuned PID's", "{:.2f}"),)


def has_tuned(controllers) -> bool:
    return any(c in TUNED_PIDS for c in controllers)


def law_name(controller: str) -> str:
    """The registry law a run's controller name stands for: a bench run's is the law's with its
    transport's label (``DOLMMPC-SIL``, ``hil/sil/transport.py``), a float run's the law's own."""
    return controller.removesuffix("-SIL")


def label(controller: str, controllers) -> str:
    """How tables and legends name ``controller``: the SIMC PID as the labelled reference when a
    tuned PID is among ``controllers``."""
    return SIMC_LABEL if controller == "PID" and has_tuned(controllers) else controller


def best_tuned(metrics: list[Metrics]) -> dict[str, Metrics]:
    """Per scenario, the tuned PID with the lowest IAE (scenarios without a tuned PID: absent)."""
    best: dict[str, Metrics] = {}
    for m in metrics:
        if law_name(m.controller) in TUNED_PIDS and (m.scenario not in best or m.iae_rpm_s < best[m.scenario].iae_rpm_s):
            best[m.scenario] = m
    return best


def tuned_comparison(metrics: list[Metrics], controller: str = "DOLMMPC") -> str:
    """Markdown: per scenario, ``controller``'s IAE, fuel activity and steady fluctuation as ratios
    to the best tuned PID's (the one with the lowest IAE on that scenario); "" without tuned PIDs."""
    best = best_tuned(metrics)
    rows = [m for m in metrics if m.controller == controller and m.scenario in best]
    if not rows:
        return ""

    def ratio(a: float, b: float) -> str:
        return f"{a / b:.2f}" if b > 0 else "n/a"

    lines = [f"\n## {controller} against the best tuned PID\n",
             f"Per scenario the tuned PID with the lowest IAE ({', '.join(TUNED_PIDS)}, from `dieselgov tune`); "
             f"ratios below 1: {controller} better.\n",
             f"| scenario | best tuned PID | its IAE (r/min s) | {controller} IAE (r/min s) | IAE ratio | "
             "fuel activity ratio | fluctuation std ratio |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for m in rows:
        b = best[m.scenario]
        lines.append(f"| {m.scenario} | {b.controller} | {b.iae_rpm_s:.1f} | {m.iae_rpm_s:.1f} | "
                     f"{ratio(m.iae_rpm_s, b.iae_rpm_s)} | {ratio(m.fuel_activity_mg, b.fuel_activity_mg)} | "
                     f"{ratio(m.fluct_std_rpm, b.fluct_std_rpm)} |")
    return "\n".join(lines) + "\n"


def bound_section(bounds, runs, metrics: list[Metrics], goal: float = 0.7) -> str:
    """Markdown: per scenario with discrete events, the limiter's lower bound on the IAE
    (:mod:`hil.study.bound`) against the best tuned PID's and DOLMMPC's; "" without bounds or tuned PIDs."""
    best = best_tuned(metrics)
    rows = [b for b in bounds.values() if b is not None and b.scenario in best]
    if not rows:
        return ""
    lines = ["\n## What the limiter leaves: a lower bound on the IAE\n",
             "From each event (closed-loop entry, load on or off, telegraph move) a *limit governor* gives the most "
             "fuel the limiter allows (smoke limit on the boost, u_max), or none, until the speed first reaches the "
             "reference: no governor recovers faster on this plant, so its IAE over those windows bounds every "
             f"governor's IAE from below (hil/study/bound.py). *Lowest ratio*: bound / best tuned PID's IAE, the "
             f"smallest IAE ratio any governor can reach; above {goal:g} the limiter alone rules the goal out. "
             "*Check*: the least IAE any governor of the study had within the windows, over the bound (about 1 "
             "or more where the plant is monotone as assumed).\n",
             "| scenario | windows | bound (r/min s) | best tuned PID, IAE | DOLMMPC IAE | lowest ratio | "
             f"goal {goal:g} reachable | check |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    mpc = {m.scenario: m for m in metrics if m.controller == "DOLMMPC"}
    for b in rows:
        bt = best[b.scenario]
        inside = [b.in_windows(r) for (c, s), r in runs.items() if s == b.scenario]
        check = f"{min(inside) / b.bound_iae_rpm_s:.2f}" if inside and b.bound_iae_rpm_s > 0 else "n/a"
        lo = b.bound_iae_rpm_s / bt.iae_rpm_s if bt.iae_rpm_s > 0 else float("nan")
        m = mpc.get(b.scenario)
        mpc_iae = f"{m.iae_rpm_s:.1f}" if m is not None else "n/a"
        lines.append(f"| {b.scenario} | {len(b.windows)} | {b.bound_iae_rpm_s:.1f} | {bt.controller} {bt.iae_rpm_s:.1f} | "
                     f"{mpc_iae} | {lo:.2f} | {'yes' if lo <= goal else 'NO'} | {check} |")
    return "\n".join(lines) + "\n"


def run_all(design: Design, params: EngineParams, *, seed: int = 0, controllers=CONTROLLER_NAMES,
            scenarios=SCENARIO_NAMES, progress: bool = True) -> dict[tuple[str, str], Run]:
    from tqdm import tqdm

    jobs = [(c, s) for s in scenarios for c in controllers]
    runs = {}
    bar = tqdm(jobs, desc="study", unit="run", disable=not progress)
    for c, s in bar:
        bar.set_postfix_str(f"{c} / {s}")
        runs[(c, s)] = simulate(c, scenario(s), seed, design=design, params=params)
    return runs


VERDICT_COLUMNS = (("verdict", "verdict"), ("passed", "passed (expected)"))


def verdict_cells(v: Verdict | None) -> dict[str, str]:
    """The verdict columns of a run: its summary, and whether it passed against its expectation."""
    if v is None:
        return {"verdict": "(none)", "passed": "NO (no verdict)"}
    return {"verdict": v.summary(), "passed": f"{'yes' if v.passed else 'NO'} ({v.expect})"}


def metrics_table(metrics: list[Metrics], verdicts: list[Verdict | None] | None = None, *,
                  tuned: bool = False) -> tuple[str, str]:
    """(Markdown, CSV) of the metrics; with ``verdicts`` (one per row) a verdict and a passed
    column after the scenario. ``tuned``: the SIMC PID labelled as the reference in the Markdown,
    and at the end the :data:`TUNED_COLUMNS` (each row's IAE over the best tuned PID's on its
    scenario; empty where the scenario has none)."""
    keys = [(k, h) for k, h, _ in COLUMNS]
    if verdicts is not None:
        keys[2:2] = VERDICT_COLUMNS
    fmts = {k: fmt for k, _, fmt in COLUMNS} | {k: "{}" for k, _ in VERDICT_COLUMNS}
    best = best_tuned(metrics) if tuned else {}
    if tuned:
        keys += [(k, h) for k, h, _ in TUNED_COLUMNS]
        fmts |= {k: fmt for k, _, fmt in TUNED_COLUMNS}
    head = "| " + " | ".join(h for _, h in keys) + " |"
    rule = "| " + " | ".join("---" for _ in keys) + " |"
    rows = []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([k for k, _ in keys])
    for i, m in enumerate(metrics):
        d = m.to_dict() | (verdict_cells(verdicts[i]) if verdicts is not None else {})
        if tuned:
            b = best.get(m.scenario)
            d["iae_vs_best_tuned"] = m.iae_rpm_s / b.iae_rpm_s if b is not None and b.iae_rpm_s > 0 else ""
        md_d = d | ({"controller": SIMC_LABEL} if tuned and law_name(m.controller) == "PID" else {})
        rows.append("| " + " | ".join((fmts[k].format(md_d[k]) if md_d[k] != "" else "").replace("|", "/")
                                      for k, _ in keys) + " |")
        w.writerow([d[k] if isinstance(d[k], str) else f"{d[k]:.6g}" for k, _ in keys])
    return "\n".join([head, rule, *rows]) + "\n", buf.getvalue()


def failed_runs(runs) -> list[str]:
    """``controller / scenario: verdict`` of every run that failed its verdict."""
    out = []
    for r in runs:
        v = r.verdict
        if v is None or not v.passed:
            out.append(f"{r.controller} / {r.scenario.name}: {v if v is not None else 'no verdict'}")
    return out


def verdict_status(command: str, runs) -> int:
    """A command's exit status from its runs' verdicts: 0 if every run passed; else 1, after
    printing to stderr which runs failed and how."""
    runs = list(runs)
    failed = failed_runs(runs)
    if not failed:
        return 0
    print(f"dieselgov {command}: {len(failed)} of {len(runs)} runs failed their verdict:\n  " + "\n  ".join(failed),
          file=sys.stderr)
    return 1


def fig_observers(runs, out: Path) -> list[Path]:
    """Figs. 7 and 8: observed speed and disturbance of the nonlinear DO (in DONMPC) and of the
    linear DO (in DOLMMPC) over start, first loading, acceleration/deceleration, periodic load."""
    written = []
    for ctrl, fig_no, label in (("DONMPC", 7, "nonlinear DO (eq 25)"), ("DOLMMPC", 8, "linear DO (eq 42)")):
        names = [s for s in ("start", "first_loading", "accel_decel", "periodic_load") if (ctrl, s) in runs]
        if not names:
            continue
        fig, ax = plt.subplots(2, len(names), figsize=(4.2 * len(names), 6), squeeze=False)
        for col, s in enumerate(names):
            r = runs[(ctrl, s)]
            ax[0, col].plot(r.t_s, r.speed_rpm, lw=0.7, color="k", label="measured speed")
            ax[0, col].plot(r.t_s, r.z1, lw=1.0, color="tab:orange", label="observed speed $\\hat z_1$")
            ax[0, col].set_title(s)
            ax[1, col].plot(r.t_s, r.z2, lw=1.0, color="tab:purple")
            ax[1, col].set_xlabel("time (s)")
            for a in ax[:, col]:
                a.grid(alpha=0.3)
        ax[0, 0].set_ylabel("speed (r/min)")
        ax[1, 0].set_ylabel("observed disturbance $\\hat z_2$ (r/min/s)")
        ax[0, 0].legend(fontsize=7)
        fig.suptitle(f"Fig. {fig_no}: observation effect of the {label}")
        fig.tight_layout()
        written.append(save_figure(fig, out / f"fig{fig_no}_observer_{'nonlinear' if fig_no == 7 else 'linear'}.png"))
    return written


def _speed_panel(ax, runs, s, controllers, *, window=None):
    ref_drawn = False
    for c in controllers:
        r = runs.get((c, s))
        if r is None:
            continue
        sel = slice(None) if window is None else (r.t_s >= window[0]) & (r.t_s <= window[1])
        if not ref_drawn:
            ax.plot(r.t_s[sel], r.ref_rpm[sel], "k--", lw=0.8, label="reference")
            ref_drawn = True
        ax.plot(r.t_s[sel], r.speed_rpm[sel], lw=0.9, color=COLORS.get(c), label=label(c, controllers))
    ax.set_title(s)
    ax.grid(alpha=0.3)


def fig_control(runs, out: Path, controllers=CONTROLLER_NAMES, *, numbers=(9, 10, 11),
                label: str = "software simulation", prefix: str = "") -> list[Path]:
    """Figs. 9–11 (or, for the bench, 13–14): speed of the controllers over all conditions, near
    the reference in acceleration and deceleration, and in start/first loading, load step,
    periodic load, steady. ``numbers``: the figure numbers (None: that figure is not drawn)."""
    written = []
    n_all, n_acc, n_multi = numbers
    names = [s for s in SCENARIO_NAMES if any((c, s) in runs for c in controllers)]
    if n_all is not None and names:
        fig, axs = plt.subplots(len(names), 1, figsize=(11, 2.4 * len(names)), squeeze=False)
        for ax, s in zip(axs[:, 0], names):
            _speed_panel(ax, runs, s, controllers)
            ax.set_ylabel("r/min")
        axs[0, 0].legend(fontsize=7, ncol=5)
        axs[-1, 0].set_xlabel("time (s)")
        fig.suptitle(f"Fig. {n_all}: control effect under all operating conditions ({label})")
        fig.tight_layout()
        written.append(save_figure(fig, out / f"{prefix}fig{n_all}_all_conditions.png"))

    if n_acc is not None and any((c, "accel_decel") in runs for c in controllers):
        sc = scenario("accel_decel")
        steps = [(t, s) for t, s in sc.telegraph.commands][:4]
        fig, axs = plt.subplots(1, len(steps), figsize=(4 * len(steps), 3.6), squeeze=False)
        prev = sc.telegraph.initial_rpm
        for ax, (t_cmd, target) in zip(axs[0], steps):
            t_end = t_cmd + abs(target - prev) / sc.telegraph.ramp_rpm_per_s
            _speed_panel(ax, runs, "accel_decel", controllers, window=(t_end - 0.7, t_end + 2.0))
            ax.set_ylim(target - 15, target + 15)
            ax.set_title(f"{prev:.0f} -> {target:.0f} r/min")
            ax.set_xlabel("time (s)")
            prev = target
        axs[0, 0].set_ylabel("speed (r/min)")
        axs[0, 0].legend(fontsize=7)
        fig.suptitle(f"Fig. {n_acc}: near the reference in acceleration and deceleration ({label})")
        fig.tight_layout()
        written.append(save_figure(fig, out / f"{prefix}fig{n_acc}_accel_decel.png"))

    panels = [s for s in ("first_loading", "load_step", "periodic_load", "steady") if any((c, s) in runs for c in controllers)]
    if n_multi is not None and panels:
        fig, axs = plt.subplots(2, 2, figsize=(12, 7), squeeze=False)
        for ax, s in zip(axs.ravel(), panels):
            _speed_panel(ax, runs, s, controllers)
            r0 = scenario(s).telegraph.initial_rpm
            span = 25 if s == "steady" else 120
            ax.set_ylim(r0 - span, r0 + span * 0.6)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("speed (r/min)")
        axs[0, 0].legend(fontsize=7)
        fig.suptitle(f"Fig. {n_multi}: control effect under multiple operating conditions ({label})")
        fig.tight_layout()
        written.append(save_figure(fig, out / f"{prefix}fig{n_multi}_multiple_conditions.png"))
    return written


# what a report writes into its folder (hil.files.output_folder: other entries, e.g. the figures
# of `dieselgov demo`, are kept when the report replaces its results)
REPORT_FILES = ("metrics.md", "metrics.csv", "fig7_*", "fig8_*", "fig9_*", "fig10_*", "fig11_*", "*_trace.mf4")


def write_traces(runs, out: Path) -> list[Path]:
    """Every run's trace as MDF4 (:func:`hil.loop.record.write_mdf`: units, conversions) into
    ``out``, as ``<controller>_<scenario>_trace.mf4``; the paths written."""
    return [write_mdf(out / f"{c}_{s}_trace.mf4", run) for (c, s), run in runs.items()]


def write_report(runs, out: Path, bounds=None) -> list[Path]:
    """The study's metrics (Markdown, CSV) and figures into ``out``; ``bounds``: scenario -> the
    limiter's bound (:func:`hil.study.bound.limiter_bound`), tabled against the tuned PIDs."""
    metrics = [compute(r) for r in runs.values()]
    controllers = list(dict.fromkeys(c for c, _ in runs))
    tuned = has_tuned(controllers)
    md, csv_text = metrics_table(metrics, [r.verdict for r in runs.values()], tuned=tuned)
    title = "# dieselgov software study: metrics of every controller over every scenario\n\n"
    notes = (
        "\nSpeeds are per-firing measurements; overshoot and settling use the cycle mean (6 firings). "
        "IAE over the closed-loop part. Fluctuation: the last 3 s of each run. "
        "Fuel activity: mean |u(k) - u(k-1)| per closed-loop firing. Max transient: the largest |cycle-mean speed "
        "- reference| in % of rated speed, from the first firing within 1 % of the reference on. "
        "Compute: wall time of the controller's step on this machine (Python, float). "
        "Verdict: governed / degraded / lost and its causes (hil/loop/verdict.py), against the run's expectation.\n"
    )
    if tuned:
        notes += (f"\n{SIMC_LABEL}: the PID set by the SIMC rules on the identified model, kept "
                  "as the textbook reference; PID-T: one gain set and PID-GS: gains per reference speed, tuned over "
                  "closed loops by `dieselgov tune` (hil/tuning/tune.py); PID-W: PID-GS on a speed-error window with "
                  "a gain ratio outside it (controllers/pid_window.py). IAE / best tuned PID's: the row's IAE over the "
                  "lowest IAE of the tuned PIDs on its scenario.\n" + tuned_comparison(metrics)
                  + bound_section(bounds or {}, runs, metrics))
    written = [write_text(out / "metrics.md", title + md + notes), write_text(out / "metrics.csv", csv_text)]
    written += fig_observers(runs, out)
    written += fig_control(runs, out, controllers)
    return written




# ------------------------------------------------------------------------ bench figures

PLANT_GOAL_X = 200.0  # the engine model's speed goal, x real time
SIL_GOAL_X = 20.0  # the SIL's speed goal on one core at rated speed, x real time (issue 12)
# a robustness campaign (issue 16): 10 000 runs of 20 s in 15 min on 2 cores, ~111 x real time a core
CAMPAIGN_RUNS, CAMPAIGN_RUN_S, CAMPAIGN_BUDGET_S, CAMPAIGN_CORES = 10_000, 20.0, 900.0, 2
DIRECT_GOAL_X = CAMPAIGN_RUNS * CAMPAIGN_RUN_S / (CAMPAIGN_BUDGET_S * CAMPAIGN_CORES)


def bench_plant_heading(params: EngineParams, *, resolution_deg: float) -> str:
    """The heading of the engine model's figures in ``dieselgov bench``."""
    return (f"cylinder-by-cylinder model, {resolution_deg:g} deg resolution, {params.rated.speed_rpm:g} r/min, "
            f"rated fuel on the propeller curve, one core")


def bench_plant_line(r, *, record: bool, repeats: int) -> str:
    """One :class:`hil.study.bench.PlantBench` (with the crank-angle trace or not) against its goal."""
    what = "with crank-angle trace" if record else "stepping only (no trace)"
    verdict = "meets" if r.realtime_factor >= PLANT_GOAL_X else "MISSES"
    return (f"  {what:26s} {r.realtime_factor:6.1f} x real time median, {r.best_realtime_factor:6.1f} x best of "
            f"{repeats}, {r.cpu_realtime_factor:6.1f} x per CPU second  ({r.us_per_firing:5.1f} us per firing; "
            f"{r.simulated_s:.1f} s simulated per run)  {verdict} the {PLANT_GOAL_X:.0f}x goal")


def bench_sil_line(params: EngineParams, sil: dict) -> str:
    """:func:`hil.study.bench.bench_sil`'s figures against the SIL's goal (the bit rate is the DBC's),
    then where the wall time went, by part."""
    verdict = "meets" if sil["realtime_factor"] >= SIL_GOAL_X else "MISSES"
    kbit_s = load_database().buses[0].baudrate / 1000
    head = (f"SIL over the python-can {sil['interface']} bus at {params.rated.speed_rpm:g} r/min (DOLMMPC firmware): "
            f"{sil['realtime_factor']:.1f} x real time ({sil['cpu_realtime_factor']:.1f} x per CPU second), "
            f"{sil['frames_per_wall_s']:.0f} frames per wall second ({sil['frames_per_sim_s']:.0f} per simulated "
            f"second, bus load {sil['bus_load_pct']:.1f} % of {kbit_s:g} kbit/s)  {verdict} the {SIL_GOAL_X:.0f}x goal")
    wall = sil["wall_s"]
    parts = sorted(sil.get("parts", {}).items(), key=lambda kv: -kv[1])
    return head + "".join(f"\n    {name:32s} {100.0 * t / wall:5.1f} %  ({1e6 * t / sil['simulated_s']:7.0f} us per "
                          f"simulated s)" for name, t in parts)


def bench_direct_lines(benches) -> list[str]:
    """:func:`hil.study.bench.bench_direct`'s figures against the campaign's goal, a heading first."""
    lines = [f"closed loop, firmware called directly (run_direct), one core; the campaign's goal: "
             f"{CAMPAIGN_RUNS} runs of {CAMPAIGN_RUN_S:g} s in {CAMPAIGN_BUDGET_S / 60:g} min on {CAMPAIGN_CORES} cores "
             f"= {DIRECT_GOAL_X:.0f} x real time a core:"]
    for b in benches:
        verdict = "meets" if b.cpu_realtime_factor >= DIRECT_GOAL_X else "MISSES"
        runs = b.campaign_runs(cores=CAMPAIGN_CORES, budget_s=CAMPAIGN_BUDGET_S) * b.simulated_s / CAMPAIGN_RUN_S
        lines.append(f"  {b.controller:8s} {b.scenario:14s} {b.realtime_factor:6.1f} x real time median, "
                     f"{b.best_realtime_factor:6.1f} x best, {b.cpu_realtime_factor:6.1f} x per CPU second "
                     f"({b.us_per_firing:5.1f} us per firing; {b.simulated_s:g} s per run): {runs:6.0f} runs of "
                     f"{CAMPAIGN_RUN_S:g} s in {CAMPAIGN_BUDGET_S / 60:g} min on {CAMPAIGN_CORES} cores  {verdict} the "
                     f"{DIRECT_GOAL_X:.0f}x goal")
    return lines


def bench_controller_lines(benches) -> list[str]:
    """The float controllers' step times (:class:`hil.study.bench.ControllerBench`), a heading first."""
    lines = ["controller step, floating point on this machine (closed loop over accel_decel):"]
    for b in benches:
        lines.append(f"  {b.controller:8s} mean {b.mean_us:8.1f} us  median {b.median_us:8.1f} us  "
                     f"p99 {b.p99_us:8.1f} us  max {b.max_us:8.1f} us  ({b.steps} steps)")
    return lines
