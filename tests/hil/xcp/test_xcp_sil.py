"""pyxcp, the real master, against the firmware's XCP slave during SIL runs on the bench's bus."""

from __future__ import annotations

import dataclasses
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from controllers.pid import PidController
from hil.canbus import frame_id
from hil.host.build import GENERATED
from hil.sil.run import run_sil
from hil.study.runs import simulate
from hil.xcp.master import XcpError
from hil.xcp.names import CalMap
from hil.xcp.session import Read, Write, XcpSession
from plant.scenarios import scenario

CONTEXT = GENERATED / "dg_context.json"


@pytest.fixture(scope="module")
def ctx():
    return json.loads(CONTEXT.read_text())


@pytest.fixture(scope="module")
def calmap(firmware, tmp_path_factory):
    """The names as the host module's A2L gives them (written and re-imported by pya2ldb)."""
    from hil.cli.calibration import host_a2l

    return CalMap.of_a2l(host_a2l(tmp_path_factory.mktemp("a2l") / "dg_ecu_host.a2l"))


@pytest.fixture(scope="module")
def firmware():
    from hil.host.build import load

    return load("release")


def _generated_raw(ctx, o) -> list[int]:
    """The raw value(s) codegen rendered for calibration object ``o`` (from the render context)."""
    parts = [int(x[1:-1]) if x.startswith("[") else x for x in o["member"].replace("[", ".[").split(".")[1:]]
    root = {"dg_tables": ctx["tables"], "dg_cal": ctx["cal"],
            "dg_pid_sched": (ctx.get("pid_schedule") or {}).get("rows")}[o["symbol"]]
    v = root
    for p in parts:
        v = v[{"switch_hi_x": "switch_hi"}.get(p, p) if isinstance(p, str) else p]
    v = v if isinstance(v, list) else [v]
    return [2**31 - 1 if x == "INT32_MAX" else int(x) for x in v]


def test_every_calibration_value_uploads_as_generated(ctx, calmap):
    """Connect, unlock, UPLOAD every calibration object of the A2L's source by its address and
    compare with the generated tables through its conversion (raw = physical 2^frac)."""
    objects = ctx["calibration"]["objects"]
    sess = XcpSession(calmap, actions=[Read(0.2, o["name"]) for o in objects], stop_s=0.4)
    res = run_sil("DOLMMPC", scenario("steady", duration_s=0.5), 0, attach=sess.attach)
    sess.close()
    assert res.verdict.passed and not sess.errors
    got = {name: values for _, name, values in sess.reads}
    assert len(got) == len(objects)
    for o in objects:
        want = _generated_raw(ctx, o)
        assert calmap[o["name"]].to_raw(got[o["name"]]) == want, o["name"]


def _dip(run, t0: float, t1: float) -> float:
    t, x = np.asarray(run.t_s), np.asarray(run.speed_rpm)
    w = (t >= t0) & (t < t1)
    return float(1200.0 - x[w].min())


def test_a_gain_downloaded_live_changes_the_response_as_the_float_design_predicts(calmap, firmware):
    """PID on load_step: Kp is halved by a download at 1 s (before the load step at 2 s); the speed
    dip of the step is then the float PID's with that Kp (and the released Ki), not the released one's."""
    from controllers.design_file import load_design
    from hil.host.build import DESIGN

    design = load_design(DESIGN)
    sc = scenario("load_step", hold_s=3.0)
    new_kp = 0.5 * design.pid.kp
    sess = XcpSession(calmap, actions=[Write(1.0, "cal.pid_kp", [new_kp]), Read(1.1, "cal.pid_kp")],
                      stop_s=sc.duration_s - 0.5)
    sil = run_sil("PID", sc, 0, attach=sess.attach)
    sess.close()
    assert not sess.errors
    assert abs(sess.reads[0][2][0] - new_kp) < 2**-20
    released = simulate("PID", sc, 0, design=design, ecu_inputs=True)
    # the firmware's PI holds Kp and Ki = Kp / Ti apart (cal.pid_ki unchanged): Ti scales with Kp
    changed = simulate(PidController(dataclasses.replace(design.pid, kp=new_kp, ti_s=design.pid.ti_s * 0.5)), sc, 0,
                       design=design, ecu_inputs=True)
    d_sil, d_rel, d_new = (_dip(r, 2.0, 5.0) for r in (sil.run, released, changed))
    # the two float designs differ clearly; the firmware with the downloaded gain is the changed one's
    assert abs(d_new - d_rel) > 2.0
    assert abs(d_sil - d_new) < 0.1 * abs(d_new - d_rel), (d_sil, d_new, d_rel)


def test_daq_at_the_control_step_loses_nothing_at_rated_speed(calmap):
    sc = scenario("steady", duration_s=2.0)
    sess = XcpSession(calmap, daq=["meas.x", "meas.u", "meas.z2", "meas.mode", "meas.status"], stop_s=1.9)
    run_sil("DOLMMPC", sc, 0, attach=sess.attach)
    sess.close()
    s = sess.samples()
    assert int(s["lost"][0]) == 0
    rate = (len(s["t_s"]) - 1) / (s["t_s"][-1] - s["t_s"][0])
    assert abs(rate - 75.0) < 1.0  # one sample per firing: 1500 r/min x 3 firings per revolution / 60
    assert np.all(np.abs(s["meas.x"][5:] - 1500.0) < 30.0)


def test_refusals_reach_the_master_with_their_error_codes(calmap, firmware):
    """Outside the segments, out of range, before UNLOCK: each the right XCP error, nothing written."""
    kp = calmap["cal.pid_kp"]
    codes = {}

    def probe():
        c = sess.client
        for label, fn in (("outside", lambda: c.read(0x7FFF_FF00, 4)),
                          ("range", lambda: c.write(kp.address, (kp.raw_max + 1).to_bytes(4, "little" if c.little_endian else "big",
                                                                                          signed=True))),
                          ("readonly", lambda: c.write(calmap["cal.crank.teeth"].address, b"\x00\x00\x00\x00"))):
            try:
                fn()
                codes[label] = None
            except XcpError as exc:
                codes[label] = exc.code

    sess = XcpSession(calmap, stop_s=0.45)
    run_sil("PID", scenario("steady", duration_s=0.5), 0,
            attach=lambda i, ch: sess.attach(i, ch) + [(0.3, probe), (0.35, lambda: sess._act(Read(0.35, "cal.pid_kp")))])
    sess.close()
    assert codes == {"outside": 0x24, "range": 0x22, "readonly": 0x23}
    assert kp.to_raw(sess.reads[0][2]) == [firmware.lib.dg_cal_ref.pid_kp]  # nothing written


def test_calibration_before_unlock_is_refused(calmap):
    kp = calmap["cal.pid_kp"]
    seen = {}

    def probe():
        try:
            sess.client.write(kp.address, b"\x00\x00\x00\x10")
            seen["code"] = None
        except XcpError as exc:
            seen["code"] = exc.code

    sess = XcpSession(calmap, unlock=None, stop_s=0.45)
    run_sil("PID", scenario("steady", duration_s=0.5), 0, attach=lambda i, ch: sess.attach(i, ch) + [(0.3, probe)])
    sess.close()
    assert seen["code"] == 0x25  # ERR_ACCESS_LOCKED


def test_a_gain_row_written_in_seven_frames_switches_at_one_step_boundary(calmap, firmware):
    """DOLMMPC's 1500 r/min gain row (10 x int32: seven DOWNLOADs) switches whole, at one step
    boundary: the calibration switch counter DAQ samples moves by one, and the row reads back."""
    row = calmap["t1500.k"]
    ref = [firmware.lib.dg_tables_ref[3].k[j] / 2**row.frac for j in range(row.count)]
    new = [0.9 * v for v in ref]
    sess = XcpSession(calmap, actions=[Write(1.0, "t1500.k", new), Read(1.2, "t1500.k"), Read(1.2, "t1500.k_cum")],
                      daq=["meas.cal_changes", "meas.x"], stop_s=1.9)
    res = run_sil("DOLMMPC", scenario("steady", duration_s=2.0), 0, attach=sess.attach)
    sess.close()
    assert res.verdict.passed and not sess.errors
    s = sess.samples()
    changes = s["meas.cal_changes"]
    assert changes[0] == 0 and changes[-1] == 1 and np.all(np.diff(changes) >= 0)
    t_switch = s["t_s"][np.argmax(changes == 1)]
    assert 1.0 <= t_switch < 1.0 + 0.02  # the first step after the write
    got = dict((n, v) for _, n, v in sess.reads)
    assert row.to_raw(got["t1500.k"]) == row.to_raw(new)
    # the derived sums follow the new row (dg_cal_derive at the switch)
    cum = calmap["t1500.k_cum"]
    assert cum.to_raw(got["t1500.k_cum"])[-1] == sum(row.to_raw(new))


def test_the_daq_record_reads_back_from_mdf4(calmap, tmp_path):
    from hil.mdf import read_trace_mdf

    sess = XcpSession(calmap, daq=["meas.x", "meas.u"], stop_s=0.9)
    run_sil("DOLMMPC", scenario("steady", duration_s=1.0), 0, attach=sess.attach)
    sess.close()
    path = tmp_path / "daq.mf4"
    sess.write_daq_mdf(path)
    back = read_trace_mdf(path)
    s = sess.samples()
    assert back["meas.x"].unit == "r/min" and back["meas.u"].unit == "mg"
    assert np.allclose(back["meas.x"].values, s["meas.x"]) and np.allclose(back["meas.x"].timestamps, s["t_s"])


# --- protection (issue 22): pyxcp over the real CAN path of a SIL run -------------------------------------

def _probe_run(calmap, probes, *, unlock="CALPAG DAQ", duration_s=2.0, controller="PID", **kwargs):
    """A SIL run (steady) with an XCP master; probes: [(t_s, fn(session))] run at those instants."""
    sess = XcpSession(calmap, unlock=unlock, stop_s=duration_s - 0.05)
    res = run_sil(controller, scenario("steady", duration_s=duration_s), 0,
                  attach=lambda i, ch: sess.attach(i, ch) + [(t, (lambda f=f: f(sess))) for t, f in probes], **kwargs)
    sess.close()
    return sess, res


def _read(sess, name):
    e = sess.calmap[name]
    return e.to_raw(e.unpack(sess.client.read(e.address, e.size * e.count), little=sess.client.little_endian))


def test_a_gain_row_left_half_written_by_a_disconnect_is_unchanged(calmap, firmware):
    """The row t1500.k written element by element (SET_MTA and DOWNLOAD per element, each answered),
    then DISCONNECT halfway; reconnected, it reads back unchanged, and stays so over the steps that follow."""
    row = calmap["t1500.k"]
    ref = [firmware.lib.dg_tables_ref[3].k[j] for j in range(row.count)]
    got = {}

    def write_half(sess):
        c, little = sess.client, sess.client.little_endian
        for j in range(row.count // 2):
            c.write(row.address + 4 * j, struct.pack("<i" if little else ">i", (ref[j] * 9) // 10))
        c.command("disconnect")

    def read_back(sess):
        sess.client.connect()
        got["row"] = _read(sess, "t1500.k")

    _sess, res = _probe_run(calmap, [(1.0, write_half), (1.3, read_back)], controller="DOLMMPC")
    assert res.verdict.passed
    assert got["row"] == ref


def test_a_refused_block_leaves_pyxcp_in_step(calmap, firmware):
    """pyxcp's push of 16 bytes (DOWNLOAD 16, DOWNLOAD_NEXT 10, DOWNLOAD_NEXT 4) into t1500.k with its
    third element out of range: one refusal; the next reads get their own answers (u_max, Kp, the row)."""
    row, lib = calmap["t1500.k"], firmware.lib
    out = {}

    def probe(sess):
        little = sess.client.little_endian
        bad = [0, 0, row.raw_max + 1, 0]
        try:
            sess.client.command("push", row.address, 0, struct.pack(("<" if little else ">") + "4i", *bad))
            out["push"] = None
        except XcpError as exc:
            out["push"] = exc.code
        out["u_max"], out["kp"], out["row"] = _read(sess, "cal.u_max"), _read(sess, "cal.pid_kp"), _read(sess, "t1500.k")

    sess, res = _probe_run(calmap, [(0.5, probe)])
    assert not sess.errors and res.verdict.passed
    assert out["push"] == 0x22
    assert out["u_max"] == [lib.dg_cal_ref.u_max] and out["kp"] == [lib.dg_cal_ref.pid_kp]
    assert out["row"] == [lib.dg_tables_ref[3].k[j] for j in range(row.count)]


def test_a_write_of_part_of_a_value_is_refused(calmap, firmware):
    """Two of Kp's four bytes: ERR_OUT_OF_RANGE at once, not an OK and a silent drop; Kp unchanged."""
    kp = calmap["cal.pid_kp"]
    out = {}

    def probe(sess):
        try:
            sess.client.write(kp.address, b"\x00\x10")
            out["code"] = None
        except XcpError as exc:
            out["code"] = exc.code

    sess, _res = _probe_run(calmap, [(0.3, probe), (0.4, lambda s: out.update(kp=_read(s, "cal.pid_kp")))],
                            duration_s=0.6)
    assert out["code"] == 0x22 and out["kp"] == [firmware.lib.dg_cal_ref.pid_kp]


def test_wrong_keys_delay_the_next_unlock_on_the_ecus_clock(calmap):
    """A master with a wrong key: refused, disconnected; connecting again at once is allowed, but GET_SEED
    is refused (ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE) for 1 s, then 2 s after a second wrong key; the
    right key opens after the delay."""
    from hil.xcp.seedkey import key_for

    log = []

    def attempt(sess, good):
        c = sess.client
        c.connect(unlock=None)
        try:
            seed = bytes(c.command("getSeed", 0, 1).seed)
        except XcpError as exc:
            log.append(("seed", exc.code))
            return
        key = key_for(1, seed) if good else bytes(b ^ 0x5A for b in key_for(1, seed))
        try:
            c.command("unlock", 4, key)
            log.append(("unlock", "ok"))
        except XcpError as exc:
            log.append(("unlock", exc.code))

    probes = [(0.2, lambda s: attempt(s, False)), (0.25, lambda s: attempt(s, True)),   # at once: delayed
              (1.25, lambda s: attempt(s, False)),                                        # after 1 s: a guess
              (2.5, lambda s: attempt(s, True)),                                          # 1.25 s: still 2 s
              (3.3, lambda s: attempt(s, True))]                                          # after 2 s: opens
    _probe_run(calmap, probes, unlock=None, duration_s=3.6)
    assert log == [("unlock", 0x25), ("seed", 0x33), ("unlock", 0x25), ("seed", 0x33), ("unlock", "ok")]


def _old_generator_predicts(seed_prev: int, edge_us: int, count: int) -> int:
    """The seed generator of 4920bc8 (xorshift32 stirred by the last EdgeTime and the count)."""
    def xs(v):
        v ^= (v << 13) & 0xFFFFFFFF
        v ^= v >> 17
        return v ^ ((v << 5) & 0xFFFFFFFF)
    s = seed_prev ^ edge_us ^ ((count * 0x9E3779B9) & 0xFFFFFFFF)
    s = xs(0x2F6B1D53 if s == 0 else s)
    return xs(s) if s == seed_prev else s


def test_seeds_cannot_be_predicted_from_the_bus(calmap, firmware):
    """1 200 seeds over a SIL run, the observer holding every frame the ECU received (each tooth's
    EdgeTime among them) and every seed. Its predictors: the generator of 4920bc8 (which predicted all
    of them), a seed seen before, and the published generator (Speck32/64 of the hidden counter) under
    wrong secrets even given the true hidden counter: none does better than chance (2^-32 a guess).
    With the build's secret and the counter from the ECU's RAM the published model predicts every one
    (so the algorithm is the one described, and the test would see a predictable one)."""
    from hil.canbus import load_database
    from hil.host.ecu import Ecu
    from plant.params import load_engine_params

    inputs: list[tuple[str, int, bytes]] = []
    seeds: list[bytes] = []

    def burst(sess):
        c = sess.client
        for _ in range(12):
            seeds.append(bytes(c.command("getSeed", 0, 1).seed))

    probes = [(0.3 + 0.015 * i, burst) for i in range(100)]
    _probe_run(calmap, probes, unlock=None, duration_s=2.0,
               ecu_input=lambda kind, ident, data: inputs.append((kind, ident, bytes(data))))
    assert len(seeds) == 1200 and all(len(s) == 4 for s in seeds)
    tooth = load_database().get_message_by_name("CrankTooth")
    cmd_id = frame_id("XcpCmd")
    # the observer: the last EdgeTime before each GET_SEED
    edges, edge = [], 0
    for kind, ident, data in inputs:
        if kind == "rx" and ident == tooth.frame_id:
            edge = tooth.decode(data, decode_choices=False, scaling=False)["EdgeTime"]
        elif kind == "rx" and ident == cmd_id and data[:2] == b"\xf8\x00":
            edges.append(edge)
    assert len(edges) == len(seeds)
    words = [int.from_bytes(s, "little") for s in seeds]
    old = sum(_old_generator_predicts(words[i - 1] if i else 0x2F6B1D53, edges[i], i) == words[i]
              for i in range(len(words)))
    seen = sum(s in set(seeds[:i]) for i, s in enumerate(seeds))
    assert (old, seen) == (0, 0), f"{old} and {seen} of {len(seeds)} seeds predicted"
    # the hidden counters: the ECU's inputs replayed into the same firmware (deterministic)
    ecu = Ecu("PID")
    lib, out = ecu.lib, ecu.ffi.new("dg_frame_t[]", ecu.lib.DG_COMM_TX_FRAMES)
    ctrs, again = [], []
    for kind, ident, data in inputs:
        if kind == "rx":
            n = lib.dg_comm_rx(ecu.comm, ecu.e, ident, data, len(data), out)
            if ident == cmd_id and data[:2] == b"\xf8\x00":
                ctrs.append(int(ecu.comm.xcp.seed_ctr))
                again.append(bytes(out[0].data[2:6]) if n else b"")
        elif kind == "tick":
            lib.dg_comm_background(ecu.comm, ecu.e, ident, out)
        else:
            ecu.warm_start(scenario("steady").initial_fuel_mg(load_engine_params()))
    assert again == seeds
    from hil.host import secret
    from tests.firmware.test_xcp_protect import model_seed_rk, speck

    true_rk = model_seed_rk(secret.secret_words())
    assert all(speck(true_rk, c).to_bytes(4, "big") == s for c, s in zip(ctrs, seeds))  # the positive control
    guesses = [(0x5EED4D67,) * 4, (0, 0, 0, 1), (0x2F6B1D53, 0x9E3779B9, 0x2545F491, 0x5EED4D67)]
    guesses += [tuple(int.from_bytes(np.random.default_rng(k).bytes(4), "big") for _ in range(4)) for k in range(5)]
    wrong = max(sum(speck(model_seed_rk(g), c).to_bytes(4, "big") == s for c, s in zip(ctrs, seeds)) for g in guesses)
    assert wrong == 0

