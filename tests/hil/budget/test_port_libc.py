"""The PowerPC build's own memset and memcpy (firmware/port/dg_port.c), run in the emulator: right at
every alignment and length (the bytes around untouched), and word-wise where the firmware's periodic
path clears and copies (a frame's data, whole words on a word boundary)."""

import shutil

import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import Emulator, build_elf  # noqa: E402

AREA = 96  # bytes of dg_b_out (12 frames of 16 bytes) the tests write: two areas of AREA / 2


@pytest.fixture(scope="module")
def emu():
    return Emulator(build_elf())


def _mem(emu, addr, n):
    return bytes(emu.uc.mem_read(addr, n))


def _cycles(emu, name, *args):
    c0 = emu.total_cycles
    emu.call(name, *args)
    return emu.total_cycles - c0


@pytest.mark.parametrize("offset", [0, 1, 2, 3])
def test_memset_and_memcpy_are_right_at_every_alignment_and_length(emu, offset):
    base = emu.symbols["dg_b_out"]
    half = AREA // 2
    src = bytes((7 * i + 3) & 0xFF for i in range(half))
    for n in range(0, 21):
        for soff in (offset, (offset + 1) % 4):
            emu.uc.mem_write(base, bytes([0x5A]) * AREA)
            emu.uc.mem_write(base + half, src)
            assert emu.call("memset", base + offset, 0x1C3, n) == base + offset  # the byte is c's low 8 bits
            assert _mem(emu, base, half) == bytes([0x5A]) * offset + bytes([0xC3]) * n + \
                bytes([0x5A]) * (half - offset - n), (offset, n)
            emu.uc.mem_write(base, bytes([0x5A]) * half)
            assert emu.call("memcpy", base + offset, base + half + soff, n) == base + offset
            assert _mem(emu, base, half) == bytes([0x5A]) * offset + src[soff:soff + n] + \
                bytes([0x5A]) * (half - offset - n), (offset, soff, n)


def test_a_frames_data_is_cleared_and_copied_by_words(emu):
    """dg_frame_t's data lies on a word boundary, and a clear or a copy of 8 or 16 bytes there costs
    less than the same bytes off the boundary (byte by byte)."""
    from hil.host.build import load

    assert load("release").ffi.offsetof("dg_frame_t", "data") % 4 == 0
    base = emu.symbols["dg_b_out"]
    assert base % 4 == 0
    for n in (8, 16):
        word = _cycles(emu, "memset", base + 4, 0, n)
        byte = _cycles(emu, "memset", base + 5, 0, n)
        assert word < byte, (n, word, byte)
        word = _cycles(emu, "memcpy", base + 4, base + 48, n)
        byte = _cycles(emu, "memcpy", base + 5, base + 49, n)
        assert 2 * word < byte, (n, word, byte)
