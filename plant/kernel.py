"""The engine model's two hot loops compiled: the gas path's step and the crank's integration.

The model is numpy and Python (:mod:`plant.gaspath`, :mod:`plant.crank`); a step of a few grid
points spends its time in the calls, not the arithmetic. ``plant/csrc/dg_plant.c`` is the same
arithmetic, operation for operation and in the same order, on IEEE doubles: built without
floating-point contraction (``-ffp-contract=off``) and with ``pow`` and ``expm1`` left to the C
library Python's ``**`` and :func:`math.expm1` call (``-fno-builtin``: GCC would otherwise fold
``pow(x, 2.0)`` into ``x * x``, which is not the library's answer). The results are the Python
forms' bit for bit (``tests/plant/test_kernel.py`` over wide random states; the closed loop's record
digests pin the whole). A value that is not finite is not decided in C: the Python form runs again
and raises or answers as it always did.

The module is built on first use with cffi into ``build/plant/`` (one build at a time, a lock
file), and rebuilt when the source changes. ``DG_PLANT_KERNEL=python`` runs the Python forms (the
reference); without a C compiler the model warns once and runs them too.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import sys
import warnings
from pathlib import Path

__all__ = ["kernel", "KernelUnavailable"]

ROOT = Path(__file__).resolve().parents[1]
SOURCE = Path(__file__).resolve().parent / "csrc"
BUILD = ROOT / "build" / "plant"
MODULE = "_dg_plant_kernel"
FLAGS = ["-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin", "-fno-finite-math-only"]

_CDEF = """
typedef struct {
    double p0, k_im, k_em0, t_im, exh_heat, c_pi, omega_ref, comp_denom, k_loss, comp_work, exp_c, exp_t,
        turb_work, a_t, r_e, p0_sq, d2_lin, comp_slope, comp_dslope, root_lin, j_tc, c_b, w_ic_per_pa_rpm;
    double max_step_s, head_lin;
} pk_gas;
int pk_gas_step(const pk_gas *g, double *state, double dt_s, double speed_rpm, double fuel_kg_s,
                double burned_kg_s);
typedef struct { double half, k_e, e_stall, rpm_per_rad_s, starter_torque, starter_free; } pk_crank;
int pk_crank_integrate(const pk_crank *k, const double *trace_dv, const int64_t *flat, const double *g_im,
                       const double *g_em, const double *dv_sum_p0, int n_cyl, int length, double p_im,
                       double p_em, double e0, double loss, double a2, double a1, double a0, double k_el,
                       int starter, double t_start, double *times, double *speed, double *energy, double *m_ip);
"""

PK_OK, PK_STALL, PK_AGAIN = 0, 1, 2


class KernelUnavailable(RuntimeError):
    """The compiled kernel cannot be built or loaded here (the reason in the message)."""


def _digest() -> str:
    h = hashlib.sha256()
    for p in sorted(SOURCE.glob("*.[ch]")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    h.update(" ".join(FLAGS).encode() + _CDEF.encode())
    return h.hexdigest()[:16]


@contextlib.contextmanager
def _lock():
    import fcntl

    BUILD.mkdir(parents=True, exist_ok=True)
    with open(BUILD / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _build(out: Path) -> None:
    import cffi

    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        raise KernelUnavailable(f"no C compiler {cc!r} (apt-get install gcc, or set CC)")
    ffi = cffi.FFI()
    ffi.cdef(_CDEF)
    ffi.set_source(MODULE, '#include "dg_plant.h"\n', sources=[str(SOURCE / "dg_plant.c")],
                   include_dirs=[str(SOURCE)], extra_compile_args=FLAGS, libraries=["m"])
    try:
        ffi.compile(tmpdir=str(out), verbose=False)
    except Exception as exc:  # cffi's VerificationError, distutils' CompileError
        raise KernelUnavailable(f"building {SOURCE / 'dg_plant.c'} failed: {exc}") from exc


def _load():
    if MODULE in sys.modules:
        return sys.modules[MODULE]
    digest = _digest()
    out = BUILD / digest
    try:
        with _lock():
            if not list(out.glob(MODULE + "*.so")):
                tmp = BUILD / f"{digest}.tmp{os.getpid()}"
                shutil.rmtree(tmp, ignore_errors=True)
                _build(tmp)
                tmp.rename(out)  # whole or not at all
    except OSError as exc:
        raise KernelUnavailable(f"cannot build into {BUILD}: {exc}") from exc
    so = sorted(out.glob(MODULE + "*.so"))[0]
    spec = importlib.util.spec_from_file_location(MODULE, so)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[MODULE] = mod
    return mod


_STATE: dict[str, object] = {}


def kernel():
    """The compiled module (``.ffi``, ``.lib``), or None: ``DG_PLANT_KERNEL=python``, or it cannot be
    built here (a warning says why, once per process)."""
    choice = os.environ.get("DG_PLANT_KERNEL", "c").strip().lower()
    if choice not in ("c", "python"):
        raise ValueError(f"DG_PLANT_KERNEL={choice!r}: choose c (the compiled kernel, default) or python")
    if choice == "python":
        return None
    if "module" not in _STATE:
        try:
            _STATE["module"] = _load()
        except KernelUnavailable as exc:
            warnings.warn(f"plant kernel not available, the engine model runs its Python forms: {exc}",
                          RuntimeWarning, stacklevel=2)
            _STATE["module"] = None
    return _STATE["module"]
