"""The XCP key of a seed, from the seed&key library (no secret here).

The master's key comes from a shared library with the ASAM / CANape seed&key entry points
(``XCP_GetAvailablePrivileges``, ``XCP_ComputeKeyFromSeed``: ``firmware/seednkey/dg_seednkey.c``),
built from the firmware's own key source ``firmware/src/dg_xcp_key.c`` and the build's secret
header (:mod:`hil.host.secret`) into ``build/xcp/libdg_seednkey.so``: the firmware and the master
are built from one source and one secret, and neither is in git. :func:`library` builds it when a
source, the secret or the compiler changed; pyxcp loads it as its ``seed_n_key_dll``
(:func:`hil.xcp.master.open_master`); :func:`key_for` calls it through ctypes, with the signature
pyxcp calls a ``seed_n_key_function`` with (the cycle budget's replay and the tests use it).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import threading
from pathlib import Path

from hil.host import secret

__all__ = ["SeedKeyError", "key_for", "library"]

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
SOURCES = (FIRMWARE / "src" / "dg_xcp_key.c", FIRMWARE / "seednkey" / "dg_seednkey.c")
LIBRARY = secret.SECRET_DIR / "libdg_seednkey.so"
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Werror", "-fPIC", "-shared",
         "-fvisibility=hidden"]
SEED_BYTES = 4
RESULTS = {1: "the privilege is not available from this library", 2: "the seed length is wrong",
           3: "the room for the key is too small"}

_lock = threading.Lock()
_loaded: dict[str, ctypes.CDLL] = {}


class SeedKeyError(ValueError):
    """The library refused the seed (its result code named)."""


def _digest(cc: str, header: Path) -> str:
    h = hashlib.sha256(" ".join([cc, *FLAGS]).encode())
    for p in [*SOURCES, *sorted((FIRMWARE / "include").glob("dg_xcp*.h")), FIRMWARE / "src" / "dg_xcp_int.h", header]:
        h.update(p.name.encode() + p.read_bytes())
    h.update(subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.encode())
    return h.hexdigest()


def library() -> Path:
    """The seed&key library for the secret in force, built if needed.

    ``build/xcp/libdg_seednkey.so`` (the name a CANape or pyxcp configuration points to) is a copy
    of the build returned here, ``libdg_seednkey-<digest>.so``, whose name changes with its inputs
    (a process that loaded one library keeps it: the dynamic loader caches by name).

    Returns
    -------
    Path
        ``libdg_seednkey-<digest>.so``.

    Raises
    ------
    hil.host.build.BuildError
        If the secret is malformed (:class:`hil.host.secret.SecretError`'s message), no compiler is
        there or the library does not compile.
    """
    from hil.host.build import BuildError

    try:
        header = secret.header()
    except secret.SecretError as exc:
        raise BuildError(str(exc)) from None
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise BuildError(f"C compiler {cc!r} not found: install gcc (apt-get install gcc) or set CC")
    built = LIBRARY.with_name(f"libdg_seednkey-{_digest(cc, header)[:16]}.so")
    with _lock:
        if not built.is_file():
            tmp = built.with_suffix(f".tmp{os.getpid()}")
            cmd = [cc, *FLAGS, f"-I{FIRMWARE / 'include'}", f"-I{FIRMWARE / 'src'}", f"-I{header.parent}",
                   *map(str, SOURCES), "-o", str(tmp)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                raise BuildError(f"building the seed&key library failed:\n{proc.stderr}")
            os.replace(tmp, built)
        if not LIBRARY.is_file() or LIBRARY.read_bytes() != built.read_bytes():
            tmp = LIBRARY.with_suffix(f".tmp{os.getpid()}")
            shutil.copyfile(built, tmp)
            os.replace(tmp, LIBRARY)
    return built


def _lib() -> ctypes.CDLL:
    path = library()
    lib = _loaded.get(str(path))
    if lib is None:
        lib = ctypes.CDLL(str(path))
        lib.XCP_ComputeKeyFromSeed.restype = ctypes.c_uint32
        lib.XCP_ComputeKeyFromSeed.argtypes = [ctypes.c_uint8, ctypes.c_uint8, ctypes.c_char_p,
                                               ctypes.POINTER(ctypes.c_uint8), ctypes.c_char_p]
        _loaded[str(path)] = lib
    return lib


def key_for(resource: int, seed: bytes) -> bytes:
    """The key that unlocks ``resource`` for ``seed``, from the seed&key library.

    Parameters
    ----------
    resource : int
        The XCP resource (1 CAL_PAG, 4 DAQ).
    seed : bytes
        The seed (4 bytes, as GET_SEED gave it).

    Returns
    -------
    bytes
        The key for UNLOCK.

    Raises
    ------
    SeedKeyError
        If the library refuses: a seed of another length, a resource it cannot unlock.
    """
    seed = bytes(seed)
    if not 0 <= resource <= 0xFF:
        raise SeedKeyError(f"resource {resource} is not a byte")
    if len(seed) > 0xFF:
        raise SeedKeyError(f"a seed of {len(seed)} bytes: at most 255")
    buf = ctypes.create_string_buffer(64)
    n = ctypes.c_uint8(64)
    rc = _lib().XCP_ComputeKeyFromSeed(resource, len(seed), seed, ctypes.byref(n), buf)
    if rc != 0:
        raise SeedKeyError(f"XCP_ComputeKeyFromSeed({resource}, {len(seed)}-byte seed): "
                           f"{RESULTS.get(rc, f'result {rc}')}")
    return buf.raw[:n.value]
