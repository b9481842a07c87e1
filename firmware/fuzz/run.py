"""`make fuzz`: build the fuzz target, run libFuzzer for a while, measure line coverage, report.

The target fuzzes the CAN frame handlers and the crank/cam decoder, and the XCP slave: the ECU's
own, as XcpCmd frames through dg_comm_rx mixed with the engine's traffic (teeth, cam, sensors, the
telegraph), and a second one over the harness's guarded memory whose commits are checked against a
model of the rule (dg_fuzz_xcp*.c).

Run from the repository root (``python firmware/fuzz/run.py --seconds 600``). Steps:

1. the generated sources (checked by ``hil.host.build.generated_folder``; `make fuzz` generates them first);
2. ``build/fuzz/dg_fuzz``: the harness (``dg_fuzz.c`` and ``dg_fuzz_*.c``) and the firmware with clang,
   ``-fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all``; ``build/fuzz/dg_fuzz_cov``:
   the same with ``dg_replay.c`` as main, ``-fprofile-instr-generate -fcoverage-mapping``;
3. the seed corpus (``firmware/fuzz/corpus``) copied into the work corpus ``build/fuzz/corpus``
   (which keeps what earlier runs found), libFuzzer run on it for ``--seconds``
   (``-max_total_time``), findings written to ``build/fuzz/`` (crash-*, timeout-*, oom-*, leak-*);
4. the final corpus replayed by the coverage build, ``llvm-profdata merge``, ``llvm-cov report``
   of the firmware's files (``firmware/src``: sources and internal headers);
5. the summary: executions (libFuzzer's count), frames fed (the harness's count), coverage per
   file, and "no finding" or the files of the findings. Exit status 1 on a finding.

``--recovery 0`` builds the target without the assertion that governing resumes after the
fuzzed input (the per-frame invariants still hold): to fuzz past an open recovery finding.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FUZZ_SRC = ROOT / "firmware" / "fuzz"
OUT = ROOT / "build" / "fuzz"
# whose line coverage is reported: the firmware's sources and its internal headers (the governor's laws)
FILES = tuple(sorted(p.name for p in (ROOT / "firmware" / "src").glob("dg_*.[ch]")))
FINDING_PREFIXES = ("crash-", "timeout-", "oom-", "leak-", "slow-unit-")
# DG_XCP_LINK_OFFSET: XCP addresses are offsets from the ELF header (as in the host module), the same in
# every process whatever the address-space randomisation: an input means the same XCP traffic every time
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-pedantic", "-g",
         "-fno-omit-frame-pointer", "-DDG_XCP_LINK_OFFSET"]
SANITIZE = ["-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all"]
COVERAGE = ["-O0", "-fprofile-instr-generate", "-fcoverage-mapping", "-DDG_FUZZ_COVERAGE=1"]


class FuzzError(RuntimeError):
    """A step of the fuzz run could not be done (a tool is missing, a build failed)."""


def tool(name: str) -> str:
    """The path of clang / llvm-profdata / llvm-cov (or its -14 .. -19 variant)."""
    for cand in [name] + [f"{name}-{v}" for v in range(19, 13, -1)]:
        path = shutil.which(cand)
        if path:
            return path
    raise FuzzError(f"{name} not found: apt-get install clang llvm libclang-rt-dev")


def sources() -> list[Path]:
    from hil.host.build import GENERATED

    from codegen.artifacts import C_SOURCES

    return sorted((ROOT / "firmware" / "src").glob("*.c")) + [GENERATED / name for name in C_SOURCES]


def harness() -> list[Path]:
    """The harness's parts: dg_fuzz.c (entry points, invariants) and dg_fuzz_*.c (what each fuzzes)."""
    return sorted(FUZZ_SRC.glob("dg_fuzz*.c"))


def compile_target(out: Path, flags: list[str], extra: list[Path]) -> Path:
    from hil.host.build import GENERATED, BuildError, secret_header

    try:
        secret = secret_header()  # the XCP device secret's header (build/xcp/), as every firmware build gets it
    except BuildError as exc:
        raise FuzzError(str(exc)) from None
    cmd = [tool("clang"), *FLAGS, *flags, f"-I{ROOT / 'firmware' / 'include'}", f"-I{ROOT / 'firmware' / 'src'}",
           f"-I{GENERATED}", f"-I{secret.parent}",
           *map(str, harness()), *map(str, extra), *map(str, sources()), "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FuzzError(f"building {out.name} failed:\n{' '.join(cmd)}\n{proc.stderr}")
    if proc.stderr.strip():
        print(proc.stderr, file=sys.stderr, end="")
    return out


def build(recovery: int) -> tuple[Path, Path]:
    from hil.host.build import generated_folder

    generated_folder()  # build/generated present and current (`make generate`), never regenerated here
    OUT.mkdir(parents=True, exist_ok=True)
    rec = [f"-DDG_FUZZ_RECOVERY={recovery}"]
    fuzz = compile_target(OUT / "dg_fuzz", SANITIZE + rec, [])
    cov = compile_target(OUT / "dg_fuzz_cov", COVERAGE + rec, [FUZZ_SRC / "dg_replay.c"])
    return fuzz, cov


def read_stats(path: Path) -> dict[str, int]:
    stats = {}
    if path.exists():
        for line in path.read_text().splitlines():
            key, _, value = line.partition(" ")
            if value.strip().isdigit():
                stats[key] = int(value)
    return stats


def findings() -> list[Path]:
    return sorted(p for p in OUT.iterdir() if p.is_file() and p.name.startswith(FINDING_PREFIXES))


def run_fuzzer(fuzz: Path, seconds: int) -> dict[str, object]:
    corpus = OUT / "corpus"
    corpus.mkdir(parents=True, exist_ok=True)
    for seed in sorted((FUZZ_SRC / "corpus").iterdir()):
        if seed.is_file():
            shutil.copyfile(seed, corpus / seed.name)
    for old in findings():  # a finding of an earlier run is not this run's
        old.unlink()
    stats_path = OUT / "stats.txt"
    stats_path.unlink(missing_ok=True)
    env = dict(os.environ, DG_FUZZ_STATS=str(stats_path))
    cmd = [str(fuzz), f"-max_total_time={seconds}", "-print_final_stats=1", "-timeout=10", "-rss_limit_mb=2048",
           f"-artifact_prefix={OUT}/", str(corpus)]
    print("fuzz: " + " ".join(cmd), flush=True)
    t0 = time.monotonic()
    log_path = OUT / "fuzz.log"
    with open(log_path, "w") as log:
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=OUT)
    wall = time.monotonic() - t0
    text = log_path.read_text(errors="replace")
    m = re.search(r"stat::number_of_executed_units:\s*(\d+)", text)
    if m is None:  # a crash ends libFuzzer before its final statistics: its last status line
        runs = re.findall(r"^#(\d+)\s", text, re.MULTILINE)
        execs = int(runs[-1]) if runs else 0
    else:
        execs = int(m.group(1))
    return {"returncode": proc.returncode, "execs": execs, "wall_s": wall, "log": log_path, "text": text,
            "stats": read_stats(stats_path), "corpus": corpus}


def coverage(cov: Path, corpus: Path, extra: list[Path]) -> list[tuple[str, int, int]]:
    """(file, lines, missed lines) of FILES from a replay of the corpus (and the findings)."""
    prof_dir = OUT / "profile"
    shutil.rmtree(prof_dir, ignore_errors=True)
    prof_dir.mkdir()
    env = dict(os.environ, LLVM_PROFILE_FILE=str(prof_dir / "replay-%p.profraw"),
               DG_FUZZ_STATS=str(OUT / "replay-stats.txt"))
    proc = subprocess.run([str(cov), str(corpus), *map(str, extra)], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise FuzzError(f"replaying the corpus failed:\n{proc.stderr[-4000:]}")
    profdata = OUT / "coverage.profdata"
    raw = sorted(prof_dir.glob("*.profraw"))
    subprocess.run([tool("llvm-profdata"), "merge", "-sparse", *map(str, raw), "-o", str(profdata)], check=True)
    src = ROOT / "firmware" / "src"
    report = subprocess.run([tool("llvm-cov"), "report", str(cov), f"-instr-profile={profdata}",
                             *[str(src / f) for f in FILES]], capture_output=True, text=True, check=True).stdout
    (OUT / "coverage.txt").write_text(report)
    with open(OUT / "coverage-lines.txt", "w") as show:  # per line, for reading what was missed
        subprocess.run([tool("llvm-cov"), "show", str(cov), f"-instr-profile={profdata}",
                        *[str(src / f) for f in FILES]], stdout=show, check=True)
    return parse_report(report)


def parse_report(report: str) -> list[tuple[str, int, int]]:
    """The Lines and Missed Lines columns of `llvm-cov report` for each file row."""
    lines = report.splitlines()
    head = next((h for h in lines if h.startswith("Filename")), None)
    if head is None:
        raise FuzzError(f"unexpected llvm-cov report:\n{report}")
    cols = re.split(r"\s{2,}", head.strip())
    i_lines, i_missed = cols.index("Lines"), cols.index("Missed Lines")
    rows = []
    for row in lines[lines.index(head) + 1:]:
        parts = row.split()
        if len(parts) < len(cols) or parts[0].startswith(("-", "TOTAL")):
            continue
        rows.append((Path(parts[0]).name, int(parts[i_lines]), int(parts[i_missed])))
    return rows


def describe(finding: Path, fuzz: Path) -> str:
    """The first lines that say what went wrong, from replaying the finding."""
    proc = subprocess.run([str(fuzz), str(finding)], capture_output=True, text=True, cwd=OUT, timeout=60)
    # the target's own message, the sanitizer's, and the stack frames in the harness and the firmware
    keep = [ln for ln in proc.stderr.splitlines()
            if ln.startswith(("dg_fuzz:", "SUMMARY:", "==")) or "runtime error" in ln
            or (re.match(r"\s+#\d+ ", ln) and "/firmware/" in ln)]
    keep = [ln for ln in keep if "Running 1 inputs" not in ln]
    return "\n".join("    " + ln for ln in keep[:24])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=int, default=600, help="libFuzzer's -max_total_time")
    ap.add_argument("--recovery", type=int, choices=(0, 1), default=1,
                    help="1: assert that governing resumes after the fuzzed input (default)")
    args = ap.parse_args(argv)
    try:
        fuzz, cov = build(args.recovery)
        res = run_fuzzer(fuzz, args.seconds)
        found = findings()
        rows = coverage(cov, res["corpus"], found)
    except (FuzzError, subprocess.CalledProcessError) as exc:
        print(f"fuzz: error: {exc}", file=sys.stderr)
        return 2
    st = res["stats"]
    execs, wall = res["execs"], res["wall_s"]
    inputs = st.get("inputs", 0)
    frames = st.get("frames_fuzz", 0) + st.get("frames_clean", 0)
    corpus_n = sum(1 for p in res["corpus"].iterdir() if p.is_file())
    print(f"fuzz: {execs} execs in {wall:.0f} s ({execs / max(wall, 1e-9):.0f}/s), recovery assertion "
          f"{'on' if args.recovery else 'OFF'}; corpus {corpus_n} inputs ({res['corpus'].relative_to(ROOT)})")
    rst = read_stats(OUT / "replay-stats.txt")
    if rst.get("inputs"):
        n = rst["inputs"]
        per = (rst.get("frames_fuzz", 0) + rst.get("frames_clean", 0)) / n
        print(f"fuzz: the final corpus{' and the findings' if found else ''}: {n} inputs, {per:.0f} frames each on "
              f"average ({rst.get('frames_fuzz', 0) / n:.1f} fuzzed, {rst.get('frames_clean', 0) / n:.0f} clean)"
              + ("" if inputs else f"; about {per * execs:.0f} frames over the {execs} execs"))
    if inputs:
        print(f"fuzz: frames tried: {frames} through dg_comm_rx over {inputs} inputs counted by the harness "
              f"({frames / inputs:.0f} per input: {st.get('frames_fuzz', 0) / inputs:.1f} fuzzed, "
              f"{st.get('frames_clean', 0) / inputs:.0f} of the clean stream), "
              f"{st.get('decoder_calls', 0)} direct decoder calls")
        recovered = inputs - st.get("not_recovered", 0)
        if recovered > 0 and "recover_steps_total" in st:
            print(f"fuzz: the clean stream governed again after {st['recover_steps_total'] / recovered:.1f} control "
                  f"steps on average, {st.get('recover_steps_worst', 0)} at worst (of {st.get('clean_steps', '?')}; "
                  f"required from step {st.get('checked_from_step', '?')} on"
                  f"{'' if args.recovery else ' when the recovery assertion is on'})")
        if st.get("not_recovered"):
            print(f"fuzz: {st['not_recovered']} inputs after which governing did not resume (not asserted)")
        if st.get("xcp_frames"):
            print(f"fuzz: XCP: {st['xcp_frames']} command packets ({st.get('xcp_ecu_frames', 0)} of them XcpCmd frames "
                  f"through dg_comm_rx to the ECU's slave, among the engine's; the rest to the harness's), "
                  f"{st.get('xcp_positive', 0)} answered positively, {st.get('xcp_refused', 0)} refused; the harness's "
                  f"slave: {st.get('xcp_commits', 0)} commits that wrote memory, {st.get('xcp_dtos', 0)} DAQ packets")
    print("fuzz: line coverage (replay of the final corpus, llvm-cov; build/fuzz/coverage.txt):")
    for name, n, missed in rows:
        print(f"  {name:<16} {100.0 * (n - missed) / max(n, 1):5.1f} %  ({n - missed} of {n} lines)")
    if not found and res["returncode"] == 0:
        print("fuzz: no finding")
        return 0
    if not found:
        print(f"fuzz: libFuzzer exited with {res['returncode']} and no finding file; see {res['log']}")
        return 1
    for f in found:
        print(f"fuzz: FINDING {f.relative_to(ROOT)} ({f.stat().st_size} bytes); "
              f"reproduce: build/fuzz/dg_fuzz {f.relative_to(ROOT)}")
        print(describe(f, fuzz))
    return 1


if __name__ == "__main__":
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
