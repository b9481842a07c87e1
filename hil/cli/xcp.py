"""``dieselgov xcp``: pyxcp as the master of the firmware during a SIL run. Reads and writes
calibration values by their A2L names at simulated instants, records DAQ at the control step
(MDF4 and CSV), or lists the names."""

from __future__ import annotations

import sys
from pathlib import Path


def _parse_at(text: str, *, value: bool) -> tuple:
    """NAME@T (a read) or NAME=V[,V..]@T (a write)."""
    body, sep, t = text.rpartition("@")
    if not sep:
        raise ValueError(f"{text!r}: give the instant as NAME{'=VALUE' if value else ''}@SECONDS")
    t_s = float(t)
    if value:
        name, eq, vals = body.partition("=")
        if not eq:
            raise ValueError(f"{text!r}: a write is NAME=VALUE@SECONDS (VALUE,VALUE.. for an array)")
        return t_s, name, [float(v) for v in vals.split(",")]
    return t_s, body


def cmd_xcp(args) -> int:
    from codegen.a2l import A2lError
    from hil.cli.calibration import host_a2l
    from hil.files import write_text
    from hil.host.build import build
    from hil.sil.run import run_sil
    from hil.xcp.names import CalMap
    from hil.xcp.session import Read, Write, XcpSession
    from plant.scenarios import scenario

    build("release")
    try:
        a2l = host_a2l(args.a2l)
        calmap = CalMap.of_a2l(a2l)  # every name, address and conversion as the A2L says
    except (A2lError, OSError) as exc:
        print(f"dieselgov xcp: error: {exc}", file=sys.stderr)
        return 2
    if args.list:
        for e in calmap:
            kind = "measurement" if e.name.startswith("meas.") else ("writable" if e.writable else "read-only")
            lim = f" [{e.raw_min / 2**e.frac:.6g} .. {e.raw_max / 2**e.frac:.6g}]" if e.writable else ""
            print(f"{e.name:28s} {kind:11s} {e.unit:18s}{lim}  {e.comment}")
        return 0
    try:
        actions = [Read(*_parse_at(g, value=False)) for g in args.get] + \
                  [Write(*_parse_at(s, value=True)) for s in args.set]
        for a in actions:
            e = calmap[a.name]
            if isinstance(a, Write):
                if not e.writable:
                    raise ValueError(f"{a.name} is read-only (derived or fixed by the design): `dieselgov xcp --list`")
                e.pack(a.values, little=True)  # the range check, before the run
        daq = [n for n in args.daq.split(",") if n] if args.daq else []
        for n in daq:
            calmap[n]
    except (ValueError, KeyError) as exc:
        print(f"dieselgov xcp: error: {exc.args[0] if isinstance(exc, KeyError) else exc}", file=sys.stderr)
        return 2
    sc = scenario(args.scenario)
    sess = XcpSession(calmap, actions=actions, daq=daq, stop_s=sc.duration_s - 0.05)
    res = run_sil(args.governor, sc, args.seed, attach=sess.attach)
    sess.close()
    for t, name, vals in sess.reads:
        print(f"read  {t:7.3f} s  {name} = {', '.join(f'{v:.6g}' for v in vals)} {calmap[name].unit}")
    for t, name, vals in sess.writes:
        print(f"wrote {t:7.3f} s  {name} = {', '.join(f'{v:.6g}' for v in vals)} {calmap[name].unit}")
    for err in sess.errors:
        print(f"dieselgov xcp: {err}", file=sys.stderr)
    out = Path(args.out)
    if daq:
        s = sess.samples()
        out.mkdir(parents=True, exist_ok=True)
        mf4 = out / f"daq_{args.governor}_{args.scenario}.mf4"
        sess.write_daq_mdf(mf4)
        names = sess.layout.entries
        rows = ["t_s," + ",".join(names)] + [",".join([f"{s['t_s'][i]:.6f}"] + [f"{s[n][i]:.6g}" for n in names])
                                              for i in range(len(s["t_s"]))]
        write_text(out / f"daq_{args.governor}_{args.scenario}.csv", "\n".join(rows) + "\n")
        span = float(s["t_s"][-1] - s["t_s"][0]) if len(s["t_s"]) > 1 else 0.0
        print(f"DAQ: {len(s['t_s'])} samples at the control step ({(len(s['t_s']) - 1) / span if span else 0:.1f} per s), "
              f"{int(s['lost'][0])} lost; wrote {mf4} and .csv")
    print(f"SIL {args.governor} on {args.scenario}: {res.verdict}")
    return 0 if res.verdict.passed and not sess.errors else 1
