"""``dieselgov xcp``: a bad request is refused before any run with one line naming it (exit 2), and
the limits an engineer is shown are the ones the A2L states, Entry.pack applies and the slave
accepts: inclusive, exactly (issue 22)."""

from __future__ import annotations

import math
import re

import pytest

from hil.xcp.master import XcpError
from hil.xcp.names import CalMap
from hil.xcp.session import XcpSession
from plant.scenarios import scenario
from tests.support.cli import one_line, run

XCP_ERROR = "dieselgov xcp: error:"


@pytest.fixture(scope="module")
def a2l(tmp_path_factory):
    from hil.cli.calibration import host_a2l

    return host_a2l()  # the one `dieselgov xcp` reads by default (made when missing or stale)


@pytest.fixture(scope="module")
def calmap(a2l):
    return CalMap.of_a2l(a2l)


def a2l_limits(path) -> dict[str, list[tuple[str, str]]]:
    """Every CHARACTERISTIC's limits as the A2L's text writes them: [(LOWER_LIMIT, UPPER_LIMIT)] and,
    where it has them, the EXTENDED_LIMITS pair after it."""
    text = path.read_text(encoding="latin-1")
    out = {}
    for m in re.finditer(r"/begin CHARACTERISTIC (\S+) \"[^\"]*\"\s+(.*?)/end CHARACTERISTIC", text, re.S):
        head = m.group(2).split("\n")[0].split()  # type address layout maxdiff conversion lower upper
        pairs = [(head[5], head[6])]
        ext = re.search(r"EXTENDED_LIMITS\s+(\S+)\s+(\S+)", m.group(2))
        if ext:
            pairs.append((ext.group(1), ext.group(2)))
        out[m.group(1)] = pairs
    return out


def listed(capsys) -> dict[str, str]:
    rc, out, err = run(["xcp", "--list"], capsys)
    assert rc == 0, err
    rows = {}
    for line in out.splitlines():
        m = re.match(r"(\S+)\s+writable\s.*?\[(\S+), (\S+)\]", line)
        if m:
            rows[m.group(1)] = (m.group(2), m.group(3))
    return rows


# ------------------------------------------------------------------ one range, stated thrice --
def test_the_a2l_the_list_and_pack_state_the_same_inclusive_limits_for_every_writable_object(a2l, calmap, capsys):
    limits = a2l_limits(a2l)
    shown = listed(capsys)
    writable = [e for e in calmap if e.writable]
    assert len(writable) > 20 and sorted(shown) == sorted(e.name for e in writable)
    for e in writable:
        lo_txt, hi_txt = shown[e.name]
        for pair in limits[e.name]:  # LOWER/UPPER_LIMIT, and EXTENDED_LIMITS when rendered
            assert pair == (lo_txt, hi_txt), (e.name, pair, shown[e.name])
        lo, hi = float(lo_txt), float(hi_txt)
        assert (lo, hi) == (e.lower, e.upper)
        for v in (lo, hi):  # the printed ends are accepted ...
            e.pack([v] * e.count, little=True)
        for v in (math.nextafter(hi, math.inf), math.nextafter(lo, -math.inf), hi + 2.0**-e.frac * 0.4):
            with pytest.raises(ValueError, match="outside its range"):  # ... anything beyond refused
                e.pack([v] * e.count, little=True)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "x", None])
def test_pack_and_to_raw_refuse_what_is_not_a_finite_number_by_name(calmap, value):
    kp = calmap["cal.pid_kp"]
    with pytest.raises(ValueError, match=r"cal\.pid_kp = .* not a (finite )?number"):
        kp.pack([value], little=True)
    with pytest.raises(ValueError, match=r"cal\.pid_kp"):
        kp.to_raw([value])


def test_the_slave_accepts_each_printed_limit_and_refuses_one_lsb_beyond(calmap, capsys):
    """Over the bus, the firmware's slave: every writable object's printed ends (packed by Entry.pack)
    are acknowledged, one raw step beyond each is ERR_OUT_OF_RANGE."""
    shown = listed(capsys)
    writable = [e for e in calmap if e.writable]
    got: dict[tuple[str, str], int | None] = {}

    def probe(e):
        def go():
            c = sess.client
            order = "little" if c.little_endian else "big"
            signed = e.ctype.startswith("int")
            lo, hi = (float(x) for x in shown[e.name])
            tries = {"lower": e.pack([lo] * e.count, little=c.little_endian)[:e.size],
                     "upper": e.pack([hi] * e.count, little=c.little_endian)[:e.size]}
            for label, raw in (("below", e.raw_min - 1), ("above", e.raw_max + 1)):
                try:
                    tries[label] = raw.to_bytes(e.size, order, signed=signed)
                except OverflowError:  # the type itself cannot hold it: nothing to refuse
                    continue
            for label, data in tries.items():
                try:
                    c.write(e.address, data)  # the first element of an array
                    got[(e.name, label)] = None
                except XcpError as exc:
                    got[(e.name, label)] = exc.code
        return go

    sess = XcpSession(calmap, stop_s=0.1 + 0.03 * len(writable) + 0.05)
    probes = [(0.1 + 0.03 * i, probe(e)) for i, e in enumerate(writable)]  # one object per step or two
    from hil.sil.run import run_sil

    run_sil("PID", scenario("steady", duration_s=sess.stop_s + 0.05), 0,
            attach=lambda i, ch: sess.attach(i, ch) + probes)
    sess.close()
    assert not sess.errors
    for e in writable:
        assert got[(e.name, "lower")] is None and got[(e.name, "upper")] is None, e.name
        for label in ("below", "above"):
            if (e.name, label) in got:
                assert got[(e.name, label)] == 0x22, (e.name, label)  # ERR_OUT_OF_RANGE


# -------------------------------------------------------------- requests refused before a run --
BAD_REQUESTS = [
    (["--set", "cal.pid_kp=1@nan"], ["cal.pid_kp=1@nan", "not a finite number"]),
    (["--set", "cal.pid_kp=1@1e9"], ["outside the run", "[0, "]),
    (["--set", "cal.pid_kp=1@-1"], ["outside the run"]),
    (["--get", "cal.pid_kp@inf"], ["not a finite number"]),
    (["--get", "cal.pid_kp"], ["NAME@SECONDS"]),
    (["--set", "cal.pid_kp=inf@1"], ["'inf'", "not a finite number"]),
    (["--set", "cal.pid_kp=nan@1"], ["'nan'", "not a finite number"]),
    (["--set", "cal.pid_kp=abc@1"], ["'abc'", "not a number"]),
    (["--set", "cal.pid_kp=@1"], ["NAME=VALUE@SECONDS"]),
    (["--set", "cal.pid_kp=1,2@1"], ["holds 1 value, 2 given"]),
    (["--set", "cal.pid_kp=4@1"], ["cal.pid_kp = 4.0", "outside its range [0.64230223372578", ", 3.99999999"]),
    (["--set", "cal.pid_kp=-1@1"], ["outside its range"]),
    (["--set", "cal.droop_k=256@1"], ["cal.droop_k", "outside its range"]),
    (["--set", "cal.crank.teeth=36@1"], ["read-only"]),
    (["--set", "cal.nope=1@1"], ["no calibration value or measurement 'cal.nope'"]),
    (["--daq", "meas.x,t600.k"], ["t600.k is an array of", "--get t600.k@T"]),
    (["--daq", "meas.x,t600.k_cum"], ["t600.k_cum"]),
    (["--daq", "meas.x,meas.x"], ["meas.x is named twice"]),
    (["--daq", "meas.nope"], ["'meas.nope'"]),
]


@pytest.mark.parametrize("argv,names", BAD_REQUESTS, ids=[" ".join(a) for a, _ in BAD_REQUESTS])
def test_a_bad_request_is_one_line_before_any_run_and_writes_nothing(argv, names, tmp_path, capsys, monkeypatch):
    import hil.sil.run

    def no_run(*a, **k):
        raise AssertionError("a SIL run was started for a request the checks should refuse")

    monkeypatch.setattr(hil.sil.run, "run_sil", no_run)
    out = tmp_path / "xcp"
    rc, stdout, err = run(["xcp", "--governor", "PID", *argv, "--out", str(out)], capsys)
    one_line(rc, err, *names, prefix=XCP_ERROR)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("make,says", [
    (lambda p: None, "does not exist"),
    (lambda p: p.mkdir(), "is a folder"),
    (lambda p: p.write_text("garbage\n"), "not an A2L file"),
    (lambda p: p.write_bytes(b"\x7fELF\x00\x01\x02" * 100), "not an A2L file"),
    (lambda p: p.write_bytes(b""), "not an A2L file"),
])
def test_a_bad_a2l_file_is_one_line_and_is_never_written(make, says, tmp_path, capsys):
    path = tmp_path / "mine.a2l"
    make(path)
    before = path.read_bytes() if path.is_file() else None
    rc, _, err = run(["xcp", "--list", "--a2l", str(path)], capsys)
    one_line(rc, err, str(path), says, prefix=XCP_ERROR)
    assert (path.read_bytes() if path.is_file() else None) == before


def test_a_truncated_a2l_is_one_line(a2l, tmp_path, capsys):
    path = tmp_path / "cut.a2l"
    path.write_bytes(a2l.read_bytes()[:5000])
    rc, _, err = run(["xcp", "--list", "--a2l", str(path)], capsys)
    one_line(rc, err, str(path), "pya2ldb", prefix=XCP_ERROR)


def test_an_a2l_path_without_the_suffix_is_refused_and_left_alone(tmp_path, capsys):
    """An existing file named by --a2l is only ever read (it once was overwritten when older than the
    build: `--a2l /etc/hostname` replaced the file with an A2L)."""
    path = tmp_path / "hostname"
    path.write_text("vm\n")
    rc, _, err = run(["xcp", "--list", "--a2l", str(path)], capsys)
    one_line(rc, err, str(path), ".a2l", prefix=XCP_ERROR)
    assert path.read_text() == "vm\n"


def test_the_printed_largest_value_is_written_and_read_back_exactly_and_the_daq_is_whole(tmp_path, capsys):
    """DOLMMPC governs (the PID's Kp at its largest changes nothing it runs): exit 0, Kp reads back as
    printed, both DAQ files in --out and nothing beside it."""
    hi = listed(capsys)["cal.pid_kp"][1]
    out = tmp_path / "xcp"
    rc, stdout, err = run(["xcp", "--scenario", "steady", "--set", f"cal.pid_kp={hi}@0.5", "--get", "cal.pid_kp@0.2",
                           "--get", "cal.pid_kp@0.6", "--daq", "meas.x,meas.u", "--out", str(out)], capsys)
    assert rc == 0, err
    reads = re.findall(r"read +(\S+) s +cal\.pid_kp = (\S+) ", stdout)
    assert [t for t, _ in reads] == ["0.200", "0.600"] and reads[0][1] != hi and reads[1][1] == hi, stdout
    assert f"wrote   0.500 s  cal.pid_kp = {hi} " in stdout
    assert sorted(p.name for p in out.iterdir()) == ["daq_DOLMMPC_steady.csv", "daq_DOLMMPC_steady.mf4"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["xcp"]  # no temporary folder beside it
