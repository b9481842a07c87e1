"""Which task sends which frame (firmware/src/dg_comm.c, the port's handlers): a control step sends what
must go at every step -- the injection (twice) and EcuStatus, the step's outputs -- and the background
task (the PIT, every ``PIT_US``) sends EcuMode at its DBC cycle time (GenMsgCycleTime) and at its next
run after the mode, the active model or the fault word changed.

The ECU runs here as the port runs it (firmware/port/dg_port_isr.c): a control step's frames are
``dg_comm_step``'s (``output()``), the background's are ``dg_comm_background``'s (``dg_isr_pit``), the
speed reference arrives through ``dg_comm_rx``; the engine model closes the loop."""

from __future__ import annotations

import can
import pytest

from hil.canbus import FrameCodec, load_database
from hil.host.ecu import Ecu
from plant.params import load_engine_params
from plant.scenarios import scenario
from tests.support.wheel import firing_edges

P = load_engine_params()
DB = load_database()
MODE_CYCLE_US = DB.get_message_by_name("EcuMode").cycle_time * 1000  # 100 ms
REFERENCE_CYCLE_US = DB.get_message_by_name("SpeedReference").cycle_time * 1000
PIT_US = 10_000  # the background timer's period (dg_port_hw.h: PIT channel 0)


class PortBench:
    """The firmware's task set on the engine model: control points, the PIT, the telegraph.

    ``sent`` holds (t_us, task, decoded frame) of every frame the ECU sent, task "step",
    "background" or "rx"; ``steps`` the time of every control step."""

    def __init__(self, *, name: str = "steady", target_rpm: float = 1500.0):
        sc = scenario(name, noise_fraction=0.0)
        self.eng = sc.make_engine(P, seed=7, record=False)
        self.ecu = Ecu("DOLMMPC")
        self.ecu.warm_start(sc.initial_fuel_mg(P))
        self.lib, self.ffi = self.ecu.lib, self.ecu.ffi
        self.codec = FrameCodec()
        self.target_rpm = target_rpm
        self.out = self.ffi.new("dg_frame_t[]", self.lib.DG_COMM_TX_FRAMES)
        self.inj = self.ffi.new("dg_injection_t *")
        self.sent: list[tuple[int, str, object]] = []
        self.steps: list[int] = []
        self.next_pit_us = 0
        self.next_reference_us = 0
        self.rec = self.eng.step_firing()

    def _take(self, n: int, t_us: int, task: str) -> None:
        for i in range(n):
            f = self.out[i]
            msg = can.Message(arbitration_id=int(f.id), is_extended_id=False,
                              data=bytes(self.ffi.buffer(f.data, f.len)))
            self.sent.append((t_us, task, self.codec.decode(msg)))

    def receive(self, msg: can.Message, t_us: int) -> None:
        n = self.lib.dg_comm_rx(self.ecu.comm, self.ecu.e, msg.arbitration_id, bytes(msg.data), len(msg.data),
                                self.out)
        self._take(n, t_us, "rx")

    def _until(self, t_us: int) -> None:
        """The PIT and the telegraph up to (before) t_us."""
        while min(self.next_pit_us, self.next_reference_us) < t_us:
            if self.next_reference_us <= self.next_pit_us:
                msg = self.codec.encode("SpeedReference", TargetSpeed=self.target_rpm, RampRate=100.0,
                                        Governor="DOLMMPC")
                self.receive(msg, self.next_reference_us)
                self.next_reference_us += REFERENCE_CYCLE_US
            else:
                n = self.lib.dg_comm_background(self.ecu.comm, self.ecu.e, self.next_pit_us & 0xFFFFFFFF, self.out)
                self._take(n, self.next_pit_us, "background")
                self.next_pit_us += PIT_US

    def run(self, until_s: float) -> "PortBench":
        lib, ecu = self.lib, self.ecu
        while self.eng.time_s < until_s:
            rec = self.rec
            ecu.set_boost(rec.p_im_pa)
            cylinder = 0
            for _, t_us, kind in firing_edges(rec):
                self._until(t_us)
                if kind:
                    lib.dg_ecu_cam(ecu.e, t_us & 0xFFFFFFFF)
                elif lib.dg_ecu_tooth(ecu.e, t_us & 0xFFFFFFFF, self.inj):
                    self.steps.append(t_us)
                    cylinder, soi, pulse = int(self.inj.cylinder), self.inj.soi_deg10 / 10.0, int(self.inj.pulse_us)
                    self._take(lib.dg_comm_step(ecu.comm, ecu.e, self.inj, self.out), t_us, "step")
            if cylinder:
                self.eng.inject(cylinder, soi, pulse_us=pulse)
            self.rec = self.eng.step_firing()
        return self

    def of(self, name: str, t0_us: int = 0) -> list[tuple[int, str, object]]:
        return [(t, task, d) for t, task, d in self.sent if d.name == name and t >= t0_us]


@pytest.fixture(scope="module")
def steady():
    return PortBench().run(3.0)


def test_a_control_step_sends_its_injection_and_status_and_not_the_mode(steady):
    by_step: dict[int, list[str]] = {}
    for t, task, d in steady.sent:
        if task == "step":
            by_step.setdefault(t, []).append(d.name)
    assert len(by_step) == len(steady.steps) > 100
    assert all(names == ["InjectorCommand", "InjectorCommand", "EcuStatus"] for names in by_step.values()), \
        sorted({tuple(v) for v in by_step.values()})


def test_ecu_mode_goes_out_at_its_dbc_cycle_time_from_the_background(steady):
    """Running steadily in closed loop (nothing changes after the first second): one EcuMode per DBC
    cycle time, each from the background, the gap within one PIT period of the cycle time."""
    assert steady.ecu.mode == steady.lib.DG_MODE_CLOSED and steady.ecu.faults == ()
    modes = steady.of("EcuMode", 1_000_000)
    assert modes and all(task == "background" for _, task, _ in modes)
    gaps = [b - a for (a, _, _), (b, _, _) in zip(modes, modes[1:])]
    assert gaps and all(MODE_CYCLE_US <= g < MODE_CYCLE_US + PIT_US for g in gaps), gaps
    span_us = steady.steps[-1] - 1_000_000
    assert len(modes) <= span_us // MODE_CYCLE_US + 1
    assert len([t for t in steady.steps if t >= 1_000_000]) > 5 * len(modes)  # not at every step
    assert all(d.signals["Mode"] in ("CLOSED", 1) and d.signals["FaultWord"] == 0 for _, _, d in modes)


def test_a_change_of_the_fault_word_goes_out_at_the_next_background_run():
    """A refused SpeedReference (BAD_INPUT) between two cyclic EcuModes: the next background run
    sends EcuMode with the bit, not one cycle time later."""
    bench = PortBench().run(1.0)
    t_us = bench.steps[-1] + 1
    last = bench.of("EcuMode")[-1][0]
    assert t_us - last < MODE_CYCLE_US - 2 * PIT_US  # the cyclic one is not due for a while yet
    bad = bench.codec.encode_raw("SpeedReference", TargetSpeed=12000, RampRate=800, Governor=2)  # no law: refused
    bench.receive(bad, t_us)
    assert bench.ecu.faults == ("BAD_INPUT",)
    bench.run(1.3)
    after = bench.of("EcuMode", t_us)
    assert after[0][1] == "background" and after[0][0] - t_us <= PIT_US
    assert after[0][2].signals["FaultWord"] & bench.lib.DG_FAULT_BAD_INPUT
    # then cyclic again from there
    gaps = [b - a for (a, _, _), (b, _, _) in zip(after, after[1:])]
    assert gaps and all(MODE_CYCLE_US <= g < MODE_CYCLE_US + PIT_US for g in gaps), gaps
