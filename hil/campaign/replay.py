"""``dieselgov replay RUN_ID --campaign DIR``: one run of a campaign again, exactly (the same
variant draws, seed, calibration and transport, from the campaign file kept in ``DIR``), with its
full trace (CSV and MDF4) and a plot, and its metrics checked against the row the campaign stored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from hil.campaign.execute import load_campaign, read_results
from hil.campaign.spec import METRICS, CampaignError, parse_run_id


@dataclass
class Replay:
    """A run rerun from its campaign.

    Attributes
    ----------
    run_id : str
        the run.
    row : dict
        the replayed row.
    stored : dict or None
        the campaign's row (None: the run is not in the results yet).
    written : list of pathlib.Path
        the trace and plot files.
    """

    run_id: str
    row: dict  # the replayed row
    stored: dict | None  # the campaign's row (None: the run is not in the results yet)
    written: list[Path]

    def mismatches(self) -> list[str]:
        """The metrics, verdict and criteria where the replay differs from the stored row.

        Returns
        -------
        list of str
            one line per column that differs (none without a stored row).
        """
        if self.stored is None:
            return []
        out = []
        for k, v in self.row.items():
            if k in ("wall_s", "traceback") or k not in self.stored:
                continue
            s = self.stored[k]
            same = (s == v) or (isinstance(s, float) and isinstance(v, float) and math.isnan(s) and math.isnan(v))
            if not same:
                out.append(f"{k}: stored {s!r}, replay {v!r}")
        return out


def stored_row(out: Path, rid: str) -> dict | None:
    import pyarrow.compute as pc

    t = read_results(out)
    t = t.filter(pc.equal(t.column("run_id"), rid))
    if t.num_rows == 0:
        return None
    return {c: t.column(c)[0].as_py() for c in t.column_names}


def replay(out: Path, rid: str, dest: Path | None = None) -> Replay:
    """Rerun ``rid`` of the campaign in ``out``.

    Parameters
    ----------
    out : pathlib.Path
        the campaign folder.
    rid : str
        the run id.
    dest : pathlib.Path, optional
        where its trace and plot go (default ``DIR/replay/RUN_ID/``).

    Returns
    -------
    Replay
        the replayed row beside the stored one, and the files written.

    Raises
    ------
    CampaignError
        not a run of the campaign, or result files that cannot be read.
    """
    from hil.campaign.runner import run_row
    from hil.files import output_folder
    from hil.loop.record import write_csv, write_mdf

    out = Path(out)
    spec = load_campaign(out)
    index, gov = parse_run_id(rid)
    if gov not in spec.governors or not 0 <= index < spec.runs:
        raise CampaignError(f"run {rid}: the campaign has variants 0..{spec.runs - 1} of {', '.join(spec.governors)}")
    stored = stored_row(out, rid)  # every result file readable before the run
    dest = Path(dest) if dest is not None else out / "replay" / rid
    runs: list = []
    row = run_row(spec, index, gov, runs=runs)
    if not runs:  # the run failed with an error: its row says why, there is no trace
        return Replay(rid, row, stored, [])
    run = runs[0]
    names = [f"{rid}_trace.csv", f"{rid}_trace.mf4", f"{rid}.png"]
    with output_folder(dest, owns=names) as tmp:  # the three files, whole, replacing an earlier replay's
        write_csv(tmp / names[0], run)
        write_mdf(tmp / names[1], run)
        plot(run, tmp / names[2], title=f"{spec.name} {rid}: {run.verdict.summary()}")
    return Replay(rid, row, stored, [dest / n for n in names])


def plot(run, path: Path, *, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    ax[0].plot(run.t_s, run.speed_rpm, lw=0.7, label="speed (measured)")
    ax[0].plot(run.t_s, run.ref_rpm, "k--", lw=0.8, label="reference")
    ax[0].set_ylabel("r/min")
    ax[0].legend(fontsize=8)
    ax[1].plot(run.t_s, run.u_mg, lw=0.7, label="fuel applied")
    ax[1].plot(run.t_s, run.u_lmt_mg, lw=0.7, label="limit")
    ax[1].set_ylabel("mg / injection")
    ax[1].legend(fontsize=8)
    ax[2].plot(run.t_s, run.load_nm, lw=0.7)
    ax[2].set_ylabel("load N m")
    ax[2].set_xlabel("t s")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def metric_keys() -> list[str]:
    return [f"m.{m}" for m in METRICS]
