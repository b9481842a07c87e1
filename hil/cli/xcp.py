"""``dieselgov xcp``: pyxcp as the master of the firmware during a SIL run. Reads and writes
calibration values by their A2L names at simulated instants, records DAQ at the control step
(MDF4 and CSV), or lists the names.

Every request is checked before the run, against the A2L's names and limits and the scenario's
length: an instant outside the run, a value outside its range (inclusive, as ``--list`` prints
it), nan or inf, an array or a wide value asked for by DAQ is a one-line error (exit 2) and no
run is made; nothing is written unless the run completes.
"""

from __future__ import annotations

import math
import sys


class XcpRequestError(ValueError):
    """A --get, --set or --daq request that cannot be carried out (the message names it)."""


def _number(text: str, what: str, option: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise XcpRequestError(f"{option}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise XcpRequestError(f"{option}: {what} {text!r} is not a finite number")
    return v


def parse_request(text: str, *, value: bool, last_s: float) -> tuple:
    """``NAME@T`` (a read: ``(t_s, name)``) or ``NAME=V[,V..]@T`` (a write: ``(t_s, name, values)``),
    the instant T a finite number of seconds in [0, last_s]."""
    option = f"--{'set' if value else 'get'} {text}"
    body, sep, t = text.rpartition("@")
    if not sep or not body:
        raise XcpRequestError(f"{option}: give the instant as NAME{'=VALUE' if value else ''}@SECONDS, e.g. "
                              f"cal.pid_kp{'=0.8' if value else ''}@1.0")
    t_s = _number(t, "the instant", option)
    if not 0.0 <= t_s <= last_s:
        raise XcpRequestError(f"{option}: the instant {t_s:g} s is outside the run: give one in [0, {last_s:g}] s "
                              "(the master disconnects then; --scenario sets the run's length)")
    if not value:
        return t_s, body
    name, eq, vals = body.partition("=")
    if not eq or not name or not vals:
        raise XcpRequestError(f"{option}: a write is NAME=VALUE@SECONDS (VALUE,VALUE.. for an array)")
    return t_s, name, [_number(v, "the value", option) for v in vals.split(",")]


def plan(args, calmap, last_s: float) -> tuple[list, list[str]]:
    """The session's actions and DAQ names from the command line, every one checked against the
    A2L (``calmap``) and the run's length; raises XcpRequestError or KeyError (an unknown name)."""
    from hil.xcp.session import ODT_PAYLOAD, Read, Write

    actions = [Read(*parse_request(g, value=False, last_s=last_s)) for g in args.get] + \
              [Write(*parse_request(s, value=True, last_s=last_s)) for s in args.set]
    for a in actions:
        e = calmap[a.name]
        if isinstance(a, Write):
            if not e.writable:
                raise XcpRequestError(f"{a.name} is read-only (derived or fixed by the design): `dieselgov xcp --list`")
            try:
                e.pack(a.values, little=True)  # the range check, before the run
            except ValueError as exc:
                raise XcpRequestError(f"--set {a.name}: {exc}") from None
    daq = [n.strip() for n in args.daq.split(",") if n.strip()] if args.daq else []
    seen: set[str] = set()
    for n in daq:
        e = calmap[n]
        if n in seen:
            raise XcpRequestError(f"--daq: {n} is named twice; name each value once")
        seen.add(n)
        if e.count != 1 or e.size > ODT_PAYLOAD:
            what = f"an array of {e.count} values ({e.size * e.count} bytes)" if e.count != 1 else f"{e.size} bytes"
            raise XcpRequestError(f"--daq: {n} is {what}: DAQ records single values of at most {ODT_PAYLOAD} bytes "
                                  f"(the meas.* measurements, a scalar calibration value); read it with --get {n}@T")
    return actions, daq


def _list(calmap) -> None:
    for e in calmap:
        kind = "measurement" if e.name.startswith("meas.") else ("writable" if e.writable else "read-only")
        lim = f" {e.range_text()}" if e.writable else ""
        print(f"{e.name:28s} {kind:11s} {e.unit:18s}{lim}  {e.comment}")


def _write_daq(sess, out, stem: str) -> tuple:
    """The DAQ record as MDF4 and CSV into ``out``, the two files as a whole (hil.files.output_folder)."""
    from hil.files import output_folder, write_text

    s = sess.samples()
    names = sess.layout.entries
    rows = ["t_s," + ",".join(names)] + [",".join([f"{s['t_s'][i]:.6f}"] + [f"{s[n][i]:.6g}" for n in names])
                                          for i in range(len(s["t_s"]))]
    with output_folder(out, owns=(f"{stem}.*",)) as tmp:
        sess.write_daq_mdf(tmp / f"{stem}.mf4")
        write_text(tmp / f"{stem}.csv", "\n".join(rows) + "\n")
    return s, out / f"{stem}.mf4"


def cmd_xcp(args) -> int:
    from codegen.a2l import A2lError
    from hil.cli.calibration import host_a2l
    from hil.host.build import build
    from hil.sil.run import run_sil
    from hil.xcp.master import XcpError
    from hil.xcp.names import CalMap, limit_text
    from hil.xcp.session import XcpSession
    from plant.scenarios import scenario

    sc = scenario(args.scenario)  # an unknown scenario: refused before the build
    build("release")
    try:
        # a file the user names is only read; the host module's is made again when missing or stale
        a2l = args.a2l if args.a2l is not None else host_a2l()
        calmap = CalMap.of_a2l(a2l)  # every name, address and conversion as the A2L says
    except (A2lError, OSError) as exc:
        print(f"dieselgov xcp: error: {exc}", file=sys.stderr)
        return 2
    if args.list:
        _list(calmap)
        return 0
    stop_s = sc.duration_s - 0.05
    try:
        actions, daq = plan(args, calmap, stop_s)
    except (XcpRequestError, KeyError) as exc:
        print(f"dieselgov xcp: error: {exc.args[0] if isinstance(exc, KeyError) else exc}", file=sys.stderr)
        return 2
    sess = XcpSession(calmap, actions=actions, daq=daq, stop_s=stop_s)
    try:
        res = run_sil(args.governor, sc, args.seed, attach=sess.attach)
    except XcpError as exc:  # the slave refused a request the checks above let through
        print(f"dieselgov xcp: the slave refused: {exc}; nothing written", file=sys.stderr)
        return 1
    finally:
        sess.close()
    for verb, done in (("read ", sess.reads), ("wrote", sess.writes)):  # values exact, as --list prints limits
        for t, name, vals in done:
            print(f"{verb} {t:7.3f} s  {name} = {', '.join(limit_text(v) for v in vals)} {calmap[name].unit}")
    for err in sess.errors:
        print(f"dieselgov xcp: {err}", file=sys.stderr)
    missing = len(actions) - len(sess.reads) - len(sess.writes)
    if missing:
        print(f"dieselgov xcp: {missing} of {len(actions)} requests were not carried out (the run ended early: "
              f"{res.verdict})", file=sys.stderr)
    if daq and sess.layout is None:
        print("dieselgov xcp: DAQ never started (the master did not connect): nothing written", file=sys.stderr)
        return 1
    if daq:
        s, mf4 = _write_daq(sess, args.out, f"daq_{args.governor}_{args.scenario}")
        span = float(s["t_s"][-1] - s["t_s"][0]) if len(s["t_s"]) > 1 else 0.0
        print(f"DAQ: {len(s['t_s'])} samples at the control step ({(len(s['t_s']) - 1) / span if span else 0:.1f} per s), "
              f"{int(s['lost'][0])} lost; wrote {mf4} and .csv")
    print(f"SIL {args.governor} on {args.scenario}: {res.verdict}")
    return 0 if res.verdict.passed and not sess.errors and not missing else 1
