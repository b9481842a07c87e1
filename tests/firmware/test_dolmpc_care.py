"""DOLMPC written with the care of DOLMMPC (firmware/src/dg_law_dolmpc.c).

* its first move against the float law (the normal equations of eq 47 solved in float64) over the
  whole input range its formats allow, within a tolerance derived from those formats; its fault
  paths; no undefined behaviour on any input (UBSan);
* the host build against the float DOLMPC controller on every scenario's replay, as close as its
  arithmetic allows (far tighter than the 0.1 % of u_max test_gov.py asks of every law);
* the PowerPC build: no 64-bit division routine (libgcc's __divdi3 and kin) on the law's path,
  checked in the disassembly and counted in the emulator, and its cycles per step against DOLMMPC's.

``dolmpc_move`` is static: a small harness (written here) includes dg_law_dolmpc.c, gives it a calibration
of its own (the weight and the input delay, the only fields the law reads) and exports the move to
ctypes.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.design import gain_matrix, prediction_matrices
from hil.host.build import FIRMWARE, GENERATED, load
from plant.params import load_engine_params
from plant.scenarios import SCENARIO_NAMES, scenario
from tests.support.replay import replay_errors

# the release build's formats and sizes, set by _formats from the session's pipeline (not at import:
# collecting the tests builds nothing)
LIB = None
FB = FC = FT = FX = FD = FU = P = M = W_DESIGN = 0
I32_MAX = 2**31 - 1


@pytest.fixture(scope="module", autouse=True)
def _formats(pipeline):
    """The release build's formats, horizons and design weight as this module's globals."""
    global LIB, FB, FC, FT, FX, FD, FU, P, M, W_DESIGN
    LIB = load("release").lib
    FB, FC, FT, FX, FD, FU = LIB.DG_F_B, LIB.DG_F_C, LIB.DG_F_T, LIB.DG_F_X, LIB.DG_F_D, LIB.DG_F_U
    P, M = LIB.DG_P, LIB.DG_M
    W_DESIGN = int(LIB.dg_cal.gu2_q20)  # (gamma_u / gamma_y)^2 in Q20

HARNESS = r"""
#include "dg_law_dolmpc.c"
dg_cal_t dg_cal = { .delay = T_DELAY, .gu2_q20 = T_W };
dg_table_t dg_tables[DG_N_TABLES];
#ifdef DG_PID_SCHED_N
dg_pid_gains_t dg_pid_sched[DG_PID_SCHED_N];
#endif
int32_t t_dolmpc_move(int32_t b, int32_t c, int32_t h_q, const int32_t *xr, int32_t x, int32_t dx, int32_t dd,
                      int32_t du_prev, uint32_t *fault);
int32_t t_dolmpc_move(int32_t b, int32_t c, int32_t h_q, const int32_t *xr, int32_t x, int32_t dx, int32_t dd,
                      int32_t du_prev, uint32_t *fault)
{
    return dolmpc_move(b, c, h_q, xr, x, dx, dd, du_prev, fault);
}
"""

# a script run in its own process on the UBSan build (an error aborts it)
UB_SCRIPT = r"""
import ctypes, sys
import numpy as np
f = ctypes.CDLL(sys.argv[1]).t_dolmpc_move
f.restype = ctypes.c_int32
f.argtypes = [ctypes.c_int32] * 3 + [ctypes.POINTER(ctypes.c_int32)] + [ctypes.c_int32] * 4 + [ctypes.POINTER(ctypes.c_uint32)]
p = int(sys.argv[2])
rng = np.random.default_rng(int(sys.argv[3]))  # the seed
edge = [-2**31, -2**31 + 1, -2**30, -1, 0, 1, 2**30, 2**31 - 1]
def draw():
    return int(rng.choice(edge)) if rng.random() < 0.3 else int(rng.integers(-2**31, 2**31))
faults = 0
for _ in range(int(sys.argv[4])):
    xr = (ctypes.c_int32 * p)(*[draw() for _ in range(p)])
    fault = ctypes.c_uint32(0)
    du = f(draw(), draw(), draw(), xr, draw(), draw(), draw(), draw(), ctypes.byref(fault))
    assert fault.value in (0, 1) and (fault.value == 0 or du == 0), (du, fault.value)
    faults += fault.value
print("ok", faults)
"""


def _build(tmp: Path, delay: int, w: int, sanitize: bool = False) -> Path:
    src = tmp / "dolmpc_harness.c"
    src.write_text(HARNESS)
    so = tmp / f"dolmpc_{delay}_{w}{'_ubsan' if sanitize else ''}.so"
    flags = ["-fsanitize=undefined", "-fno-sanitize-recover=all", "-O1"] if sanitize else ["-O2"]
    subprocess.run([os.environ.get("CC", "gcc"), "-std=c99", *flags, "-fPIC", "-shared", f"-DT_DELAY={delay}U",
                    f"-DT_W={w}", f"-I{FIRMWARE / 'include'}", f"-I{FIRMWARE / 'src'}", f"-I{GENERATED}", str(src),
                    "-o", str(so)], check=True, capture_output=True, text=True)
    return so


def _load(so: Path):
    f = ctypes.CDLL(str(so)).t_dolmpc_move
    f.restype = ctypes.c_int32
    f.argtypes = [ctypes.c_int32] * 3 + [ctypes.POINTER(ctypes.c_int32)] + [ctypes.c_int32] * 4 + \
        [ctypes.POINTER(ctypes.c_uint32)]

    def move(b, c, h, xr, x, dx, dd, du_prev):
        fault = ctypes.c_uint32(0)
        du = f(int(b), int(c), int(h), (ctypes.c_int32 * P)(*[int(v) for v in xr]), int(x), int(dx), int(dd),
               int(du_prev), ctypes.byref(fault))
        return du, fault.value

    return move


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dolmpc")
    cache = {}

    def get(delay: int, w: int):
        if (delay, w) not in cache:
            cache[delay, w] = _load(_build(tmp, delay, w))
        return cache[delay, w]

    get.tmp = tmp
    return get


def _float_move(b, c, h, xr, x, dx, dd, du_prev, delay, w):
    """The first move of the float law on the same (quantised) inputs, and the tolerance the firmware's
    formats allow it: E_p's quantisation (each term rounded to Q F_X, S_x, S_d and D to 2^-21 of their
    factors at worst) through the gain row, the solve's rounding (30-bit normalisations: cond(H) 2^-24 of
    the largest move) and a few units in Q F_U. Also whether E_p saturates its int32 (then skipped)."""
    bb, cc, hh = b / 2**FB, c / 2**FC, h / 2**FT
    s_x, s_u, s_d, s_prev = prediction_matrices(bb, cc, hh, P, M, delay)
    e = np.asarray(xr) / 2**FX - x / 2**FX - s_x * dx / 2**FX - s_d * dd / 2**FD - s_prev * du_prev / 2**FU
    saturates = bool((np.abs(e) >= 2**31 / 2**FX).any())
    hess = s_u.T @ s_u + w / 2**20 * np.eye(M)
    k = gain_matrix(s_u, 1.0, np.sqrt(w / 2**20))  # (S_u' S_u + w I)^-1 S_u'
    du = k @ e
    de = 4 * 2.0**-FX + 2.0**-21 * (abs(dx) / 2**FX + (hh + 1) * abs(dd) / 2**FD +
                                    delay * (abs(cc * hh) + 8) * abs(du_prev) / 2**FU)
    tol = 8 * 2.0**-FU + np.abs(k[0]).sum() * de + 2.0**-24 * np.linalg.cond(hess) * np.abs(du).max()
    return float(du[0]), float(tol), saturates


def _draw(rng, wide: bool):
    """(b, c, h_q, xr, x, dx, dd, du_prev): the design's envelope, or anything the formats hold with
    0 < a <= 1 (|b|, |c| <= 2^30: codegen's bound; h_q up to 2^31 - 1, i.e. 8 s)."""
    if wide:
        h = int(rng.integers(1, 2**31))
        b = -int(rng.integers(0, min(2**30, int(2**FB * 2**FT / h * 0.999999)) + 1))  # a = 1 + b h > 0
        c = int(rng.integers(-2**30, 2**30 + 1))
        x = int(rng.integers(0, 2**31))
        xr = np.clip(x + rng.integers(-2**24, 2**24, P), 0, I32_MAX)
        dx, dd, du_prev = (int(rng.integers(-2**n, 2**n)) for n in rng.integers(10, 32, 3))
    else:
        h = round(rng.uniform(0.005, 0.14) * 2**FT)
        b = round(rng.uniform(-4.0, -0.5) * 2**FB)
        c = round(rng.uniform(3.0, 10.0) * 2**FC)
        x = round(rng.uniform(300.0, 2000.0) * 2**FX)
        xr = np.clip(x + np.cumsum(np.full(P, round(rng.normal(0, 10) * 2**FX))), 0, I32_MAX)
        dx, dd, du_prev = round(rng.normal(0, 20) * 2**FX), round(rng.normal(0, 500) * 2**FD), \
            round(rng.normal(0, 5) * 2**FU)
    return b, c, h, xr, x, dx, dd, du_prev


# --------------------------------------------------------------------------- the move --
@pytest.mark.parametrize("w", [pytest.param(None, id="design"), 1 << 20, 1 << 10, 1, I32_MAX])
@pytest.mark.parametrize("delay", [0, 1])
def test_the_move_solves_the_normal_equations_over_the_formats_range(harness, delay, w):
    """Within the tolerance its formats allow, in the design's envelope (every other draw) and everywhere
    the formats hold a model with 0 < a <= 1 and an unsaturated E_p, for weights from 2^-20 to 2^11 (the
    old int64 law overflowed outside the design envelope: hundreds of mg off there). The errors seen are
    below a fifth of the tolerance."""
    w = W_DESIGN if w is None else w  # the design's weight (None: known once the build is loaded)
    move = harness(delay, w)
    rng = np.random.default_rng(1000 * delay + w % 997)
    checked = worst = 0.0
    for n in range(600):
        args = _draw(rng, wide=n % 2 == 1)
        want, tol, saturates = _float_move(*args, delay, w)
        du, fault = move(*args)
        assert fault == 0, args
        if saturates:
            continue
        if abs(want) >= I32_MAX / 2**FU * (1 + 1e-6):  # the move itself saturates, with its sign
            assert du == (I32_MAX if want > 0 else -I32_MAX), (args, want, du)
            continue
        worst = max(worst, abs(du / 2**FU - want) / tol)
        checked += 1
    assert checked > 400
    assert worst < 1.0, f"worst error {worst:.3g} x the tolerance"


def test_the_fault_paths_give_no_move(harness):
    move = harness(1, W_DESIGN)
    x = 1200 << FX
    xr = [x + (50 << FX)] * P
    h = round(0.02 * 2**FT)
    c = round(6.0 * 2**FC)
    du, fault = move(round(-2.0 * 2**FB), c, h, xr, x, 0, 0, 0)
    assert fault == 0 and du > 0  # below the reference: more fuel
    assert move(round(0.5 * 2**FB), c, h, xr, x, 0, 0, 0) == (0, 1)  # a = 1 + B h > 1: unstable
    assert move(-(2**30), c, round(0.3 * 2**FT), xr, x, 0, 0, 0) == (0, 1)  # a = 1 - 4 x 0.3 <= 0
    assert move(round(-2.0 * 2**FB), 0, h, xr, x, 0, 0, 0) == (0, 0)  # C = 0: no move acts
    assert move(round(-2.0 * 2**FB), c, 0, xr, x, 0, 0, 0) == (0, 0)  # h = 0
    for w in (0, -5):  # no weight on the move: not positive definite
        assert harness(1, w)(round(-2.0 * 2**FB), c, h, xr, x, 0, 0, 0) == (0, 1)


def test_the_move_has_no_undefined_behaviour_on_any_input(harness):
    """Every argument drawn from the whole int32 range and its edges, on a UBSan build (-fno-sanitize-
    recover: an overflow, a shift out of range or a bad conversion aborts the process)."""
    for seed, (delay, w) in enumerate(((1, W_DESIGN), (0, 1), (1, I32_MAX))):
        try:
            so = _build(harness.tmp, delay, w, sanitize=True)
        except subprocess.CalledProcessError as exc:
            pytest.skip(f"no UBSan build: {exc.stderr[-300:]}")
        proc = subprocess.run([sys.executable, "-c", UB_SCRIPT, str(so), str(P), str(seed), "20000"],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0 and proc.stdout.startswith("ok"), proc.stderr[-3000:]


# ----------------------------------------------------------------------- the replays --
@pytest.mark.parametrize("name", SCENARIO_NAMES)
def test_the_host_dolmpc_follows_the_float_dolmpc_closely(design, name):
    """The replay of test_gov.py, held to 5e-5 mg at every step rather than 0.1 % of u_max (the old
    int64 law was up to 1.4e-4 mg off; this one is within 1.5e-5 mg on every scenario)."""
    from hil.study.runs import simulate

    params = load_engine_params()
    sc = scenario(name)
    f = simulate("DOLMPC", sc, 1, design=design, params=params, ecu_inputs=True)
    u0 = design.params.cranking_fuel_mg if sc.start_from_rest else sc.initial_fuel_mg(params)
    errs, g = replay_errors(f, sc, u0, "DOLMPC")
    assert errs.size > 100
    assert errs.max() <= 5e-5
    assert g.status & LIB.DG_FAULT_ARITH == 0


# ---------------------------------------------------------------------- the PowerPC build --
DIVISIONS = ("__divdi3", "__udivdi3", "__moddi3", "__umoddi3", "__divmoddi4", "__udivmoddi4")
LAW = ("dolmpc_move", "dg_gov_step")  # the law (out of line) and the step it was inlined into before


@pytest.fixture(scope="module")
def ppc():
    pytest.importorskip("unicorn")
    pytest.importorskip("capstone")
    if shutil.which("powerpc-linux-gnu-gcc") is None:
        pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu)")
    from hil.budget import build_elf
    from hil.budget.elf import ELF

    # build_elf's stamp hashes firmware/src/*.c and firmware/include/*.h but not the laws' internal
    # headers (firmware/src/*.h, this law's among them): a law edited since the ELF was built would be
    # measured stale, so the stamp is dropped then (the ELF is rebuilt)
    stamp = ELF.with_suffix(".stamp")
    if ELF.exists() and any(h.stat().st_mtime > ELF.stat().st_mtime for h in (FIRMWARE / "src").glob("*.h")):
        stamp.unlink(missing_ok=True)
    return build_elf()


def _functions(elf: Path) -> list[tuple[int, int, str]]:
    from codegen.elf import read_elf

    return list(read_elf(elf).functions)


def _function_at(funcs, addr: int) -> str:
    for lo, hi, name in funcs:
        if lo <= addr < hi:
            return name
    return "?"


def test_the_law_calls_no_64_bit_division_routine_in_the_disassembly(ppc):
    """No bl from the law (or the step) to libgcc's 64-bit division; the law calls no libgcc routine
    at all (no variable 64-bit shift either)."""
    from capstone import CS_ARCH_PPC, CS_MODE_32, CS_MODE_BIG_ENDIAN, Cs

    from hil.budget import Emulator

    emu = Emulator(ppc)
    funcs = _functions(ppc)
    cs = Cs(CS_ARCH_PPC, CS_MODE_32 | CS_MODE_BIG_ENDIAN)
    seen = 0
    for lo, hi, name in funcs:
        if name not in LAW:
            continue
        seen += 1
        calls = set()
        for ins in cs.disasm(bytes(emu.uc.mem_read(lo, hi - lo)), lo):
            if ins.mnemonic == "bl":
                calls.add(_function_at(funcs, int(ins.op_str.strip(), 0)))
        assert not calls & set(DIVISIONS), f"{name} calls {sorted(calls & set(DIVISIONS))}"
        if name == "dolmpc_move":
            assert not {c for c in calls if c.startswith("__")}, f"dolmpc_move calls {sorted(calls)}"
    assert seen >= 1


def test_a_dolmpc_step_never_calls_a_64_bit_division_routine(ppc):
    """Every entry into a 64-bit division routine during DOLMPC steps, by its caller: none, from the law
    or from the scheduling of B and C (interpolated_bc, dg_gov_int.h: one dg_udiv64_32 since issue 14)."""
    from unicorn import UC_HOOK_CODE
    from unicorn import ppc_const as PC

    from hil.budget import Emulator, task_cycles

    emu = Emulator(ppc)
    funcs = _functions(ppc)
    entries = {emu.symbols[n]: n for n in DIVISIONS if n in emu.symbols}
    callers: dict[str, int] = {}

    def hook(uc, addr, size, _):
        if addr in entries:
            who = _function_at(funcs, uc.reg_read(PC.UC_PPC_REG_LR) - 4)
            callers[who] = callers.get(who, 0) + 1

    for addr in entries:
        emu.uc.hook_add(UC_HOOK_CODE, hook, begin=addr, end=addr)
    if "__divdi3" in emu.symbols:  # the hook sees a call (from the bench's return page: "?")
        emu.call_uncounted("__divdi3", 0, 10, 0, 3)
        assert callers.pop("?", 0) == 1
    r = task_cycles("DOLMPC", scenario("steady", duration_s=1.0), emulator=emu)
    assert r["steps"] > 50
    assert not callers, callers


def test_dolmpc_costs_its_algorithm_not_careless_arithmetic(ppc):
    """The online matrices and the m x m solve against DOLMMPC's tables: more than twice (test_budget.py)
    but less than six times DOLMMPC's cycles a step (the int64 law with 64-bit divisions: about nine)."""
    from hil.budget import Emulator, task_cycles

    sc = scenario("steady", duration_s=1.0)
    lmm = task_cycles("DOLMMPC", sc, emulator=Emulator(ppc))
    lm = task_cycles("DOLMPC", sc, emulator=Emulator(ppc))
    assert lm["steps"] == lmm["steps"] > 50
    assert 2.0 * lmm["task_mean"] < lm["task_mean"] < 6.0 * lmm["task_mean"]
