"""The cycle budget: the PowerPC build, the emulator's instruction count, the replay."""

import shutil

import numpy as np
import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import FLASH_BYTES, RAM_BYTES, Emulator, build_elf, measure, summary  # noqa: E402
from hil.budget.emulator import _category  # noqa: E402
from plant.scenarios import scenario  # noqa: E402

# dg_b_sum as gcc 12.2 -O2 compiles it, in capstone's mnemonics (objdump writes the first as mr.), the
# listing the counts below were counted from by hand
LISTING = ["or.", "beq", "lis", "li", "addi", "li", "li", "addi", "mtctr", "addi", "lwz", "addi", "cmplw", "addi",
           "cmplw", "add", "addi", "beqlr", "lwz", "add", "beqlr", "bdnz", "blr", "li", "blr"]
# n = 0: mr., beq (taken), li, blr = 4. n = 1: 2 + 7 set-up + 9 (first half of the loop, beqlr taken)
# = 18. n = 2: those 18 with beqlr not taken, then lwz, add, beqlr cr7 (taken) = 21.
# n = 5: 2 + 7 + 13 + 13 (two full loops: 9 + 3 + bdnz) + 9 = 44.
HAND_COUNT = {0: 4, 1: 18, 2: 21, 5: 44}


@pytest.fixture(scope="module")
def emu():
    return Emulator(build_elf())


def test_instruction_count_matches_a_count_by_hand(emu):
    from capstone import CS_ARCH_PPC, CS_MODE_32, CS_MODE_BIG_ENDIAN, Cs

    start = emu.symbols["dg_b_sum"]
    code = bytes(emu.uc.mem_read(start, 4 * len(LISTING)))
    listing = [i.mnemonic for i in Cs(CS_ARCH_PPC, CS_MODE_32 | CS_MODE_BIG_ENDIAN).disasm(code, start)]
    assert listing == LISTING, "the compiler changed dg_b_sum: count it by hand again"
    emu.write("dg_b_vec", b"".join((i + 1).to_bytes(4, "big") for i in range(16)))
    for n, count in HAND_COUNT.items():
        emu.reset_counts()
        assert emu.call("dg_b_sum", n) == sum(range(1, n + 1))
        assert emu.instructions == count


@pytest.mark.parametrize("mnemonic,category", [("divwu", "divide"), ("mullw", "multiply"), ("mulhwu", "multiply"),
                                               ("lwz", "load"), ("lbzx", "load"), ("stw", "store"), ("stmw", "load_multiple"),
                                               ("bdnz", "branch"), ("beqlr", "branch"), ("add", "integer"),
                                               ("rlwinm", "integer"), ("mtctr", "integer"), ("mfspr", "system")])
def test_instruction_classes(mnemonic, category):
    assert _category(mnemonic) == category


def test_budget_of_a_short_run_and_the_elf_sizes(emu):
    b = measure("DOLMMPC", scenario("steady", duration_s=1.0), emulator=Emulator(build_elf()))
    s = summary(b, 0.10)
    assert s["intervals"] > 50 and s["within"]
    assert 0 < s["mean_cycles"] <= s["p99_cycles"] <= s["worst_cycles"]
    assert s["min_interval_cycles"] == pytest.approx(150e6 * b.h_s.min())
    assert b.by_category["divide"] > 0 and b.by_category["branch_taken"] > 0
    flash = sum(emu.sections.get(k, 0) for k in (".text", ".rodata", ".data"))
    assert 0 < flash < FLASH_BYTES and emu.sections.get(".bss", 0) < RAM_BYTES


def test_the_emulated_firmware_computes_what_the_host_build_computes():
    """Same inputs, same firmware: the emulated ECU's last fuel and h(k) equal the host's."""
    from hil.budget import record_inputs
    from hil.host.build import load

    host = load("release")
    ffi, lib = host.ffi, host.lib
    sc = scenario("first_loading", duration_s=3.0)
    inputs, warm, u0 = record_inputs("DOLMMPC", sc, 0)
    e = Emulator(build_elf())
    assert warm and [k for k, _, _ in inputs].count("warm") == 1  # the takeover at the end of the pre-roll
    e.call("dg_b_init", 0, round(u0 * 2**lib.DG_F_U), 0)
    ecu, comm, out = ffi.new("dg_ecu_t *"), ffi.new("dg_comm_t *"), ffi.new("dg_frame_t[]", lib.DG_COMM_TX_FRAMES)
    lib.dg_ecu_init(ecu, 0)
    lib.dg_comm_init(comm)
    fuel = ffi.offsetof("dg_ecu_t", "last") + ffi.offsetof("dg_gov_out_t", "u")
    checked = 0
    for kind, fid, data in inputs:
        if kind == "warm":
            e.call("dg_b_warm", round(u0 * 2**lib.DG_F_U))
            lib.dg_ecu_warm_start(ecu, round(u0 * 2**lib.DG_F_U))
            continue
        if kind == "tick":
            e.call("dg_b_tick", fid)
            lib.dg_ecu_check(ecu, fid)
            continue
        e.write("dg_b_rx", data)
        n_e = e.call("dg_b_rx_frame", fid)
        n_h = lib.dg_comm_rx(comm, ecu, fid, data, 8, out)
        assert n_e == n_h
        if n_h:
            u_e = e.read_u32(e.symbols["dg_b_ecu"] + fuel)
            assert np.int32(np.uint32(u_e)) == ecu.last.u
            checked += 1
    assert checked > 50


def test_dolmpc_costs_more_cycles_per_step_than_dolmmpc():
    """The paper's computation comparison on the target: the online matrices and the 3x3 solve
    of DOLMPC against DOLMMPC's offline tables."""
    from hil.budget import task_cycles

    sc = scenario("steady", duration_s=1.0)
    lmm = task_cycles("DOLMMPC", sc, emulator=Emulator(build_elf()))
    lm = task_cycles("DOLMPC", sc, emulator=Emulator(build_elf()))
    assert lmm["steps"] > 50 and lm["steps"] == lmm["steps"]
    assert lm["task_mean"] > 2.0 * lmm["task_mean"] > 0


def test_budget_generated_builds_the_other_designs_firmware(tmp_path):
    """``dieselgov budget --generated DIR`` (hil.cli.firmware.other_firmware, in a process of its own): the ELF
    and the host module of DIR, another design's (DOLMMPC-P's wave oscillator on), built beside DIR; the
    session's build/ppc ELF is left as it was. (Before, the budget's stages that build "the" ELF without
    arguments built the design in force's into that path: the cache was locked from its profile and the
    report's sizes were its.)"""
    import dataclasses
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from codegen.elf import read_elf
    from controllers.design_file import load_design
    from hil.budget.elf import ELF
    from hil.cli.app import main
    from hil.host.build import DESIGN

    root = Path(__file__).resolve().parents[3]
    d = load_design(DESIGN)
    d = dataclasses.replace(d, params=d.params.replace(mpc_options={"disturbance_oscillator": 1, "scheduled_weights": 1}))
    path, gen = tmp_path / "predictive.json", tmp_path / "gen"
    path.write_text(d.to_json())
    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    before = ELF.stat().st_mtime_ns if ELF.exists() else None
    code = ("import json, sys; from pathlib import Path; from hil.cli.firmware import other_firmware; "
            "import hil.host.build as hb; elf = other_firmware(Path(sys.argv[1]), Path(sys.argv[2])); "
            "mod = hb.load('release'); from hil.budget.elf import build_elf; "
            "print(json.dumps([str(elf), hasattr(mod.lib, 'DG_DOLMMPC_OSC'), str(build_elf())]))")
    proc = subprocess.run([sys.executable, "-c", code, str(gen), str(path)], capture_output=True, text=True, cwd=root,
                          env=dict(os.environ, PYTHONPATH=str(root)), timeout=900)
    assert proc.returncode == 0, proc.stderr
    elf, osc, default = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(elf) == tmp_path / "gen-ppc" / "dg_ecu.elf" and osc
    # every later default build of that process (the cache profile's, the XCP prices') is that firmware
    assert default == elf
    assert "dg_osc_bins" in read_elf(Path(elf)).symbols
    assert (ELF.stat().st_mtime_ns if ELF.exists() else None) == before
