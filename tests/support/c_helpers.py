"""The firmware-side helpers only the tests use (``c/dg_test_only.c``), in their own cffi module.

They are not part of the firmware (no firmware code calls them): fixed-point compositions the tests
pin (``dg_mul_q``, ``dg_div_q``, ``dg_sdiv_sat``) and ``dg_fhan_q``, fhan of eq (24) from h0 alone
through the observer's own fhan (``firmware/src/dg_fhan.h``). The module is built with the
release variant's flags into ``build/ecu/test_only`` (rebuilt when a source or header changes) and
its declarations are rendered from ``c/dg_test_only.h`` as the firmware's are.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from hil.host.build import BUILD, FIRMWARE, GENERATED, STRICT, VARIANTS, _lock, generated_folder
from hil.host.cdef import render_cdef

C_DIR = Path(__file__).with_name("c")
NAME = "_dg_test_only"


def _digest(cdef: str) -> str:
    h = hashlib.sha256(cdef.encode())
    for path in sorted(C_DIR.glob("*.[ch]")) + sorted((FIRMWARE / "include").glob("*.h")) + \
            sorted((FIRMWARE / "src").glob("*.h")) + sorted(GENERATED.glob("*.h")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(" ".join(STRICT + VARIANTS["release"]).encode())
    h.update(sys.version.encode())
    return h.hexdigest()


def load_test_only():
    """Build if needed and import the test-only module; returns it (``.ffi``, ``.lib``)."""
    if NAME in sys.modules:
        return sys.modules[NAME]
    import cffi

    generated_folder()  # checked, never regenerated: the session pipeline made it (tests/conftest.py)
    out = BUILD / "test_only"
    with _lock("test_only"):
        cdef = render_cdef(["dg_test_only.h"], [C_DIR])
        stamp = out / "stamp"
        digest = _digest(cdef)
        if not (stamp.exists() and stamp.read_text() == digest and list(out.glob(NAME + "*.so"))):
            out.mkdir(parents=True, exist_ok=True)
            for old in out.glob(NAME + "*"):
                if old.is_file():
                    old.unlink()
            # the helpers with the firmware's strict flags (the observer's other static functions,
            # unused here, are not an error), the cffi wrapper as the firmware's is built
            obj = out / "dg_test_only.o"
            incs = [f"-I{d}" for d in (C_DIR, FIRMWARE / "include", FIRMWARE / "src", GENERATED)]
            subprocess.run([os.environ.get("CC", "gcc"), *STRICT, *VARIANTS["release"], "-Wno-unused-function",
                            "-fPIC", *incs, "-c", str(C_DIR / "dg_test_only.c"), "-o", str(obj)], check=True)
            ffi = cffi.FFI()
            ffi.cdef(cdef)
            ffi.set_source(NAME, '#include "dg_test_only.h"\n', include_dirs=[str(C_DIR)],
                           extra_objects=[str(obj)], extra_compile_args=["-O1"])
            ffi.compile(tmpdir=str(out), verbose=False)
            stamp.write_text(digest)
        so = sorted(out.glob(NAME + "*.so"))[0]
        spec = importlib.util.spec_from_file_location(NAME, so)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    sys.modules[NAME] = mod
    return mod
