"""The XCP slave's cycles per frame on the emulated e200z4 (hil/budget/xcp.py)."""

import shutil

import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import build_elf  # noqa: E402
from hil.budget.xcp import measure_xcp, xcp_section  # noqa: E402
from hil.host.build import GENERATED  # noqa: E402


@pytest.fixture(scope="module")
def rows():
    return measure_xcp(elf=build_elf(), context=GENERATED / "dg_context.json")


def test_a_session_runs_on_the_target_and_every_frame_is_bounded(rows):
    by = {r.command: r for r in rows}
    assert by["CONNECT"].answer[:1] == b"\xff" and by["CONNECT"].answer[2] & 1 == 1  # Motorola: big-endian build
    assert by["UNLOCK (CAL_PAG)"].answer[:1] == b"\xff" and by["UNLOCK (DAQ)"].answer[:2] == b"\xff\x00"
    assert by["DOWNLOAD 4"].answer[:1] == b"\xff"
    assert by["refused: DOWNLOAD out of range"].answer[:2] == b"\xfe\x22"
    assert by["refused: SHORT_UPLOAD outside"].answer[:2] == b"\xfe\x24"
    assert by["refused: unknown command"].answer[:2] == b"\xfe\x20"
    commit, step = rows[-2], rows[-1]
    assert "commit and derive" in commit.command and "3 DTOs" in commit.command and "3 DTOs" in step.command
    assert commit.cycles_flat > step.cycles_flat  # the commit's copy and dg_cal_derive come on top
    for r in rows[:-2] + [step]:
        assert 0 < r.cycles_flat <= r.cycles < 4000, r  # bounded: no frame loops over more than its pools
    # the step that commits a DOWNLOAD re-derives the calibration (the trip's four 64/32 divisions, the gain
    # sums): its instructions are bounded alike; cold at the 150 MHz memory system it costs more (the note)
    assert 0 < commit.cycles_flat < 4000 and commit.cycles_flat <= commit.cycles, commit


def test_the_section_names_the_worst(rows):
    text = xcp_section(rows)
    worst = max(rows, key=lambda r: r.cycles)
    assert f"Worst: {worst.command}, {worst.cycles} cycles" in text and text.count("\n| ") == len(rows) + 2  # header, rule, rows
