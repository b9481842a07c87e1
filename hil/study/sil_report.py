"""The SIL run's report: the metrics table (with each run's verdict), the bench table (deadline
misses, bus load, frames, what the ECU accepted and refused, speed) and Figs. 13 and 14. With a tuned
PID among the governors (PID-GS, PID-W over the bus), the SIMC PID is labelled the textbook reference,
each row's IAE is set against the best tuned PID's of its scenario, and every other governor (DOLMMPC)
is tabled against that best tuned PID."""

from __future__ import annotations

from pathlib import Path

from hil.files import write_text
from hil.loop.metrics import compute
from hil.study.report import fig_control, has_tuned, metrics_table, tuned_comparison
from hil.study.runs import TUNED_PIDS

NOTE = ("\nDeadline misses: due injections (from the first due one, hil/loop/verdict.py) without a command in "
        "time. Verdict: governed / degraded / lost and its causes, against the run's expectation.\n")


def bench_row(governor: str, scenario_name: str, res) -> str:
    sim = float(res.run.t_s[-1]) if res.run.t_s.size else 0.0
    refused = sum(v for k, v in res.ecu_counters.items() if k.startswith("bad"))
    return (f"| {governor} | {scenario_name} | {sim:.1f} | {res.deadline_misses} | {res.bus_load_pct:.1f} | "
            f"{res.sent_frames} | {res.ecu_counters['accepted']} | {refused} | {res.ecu_counters['lost']} | "
            f"{res.realtime_factor:.1f} |")


def write_report(results: dict[tuple[str, str], object], out: Path, governors) -> tuple[str, str, list[Path]]:
    """``results``: (governor, scenario) -> SilResult. Writes metrics.md, metrics.csv and the figures
    into ``out``; returns the metrics table, the bench table (Markdown) and the figures."""
    runs = {k: r.run for k, r in results.items()}
    metrics = [compute(r) for r in runs.values()]
    tuned = has_tuned(governors)
    md, csv_text = metrics_table(metrics, [r.verdict for r in runs.values()], tuned=tuned)
    if tuned:  # each governor that is not a PID against the best tuned PID over the bus
        md += "".join(tuned_comparison(metrics, f"{g}-SIL") for g in governors if g != "PID" and g not in TUNED_PIDS)
    bench = ("| firmware | scenario | simulated (s) | deadline misses | bus load (%) | frames | accepted by ECU | "
             "refused by ECU | lost (counters) | x real time |\n"
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
             + "\n".join(bench_row(c, s, r) for (c, s), r in results.items()) + "\n")
    write_text(out / "metrics.md", "# SIL over CAN: metrics\n\n" + md + "\n## Bench\n\n" + bench + NOTE)
    write_text(out / "metrics.csv", csv_text)
    figures = fig_control(runs, out, governors, numbers=(None, 13, 14), label="SIL over CAN")
    return md, bench, figures
