"""hil/canbus/logs.py: BLF/ASC/MF4 logs written as the frames come and read back decoded."""

from __future__ import annotations

import math

import can
import pytest

from hil.canbus import FrameCodec, FrameError, FrameLog, read_log, write_log
from tests.hil.canbus.support import CODEC, SAMPLES, assert_close

def mixed_frames(t0: float) -> list[can.Message]:
    codec = FrameCodec()
    out = []
    for i, name in enumerate(list(SAMPLES) * 3):
        out.append(codec.encode(name, timestamp=t0 + round(0.000_137 * i + 0.012_345, 6), **SAMPLES[name]))
    return out


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".mf4"])
@pytest.mark.parametrize("t0", [0.0, 5.5, 1.7e9])
def test_log_round_trip(tmp_path, suffix, t0):
    frames = mixed_frames(t0)
    path = tmp_path / f"bench{suffix}"
    assert write_log(path, frames) == len(frames)
    with can.LogReader(path) as reader:  # python-can's own reader sees plain frames
        raw = list(reader)
    assert [(m.arbitration_id, bytes(m.data)) for m in raw] == [(m.arbitration_id, bytes(m.data)) for m in frames]
    decoded = read_log(path)
    assert len(decoded) == len(frames)
    for d, m in zip(decoded, frames):
        want = CODEC.decode(m)
        assert (d.name, d.counter) == (want.name, want.counter)
        assert d.timestamp == pytest.approx(m.timestamp, abs=1e-6, rel=0)
        assert_close(d.name, d.signals, want.signals)


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".mf4"])
def test_frame_log_streams_frame_by_frame(tmp_path, suffix):
    """FrameLog writes as the frames come (what write_log does for a list), and drops a received
    frame's channel name (a virtual bus's "dieselgov-123-4" is no BLF channel number)."""
    frames = mixed_frames(0.0)
    path = tmp_path / f"stream{suffix}"
    with FrameLog(path) as log:
        for m in frames:
            if m.arbitration_id == 0x90:
                m = can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=m.data,
                                is_extended_id=False, channel="dieselgov-1234567-9-99999999")
            log(m)
        assert log.count == len(frames)
        with pytest.raises(ValueError, match="timestamp"):
            log(can.Message(timestamp=math.inf, arbitration_id=1, data=bytes(8)))
    decoded = read_log(path)
    assert [(d.frame_id, d.timestamp) for d in decoded] == \
        [(m.arbitration_id, pytest.approx(m.timestamp, abs=1e-6)) for m in frames]


def test_read_log_strict_and_suffix(tmp_path):
    path = tmp_path / "foreign.asc"
    frames = mixed_frames(0.0)[:2] + [can.Message(timestamp=1.0, arbitration_id=0x7FF, is_extended_id=False,
                                                  data=bytes(8))]
    write_log(path, frames)
    with pytest.raises(FrameError, match="frame 2"):
        read_log(path)
    assert len(read_log(path, strict=False)) == 2
    with pytest.raises(ValueError, match="suffix"):
        write_log(tmp_path / "x.csv", frames)
    with pytest.raises(ValueError, match="timestamp"):
        write_log(tmp_path / "neg.blf", [can.Message(timestamp=-1.0, arbitration_id=1, data=bytes(8))])


def test_frame_log_writes_the_same_frames_into_each_of_its_logs(tmp_path):
    frames = mixed_frames(0.0)
    paths = [tmp_path / "twin.blf", tmp_path / "twin.mf4"]
    with FrameLog(*paths) as log:
        assert log.path == paths[0] and log.paths == tuple(paths)
        for m in frames:
            log(m)
    a, b = (read_log(p) for p in paths)
    assert [(d.frame_id, d.counter, d.signals) for d in a] == [(d.frame_id, d.counter, d.signals) for d in b]
    assert [d.timestamp for d in b] == pytest.approx([d.timestamp for d in a], abs=1e-9)
