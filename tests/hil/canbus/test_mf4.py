"""The MDF4 bus log's writer (hil/canbus/mf4.py, ASAM bus logging): refused before anything is made in
a missing folder, the file appearing whole when closed, one batch of frames held however many come.
A real SIL run's log, decoded with the DBC, is tested in tests/hil/test_mdf.py."""

from __future__ import annotations

import can
import pytest
from asammdf import MDF

from hil.canbus import FrameLog
from hil.canbus.mf4 import BusLogWriter


def test_a_bus_log_in_a_missing_folder_is_refused_before_any_log_is_made(tmp_path):
    with pytest.raises(FileNotFoundError, match="folder does not exist"):
        BusLogWriter(tmp_path / "nope" / "bus.mf4")
    with pytest.raises(FileNotFoundError):  # its BLF twin is not left behind either
        FrameLog(tmp_path / "bus.blf", tmp_path / "nope" / "bus.mf4")
    assert not list(tmp_path.iterdir())


def test_the_bus_log_appears_whole_when_closed(tmp_path):
    path = tmp_path / "bus.mf4"
    w = BusLogWriter(path, batch=3)
    for i in range(10):
        w.on_message_received(can.Message(timestamp=0.001 * i, arbitration_id=0x700, data=bytes(8), is_extended_id=False))
    assert not path.exists()  # still in its temporary file
    w.stop()
    w.stop()
    assert [p.name for p in tmp_path.iterdir()] == ["bus.mf4"]
    with can.LogReader(path) as r:
        assert [m.timestamp for m in r] == pytest.approx([0.001 * i for i in range(10)], abs=1e-12)


def test_the_bus_log_holds_one_batch_of_frames_however_many_come(tmp_path):
    import tracemalloc

    frames = [can.Message(timestamp=5e-4 * i, arbitration_id=0x80 + i % 3, data=bytes([i % 256] * 8),
                          is_extended_id=False) for i in range(20_000)]
    held, peaks = [], []
    for n in (5_000, 20_000):  # both past the first hand-over to asammdf (4 096 frames)
        w = BusLogWriter(tmp_path / f"n{n}.mf4")
        tracemalloc.start()
        try:
            for m in frames[:n]:
                w.on_message_received(m)
            now, peak = tracemalloc.get_traced_memory()
            held.append(now)
            peaks.append(peak)
        finally:
            tracemalloc.stop()
            w.stop()
    assert abs(held[1] - held[0]) < 20_000, held  # the buffers, not ~100 B a frame (1.5 MB more)
    assert max(peaks) < 2_000_000, peaks  # a batch handed over and compressed
    with MDF(tmp_path / "n20000.mf4") as mdf:
        assert mdf.get("CAN_DataFrame.ID").samples.size == 20_000
