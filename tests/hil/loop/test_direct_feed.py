"""The direct firmware's feed gives the firmware every event of a step in the order of
:func:`hil.loop.firing.segments_in_order` (a reference frame before a tooth at the same instant,
a cam edge after it), however the step's events fall."""

from dataclasses import dataclass

import numpy as np
import pytest

from hil.loop.direct import DirectFirmware


class FakeEcu:
    """Records what the firmware is given."""

    def __init__(self):
        self.calls = []

    def set_reference(self, target, ramp):
        self.calls.append(("ref", target, ramp))

    def tooth(self, t_us):
        self.calls.append(("tooth", t_us))
        return ("inj", t_us) if t_us % 7 == 0 else None

    def teeth(self, times_us):
        out = None
        for t in times_us:
            out = self.tooth(t) or out
        return out

    def cam(self, t_us):
        self.calls.append(("cam", t_us))

    def check(self, now_us):
        self.calls.append(("check", now_us))

    def set_boost(self, pa):
        self.calls.append(("boost", pa))


class FakeSchedule:
    def __init__(self, frames):
        self.frames = frames

    def due(self, t_end_s):
        return list(self.frames)


@dataclass
class Seg:
    time_s: float
    tooth_time_s: np.ndarray
    cam_time_s: np.ndarray
    p_im_pa: float = 2e5

    @property
    def tooth_id(self):
        return np.arange(len(self.tooth_time_s))


def fed(seg, frames, *, in_order: bool):
    gov = DirectFirmware.__new__(DirectFirmware)
    gov.ecu, gov._pending = FakeEcu(), None
    gov.schedule = FakeSchedule(frames)
    gov.boost = type("B", (), {"on_bus_pa": staticmethod(lambda p: p)})()
    if in_order:  # every event through segments_in_order, one by one
        gov._feed_in_order(seg, frames)
        gov.ecu.check(round(seg.time_s * 1e6) % 2**32)
        gov.ecu.set_boost(seg.p_im_pa)
    else:
        gov.feed(seg, sensors=True, control=True)
    return gov.ecu.calls, gov._pending


REF = {"TargetSpeed": 900.0, "RampRate": 100.0}


@pytest.mark.parametrize("teeth, cams, frames", [
    ([1e-3, 2e-3, 3e-3], [], []),
    ([1e-3, 2e-3, 3e-3], [2e-3], []),  # a cam edge at a tooth's instant: after it
    ([1e-3, 2e-3, 3e-3], [], [(2e-3, "SpeedReference", REF)]),  # a frame at a tooth's instant: before it
    ([1e-3, 2e-3, 3e-3], [0.5e-3, 3e-3], [(0.0, "SpeedReference", REF), (3.5e-3, "SpeedReference", REF)]),
    ([3e-3, 1e-3, 2e-3], [2e-3], [(2e-3, "SpeedReference", REF)]),  # teeth out of order (huge jitter)
    ([], [1e-3], [(1e-3, "SpeedReference", REF)]),
    ([7e-6, 14e-6, 15e-6], [], []),  # two control steps in one step: the last one's command
])
def test_the_feed_is_segments_in_order(teeth, cams, frames):
    seg = Seg(4e-3, np.array(teeth), np.array(cams))
    assert fed(seg, frames, in_order=False) == fed(seg, frames, in_order=True)
