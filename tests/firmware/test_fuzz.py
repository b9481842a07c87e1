"""The fuzz target (firmware/fuzz/): its seed corpus replays clean, its checks fire, its known
findings still reproduce, and `make fuzz`'s report parsing.

The target is built here with clang, ASan and UBSan, with dg_replay.c as main (no libFuzzer
loop: the same LLVMFuzzerTestOneInput run once per file); skipped where clang is missing.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FUZZ = ROOT / "firmware" / "fuzz"
CORPUS = FUZZ / "corpus"
FINDINGS = FUZZ / "findings"

# Open findings: replaying them must still fail until the firmware is fixed; then the strict xfail
# turns into a failure, to say: delete the entry here and FUZZ_RECOVERY=0 in .ci/run. None is open:
# the decoder's subharmonic locks (crank-subharmonic-lock-*.bin) were fixed in dg_crank.c (a search
# cannot confirm a reference the wheel does not have) and now replay clean as regression inputs.
OPEN_FINDINGS: dict[str, str] = {}


def _load_run():
    spec = importlib.util.spec_from_file_location("dg_fuzz_run", FUZZ / "run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


run = _load_run()


def _have_clang() -> bool:
    try:
        run.tool("clang")
    except run.FuzzError:
        return False
    return True


needs_clang = pytest.mark.skipif(not _have_clang(), reason="clang not installed (apt-get install clang; .ci/run does)")
SANITIZE_NO_FUZZER = ["-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """Build variants of the target with the replay main: replay(name, extra flags) -> path."""
    out = tmp_path_factory.mktemp("fuzz")
    built: dict[tuple, Path] = {}

    def get(*flags: str) -> Path:
        if flags not in built:
            exe = out / f"replay{len(built)}"
            built[flags] = run.compile_target(exe, SANITIZE_NO_FUZZER + list(flags), [FUZZ / "dg_replay.c"])
        return built[flags]

    return get


def _replay(exe: Path, *paths: Path, trace: bool = False) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin", "ASAN_OPTIONS": "detect_leaks=0"}
    if trace:
        env["DG_FUZZ_TRACE"] = "1"
    return subprocess.run([str(exe), *map(str, paths)], capture_output=True, text=True, env=env, timeout=300)


def test_seed_corpus_is_small_and_present():
    seeds = sorted(CORPUS.iterdir())
    assert len(seeds) >= 5
    assert sum(p.stat().st_size for p in seeds) < 50_000
    assert any(p.name.startswith("bench-") for p in seeds)


def test_hand_made_seeds_are_what_the_script_writes():
    sys.path.insert(0, str(FUZZ))
    try:
        import make_corpus
    finally:
        sys.path.remove(str(FUZZ))
    for name, data in make_corpus.hand_seeds().items():
        assert (CORPUS / name).read_bytes() == data, f"{name}: run python firmware/fuzz/make_corpus.py"


@needs_clang
def test_seed_corpus_replays_clean_and_governs_again(replay):
    proc = _replay(replay(), CORPUS, trace=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    governed = [ln for ln in proc.stderr.splitlines() if "clean stream: governed from control step" in ln]
    assert len(governed) == len(list(CORPUS.iterdir()))
    # the bench traffic is accepted (not refused at the E2E check) and governs during the fuzz part
    runs = [ln for ln in proc.stderr.splitlines() if ln.startswith("dg_fuzz: input of")]
    assert sum("control steps 0," not in ln for ln in runs) == len(runs)


@needs_clang
def test_replay_is_deterministic(replay):
    a = _replay(replay(), CORPUS, trace=True)
    b = _replay(replay(), CORPUS, trace=True)
    assert a.stderr == b.stderr


@needs_clang
def test_an_undefined_status_bit_is_a_finding(replay):
    # pretend DG_BAD_INPUT (bit 7) were not defined: the garbage seed sets it, the target must abort
    exe = replay("-DDG_FUZZ_FAULT_MASK=0x7FUL")
    proc = _replay(exe, CORPUS / "garbage.bin")
    assert proc.returncode != 0
    assert "invariant violated: ECU status has undefined bits" in proc.stderr


@needs_clang
def test_the_xcp_memory_check_is_a_finding(replay):
    # pretend the slave's int16[4] were read-only: the XCP seed's download into it must abort
    proc = _replay(replay("-DDG_FUZZ_XCP_CHECK_FIRES=1"), CORPUS / "xcp-session.bin")
    assert proc.returncode != 0
    assert "invariant violated: XCP: a byte outside the writable objects changed" in proc.stderr


@needs_clang
def test_the_xcp_seed_drives_the_slave(replay, tmp_path):
    stats = tmp_path / "stats.txt"
    env = {"PATH": "/usr/bin:/bin", "ASAN_OPTIONS": "detect_leaks=0", "DG_FUZZ_STATS": str(stats)}
    proc = subprocess.run([str(replay()), str(CORPUS / "xcp-session.bin")], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    st = run.read_stats(stats)
    assert st["xcp_frames"] > 40 and st["xcp_positive"] > 20 and st["xcp_refused"] >= 5
    assert st["xcp_commits"] >= 2 and st["xcp_dtos"] == 6


@needs_clang
def test_the_xcp_commit_check_is_a_finding(replay):
    # pretend every staged object may commit: the seed's half-written objects must make the check abort
    proc = _replay(replay("-DDG_FUZZ_XCP_MODEL_FIRES=1"), CORPUS / "xcp-session.bin")
    assert proc.returncode != 0
    assert "invariant violated: XCP: the commit wrote other than the objects staged whole or released" in proc.stderr


@needs_clang
def test_the_ecu_xcp_seed_drives_the_ecus_slave_among_the_engine_frames(replay):
    """XcpCmd frames through dg_comm_rx between the teeth: a row switched at a step, a half row
    dropped at DISCONNECT, a refused block's frame dropped, DAQ at the steps, a wrong key delaying the
    next unlock; then the clean stream governs on the released calibration."""
    proc = _replay(replay(), CORPUS / "xcp-ecu-session.bin", trace=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(ln for ln in proc.stderr.splitlines() if ln.startswith("dg_fuzz: the ECU's XCP slave:"))
    def number(label: str) -> int:
        return int(re.search(label + r" (\d+)", line).group(1))

    assert int(re.search(r"slave: (\d+) frames", line).group(1)) >= 50
    assert number("wrong keys") == 1 and number("delayed") == 1 and number("calibration switches") == 2
    assert number("DAQ packets") > 0 and number("block frames dropped") == 1
    assert "clean stream: governed from control step" in proc.stderr


@needs_clang
@pytest.mark.parametrize("name", sorted(OPEN_FINDINGS))
def test_open_findings_keep_the_per_frame_invariants(replay, name):
    proc = _replay(replay("-DDG_FUZZ_RECOVERY=0"), FINDINGS / name)
    assert proc.returncode == 0, proc.stderr[-3000:]


@needs_clang
@pytest.mark.parametrize("name", sorted(p.name for p in FINDINGS.iterdir()) if FINDINGS.exists() else [])
def test_findings_replay_clean(replay, name, request):
    if name in OPEN_FINDINGS:
        request.applymarker(pytest.mark.xfail(strict=True, reason=f"open finding: {OPEN_FINDINGS[name]}"))
    proc = _replay(replay(), FINDINGS / name)
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_coverage_report_parsing():
    report = """\
Filename                      Regions    Missed Regions     Cover   Functions  Missed Functions  Executed       Lines      Missed Lines     Cover    Branches   Missed Branches     Cover
--------------------------------------------------------------------------------------------------------------------------------------------------------------------------------------
/x/firmware/src/dg_comm.c         120                 5    95.83%          10                 0   100.00%         189                 3    98.41%          70                 6    91.43%
/x/firmware/src/dg_crank.c        700               150    78.57%          40                 2    95.00%         571               117    79.51%         400                90    77.50%
--------------------------------------------------------------------------------------------------------------------------------------------------------------------------------------
TOTAL                             820               155    81.10%          50                 2    96.00%         760               120    84.21%         470                96    79.57%
"""
    assert run.parse_report(report) == [("dg_comm.c", 189, 3), ("dg_crank.c", 571, 117)]


def test_findings_are_found_by_prefix(tmp_path, monkeypatch):
    monkeypatch.setattr(run, "OUT", tmp_path)
    for name in ("crash-1", "timeout-2", "corpus", "fuzz.log", "leak-3"):
        (tmp_path / name).write_text("x")
    assert [p.name for p in run.findings()] == ["crash-1", "leak-3", "timeout-2"]


@pytest.mark.skipif(shutil.which("make") is None, reason="make not installed")
def test_make_knows_fuzz_and_its_variables():
    out = subprocess.run(["make", "-n", "-C", str(ROOT), "fuzz", "FUZZ_SECONDS=7", "FUZZ_RECOVERY=0", "STAMP="],
                         capture_output=True, text=True).stdout
    assert "firmware/fuzz/run.py --seconds 7 --recovery 0" in out
