"""The groups of tests that need something beside the venv (a cross compiler, clang, the kernel's
virtual CAN), what each needs, and the one line a test session ends with: the groups that skipped
and the command that installs what they need, or that nothing was skipped.

``python -m tests.support.tools install`` (the first step of ``make test``) installs the Debian
packages of every group whose tools are missing, when it can: as root, or with passwordless sudo;
otherwise it says what it could not install and the tests that need it skip. The kernel's
virtual CAN (``vcan0``) is never set up behind the user's back: the line names the commands.

A skip is put in a group by where its test is and by its reason (:data:`GROUPS`, first match), so
a test needs no marker of ours; a skip that needs nothing installed (an empty parameter set, a test
of a missing SocketCAN on a machine that has it) is counted apart, and a skip that matches no group
is named by its own reason.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

VCAN_SETUP = "modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0"


def _which(*names: str) -> bool:
    return all(shutil.which(n) for n in names)


def _clang_fuzzer() -> bool:
    """clang, llvm-profdata and llvm-cov (or a -14 .. -19 variant, as firmware/fuzz/run.py takes
    them) and clang's libFuzzer runtime."""
    def tool(name):
        return next((p for p in (shutil.which(c) for c in [name] + [f"{name}-{v}" for v in range(19, 13, -1)]) if p), None)

    clang = tool("clang")
    if not (clang and tool("llvm-profdata") and tool("llvm-cov")):
        return False
    try:
        res = subprocess.run([clang, "-print-resource-dir"], capture_output=True, text=True, timeout=30).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return False
    return any(Path(res, "lib", "linux").glob("libclang_rt.fuzzer-*.a")) or any(Path(res, "lib").glob("*/libclang_rt.fuzzer.a"))


def _libasan() -> bool:
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        return False
    out = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip()
    return os.path.isabs(out)


def _vcan() -> bool:
    return Path("/sys/class/net/vcan0").exists()


@dataclass(frozen=True)
class Group:
    """Tests that need something: ``name``; a skip is in it when its test file starts with one of
    ``paths`` (any, when empty) and its reason contains one of ``reasons``; ``apt`` the Debian
    packages it needs, ``setup`` a command that is not a package install; ``present`` whether its
    tools are here."""

    name: str
    paths: tuple[str, ...]
    reasons: tuple[str, ...]
    apt: tuple[str, ...] = ()
    setup: str = ""
    present: Callable[[], bool] = lambda: True

    def holds(self, path: str, reason: str) -> bool:
        return (not self.paths or path.startswith(self.paths)) and any(r in reason for r in self.reasons)


PPC = ("gcc-powerpc-linux-gnu",)
FUZZ = ("clang", "llvm", "libclang-rt-dev")
GROUPS: tuple[Group, ...] = (
    Group("budget", ("tests/hil/budget/",), ("powerpc-linux-gnu-gcc", "unicorn", "capstone"), PPC,
          present=lambda: _which("powerpc-linux-gnu-gcc")),
    Group("PowerPC A2L", ("tests/codegen/test_a2l.py",), ("powerpc-linux-gnu-gcc",), PPC,
          present=lambda: _which("powerpc-linux-gnu-gcc")),
    Group("fuzz", ("tests/firmware/test_fuzz.py",), ("clang", "llvm", "libclang_rt", "libFuzzer"), FUZZ,
          present=_clang_fuzzer),
    Group("PowerPC", (), ("powerpc-linux-gnu-gcc",), PPC, present=lambda: _which("powerpc-linux-gnu-gcc")),
    Group("sanitizers", (), ("libasan", "UBSan"), ("libasan8", "libubsan1"), present=_libasan),
    Group("SocketCAN", (), ("SocketCAN vcan0 not available", "vcan0 not available"), setup=VCAN_SETUP,
          present=_vcan),
)
# skips that need nothing installed: the test has nothing to do here
NEED_NOTHING = ("got empty parameter set", "is available here", "no SIMD path to switch off")
# (package, a program it installs): what `install` installs when missing beside the groups'
# packages, the rest of the PowerPC and static-analysis tool set (make check's cppcheck; qemu-user,
# which no test uses today)
INSTALL_ALSO = (("cppcheck", "cppcheck"), ("qemu-user", "qemu-ppc"))


def classify(path: str, reason: str) -> str | None:
    """The group of a skip (None: it needs nothing), or ``other: <reason>``."""
    if any(r in reason for r in NEED_NOTHING):
        return None
    for g in GROUPS:
        if g.holds(path, reason):
            return g.name
    return f"other: {reason}"


def _skip_of(report) -> tuple[str, str]:
    """(test file relative to the repository, reason) of a skipped test or collection report."""
    path = report.nodeid.split("::")[0]
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
    return path, reason.removeprefix("Skipped: ")


def _sudo() -> str:
    return "" if os.geteuid() == 0 else "sudo "


def install_command(groups: Iterable[str]) -> str:
    """The command that installs what ``groups`` need (apt packages, then the setups)."""
    wanted = set(groups)
    chosen = [g for g in GROUPS if g.name in wanted]
    apt = sorted({p for g in chosen for p in g.apt})
    parts = [f"{_sudo()}apt-get install -y {' '.join(apt)}"] if apt else []
    parts += [" && ".join(f"{_sudo()}{c}" for c in g.setup.split(" && ")) for g in chosen if g.setup]
    return "; ".join(parts)


def summary_line(skips: Iterable[tuple[str, str]]) -> str:
    """The session's last line: the groups that skipped (with their count) and the command that
    installs what they need, or that nothing was skipped."""
    counts: dict[str, int] = {}
    nothing = 0
    for path, reason in skips:
        group = classify(path, reason)
        if group is None:
            nothing += 1
        else:
            counts[group] = counts.get(group, 0) + 1
    if not counts:
        return "skipped: nothing" + (f" ({nothing} with nothing to do here)" if nothing else "")
    order = [g.name for g in GROUPS]
    names = sorted(counts, key=lambda n: (order.index(n) if n in order else len(order), n))
    listed = ", ".join(f"{n} ({counts[n]})" for n in names)
    extra = f"; {nothing} more with nothing to do here" if nothing else ""
    cmd = install_command(n for n in names if n in order)
    tail = f"; to run them: {cmd}" if cmd else ""
    if any(n not in order for n in names):
        tail += "; the 'other' skips say what they need"
    return f"skipped: {listed}{extra}{tail}"


def missing_packages() -> list[str]:
    """The Debian packages of the groups whose tools are not here, and :data:`INSTALL_ALSO`'s missing."""
    pkgs = {p for g in GROUPS if g.apt and not g.present() for p in g.apt}
    pkgs |= {p for p, program in INSTALL_ALSO if not _which(program)}
    return sorted(pkgs)


def _passwordless_sudo(run) -> bool:
    try:
        return run(["sudo", "-n", "true"], capture_output=True, stdin=subprocess.DEVNULL).returncode == 0
    except OSError:  # no sudo
        return False


def install(run: Callable[..., subprocess.CompletedProcess] = subprocess.run) -> int:
    """Install the missing packages when this process can (root, or passwordless sudo); say what
    it did in one line. Never fails the caller: a test that lacks a tool skips and the session's
    last line names it."""
    pkgs = missing_packages()
    if not pkgs:
        print("make test: the budget, fuzz, PowerPC and sanitizer tools are all here")
        return 0
    if os.geteuid() == 0:
        sudo = []
    elif _passwordless_sudo(run):
        sudo = ["sudo", "-n"]
    else:
        print(f"make test: cannot install {' '.join(pkgs)} (not root and no passwordless sudo): the tests that need "
              f"them skip; install them with: sudo apt-get install -y {' '.join(pkgs)}")
        return 0
    if not shutil.which("apt-get"):
        print(f"make test: no apt-get here to install {' '.join(pkgs)}: the tests that need them skip")
        return 0
    print(f"make test: installing {' '.join(pkgs)} (apt-get)", flush=True)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    steps = [[*sudo, "apt-get", "update", "-qq"], [*sudo, "apt-get", "install", "-y", "-qq", *pkgs]]
    for cmd in steps:
        proc = run(cmd, env=env, stdin=subprocess.DEVNULL)
        if proc.returncode != 0:
            print(f"make test: `{' '.join(cmd)}` exited {proc.returncode}: the tests that need {' '.join(pkgs)} skip")
            return 0
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["install"]:
        return install()
    if argv == ["missing"]:
        print(" ".join(missing_packages()) or "nothing")
        return 0
    print("usage: python -m tests.support.tools install | missing", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
