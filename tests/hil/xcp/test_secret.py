"""The XCP device secret is a build input (hil/host/secret.py), in no file of the repository, and the
master's key comes from the seed&key library built from it (hil/xcp/seedkey.py)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def test_the_secret_is_in_no_file_of_the_repository(pipeline):
    """The secret the firmware is built with (its keys are XTEA under it:
    test_xcp_protect.py::test_the_firmwares_key_is_xtea_under_the_build_secret) appears in no file git
    tracks, in any spelling: hex digits, words, bytes; the master's key module holds none."""
    from hil.xcp import seedkey

    assert not any(n.isupper() and "SECRET" in n for n in vars(seedkey)), "hil/xcp/seedkey.py holds the key's secret"
    from hil.host import secret

    words = secret.secret_words()
    raw = b"".join(w.to_bytes(4, "big") for w in words)
    needles = [raw, raw.hex().encode(), raw.hex().upper().encode()]
    needles += [f"{w:08x}".encode() for w in words] + [f"{w:08X}".encode() for w in words]
    needles += [w.to_bytes(4, "little") for w in words] + [w.to_bytes(4, "big") for w in words]
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    assert len(files) > 100
    for name in filter(None, files):
        path = ROOT / name.decode()
        if path.is_file():
            data = path.read_bytes()
            assert not any(n in data for n in needles), f"{name.decode()} holds the XCP secret"
    # nor does the default's file, or the header, sit where git would see it
    ignored = subprocess.run(["git", "check-ignore", str(secret.DEV_SECRET), str(secret.HEADER)], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    assert len(ignored) == 2


def test_the_secret_is_a_build_input(tmp_path, monkeypatch):
    from hil.host import secret

    monkeypatch.setenv(secret.ENV, str(tmp_path / "none.hex"))
    with pytest.raises(secret.SecretError, match="not a file"):
        secret.secret_words()
    for text, what in (("0123", "4 hexadecimal digits, not 32"), ("zz" * 16, "not hexadecimal"),
                       ("00" * 16, "all-zero")):
        (tmp_path / "s.hex").write_text(text)
        monkeypatch.setenv(secret.ENV, str(tmp_path / "s.hex"))
        with pytest.raises(secret.SecretError, match=what):
            secret.secret_words()
    (tmp_path / "s.hex").write_text("0x00112233 44556677\n8899aabb ccddeeff\n")
    assert secret.secret_words() == (0x00112233, 0x44556677, 0x8899AABB, 0xCCDDEEFF)
    assert secret.secret_source() == f"{secret.ENV}={tmp_path / 's.hex'}"
    proc = subprocess.run([os.environ.get("PYTHON", str(ROOT / ".venv/bin/python")), "-m", "hil.host.secret"], cwd=ROOT,
                          env=dict(os.environ, **{secret.ENV: str(tmp_path / "none.hex")}), capture_output=True,
                          text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"{secret.ENV} names" in proc.stderr


def test_the_library_refuses_what_it_cannot_unlock():
    from hil.xcp.seedkey import SeedKeyError, key_for

    with pytest.raises(SeedKeyError, match="privilege"):
        key_for(2, b"\x01\x02\x03\x04")
    with pytest.raises(SeedKeyError, match="seed length"):
        key_for(1, b"\x01\x02\x03")


def test_a_bad_secret_stops_a_build_with_one_line(tmp_path):
    """The host build (and so every command that loads the firmware) refuses a missing secret file with
    one line naming the variable, exit 2, and touches no build output."""
    env = dict(os.environ, DIESELGOV_XCP_SECRET=str(tmp_path / "missing.hex"))
    proc = subprocess.run([str(ROOT / ".venv" / "bin" / "python"), "-m", "hil.host.build"], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "DIESELGOV_XCP_SECRET names" in proc.stderr


def test_the_library_has_the_asam_entry_points():
    import ctypes

    from hil.xcp.seedkey import library

    lib = ctypes.CDLL(str(library()))
    priv = ctypes.c_uint8(0)
    assert lib.XCP_GetAvailablePrivileges(ctypes.byref(priv)) == 0 and priv.value == 0x05
    f = lib.XCP_ComputeKeyFromSeed
    f.restype = ctypes.c_uint32
    f.argtypes = [ctypes.c_uint8, ctypes.c_uint8, ctypes.c_char_p, ctypes.POINTER(ctypes.c_uint8), ctypes.c_char_p]
    key, n = ctypes.create_string_buffer(8), ctypes.c_uint8(3)
    assert f(1, 4, b"\x01\x02\x03\x04", ctypes.byref(n), key) == 3  # room for 3 bytes: too small
    n.value = 8
    assert f(1, 4, b"\x01\x02\x03\x04", ctypes.byref(n), key) == 0 and n.value == 4
    # only the symbols of the ASAM interface are exported: the key function's internals are hidden
    out = subprocess.run(["nm", "-D", "--defined-only", str(library())], capture_output=True, text=True).stdout
    exported = {line.split()[-1] for line in out.splitlines() if " T " in line}
    assert exported == {"XCP_GetAvailablePrivileges", "XCP_ComputeKeyFromSeed"}


def test_the_development_default_is_drawn_once_and_kept(tmp_path, monkeypatch):
    from hil.host import secret

    monkeypatch.delenv(secret.ENV, raising=False)
    monkeypatch.setattr(secret, "SECRET_DIR", tmp_path / "xcp")
    monkeypatch.setattr(secret, "DEV_SECRET", tmp_path / "xcp" / "dev-secret.hex")
    first = secret.secret_words()
    assert (tmp_path / "xcp" / "dev-secret.hex").stat().st_mode & 0o077 == 0  # readable by its owner only
    assert secret.secret_words() == first and any(first)
    assert sorted(p.name for p in (tmp_path / "xcp").iterdir()) == ["dev-secret.hex"]  # no temporary left
