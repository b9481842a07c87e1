"""tests/support/tools.py: the groups a skip is put in, the session's last line, the install step of
``make test``; and a session on a machine without the cross compiler and clang skips those groups
(no error) and ends naming them with the command that installs what they need."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import tools
from tests.support.tools import classify, install_command, summary_line

ROOT = Path(__file__).resolve().parents[1]
SOCKETCAN = ("SocketCAN vcan0 not available: cannot open CAN interface 'socketcan' channel 'vcan0': "
             "[Errno 97] Address family not supported by protocol")


@pytest.mark.parametrize("path, reason, group", [
    ("tests/hil/budget/test_budget.py", "powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)", "budget"),
    ("tests/hil/budget/test_memory.py", "powerpc-linux-gnu-gcc not installed", "budget"),
    ("tests/codegen/test_a2l.py", "powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu)", "PowerPC A2L"),
    ("tests/firmware/test_fuzz.py", "clang not installed (apt-get install clang; .ci/run does)", "fuzz"),
    ("tests/firmware/test_dolmpc_care.py", "powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu)", "PowerPC"),
    ("tests/firmware/test_gov.py", "libasan not found (gcc -print-file-name=libasan.so)", "sanitizers"),
    ("tests/hil/sil/test_sil.py", SOCKETCAN, "SocketCAN"),
    ("tests/firmware/test_fuzz.py", "got empty parameter set ['name'], function test_open_findings at x.py:138", None),
    ("tests/hil/sil/test_sil.py", "SocketCAN is available here", None),
    ("tests/x/test_y.py", "needs a GPU", "other: needs a GPU"),
])
def test_a_skip_is_put_in_its_group(path, reason, group):
    assert classify(path, reason) == group


def test_the_last_line_names_the_groups_and_the_command(monkeypatch):
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    skips = [("tests/hil/budget/test_isr.py", "powerpc-linux-gnu-gcc not installed")] * 3 + \
            [("tests/firmware/test_fuzz.py", "clang not installed")] + [("tests/hil/sil/test_sil.py", SOCKETCAN)] * 2 + \
            [("tests/hil/sil/test_sil.py", "SocketCAN is available here")]
    line = summary_line(skips)
    assert line == ("skipped: budget (3), fuzz (1), SocketCAN (2); 1 more with nothing to do here; to run them: "
                    "sudo apt-get install -y clang gcc-powerpc-linux-gnu libclang-rt-dev llvm; "
                    "sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0")
    assert summary_line([]) == "skipped: nothing"
    assert summary_line([("tests/hil/sil/test_sil.py", "SocketCAN is available here")]) == \
        "skipped: nothing (1 with nothing to do here)"
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    assert install_command(["PowerPC A2L"]) == "apt-get install -y gcc-powerpc-linux-gnu"


class FakeRun:
    """subprocess.run's stand-in: records the commands; sudo -n succeeds when ``sudo_ok``."""

    def __init__(self, sudo_ok=False):
        self.calls, self.sudo_ok = [], sudo_ok

    def __call__(self, cmd, **kw):
        self.calls.append(cmd)
        return subprocess.CompletedProcess(cmd, 0 if (cmd[0] != "sudo" or self.sudo_ok) else 1)


@pytest.mark.parametrize("uid, sudo_ok, prefix", [(0, False, []), (1000, True, ["sudo", "-n"]), (1000, False, None)])
def test_install_installs_what_is_missing_where_it_can(monkeypatch, capsys, uid, sudo_ok, prefix):
    monkeypatch.setattr(os, "geteuid", lambda: uid)
    monkeypatch.setattr(tools, "missing_packages", lambda: ["clang", "gcc-powerpc-linux-gnu"])
    run = FakeRun(sudo_ok)
    assert tools.install(run) == 0
    out = capsys.readouterr().out
    apt = [c for c in run.calls if "apt-get" in c]
    if prefix is None:
        assert apt == [] and "cannot install clang gcc-powerpc-linux-gnu (not root and no passwordless sudo)" in out
        assert out.count("\n") == 1
    else:
        assert apt == [[*prefix, "apt-get", "update", "-qq"], [*prefix, "apt-get", "install", "-y", "-qq", "clang",
                                                                "gcc-powerpc-linux-gnu"]]


def test_install_does_nothing_when_nothing_is_missing(monkeypatch, capsys):
    monkeypatch.setattr(tools, "missing_packages", lambda: [])
    run = FakeRun()
    assert tools.install(run) == 0 and run.calls == []
    assert "all here" in capsys.readouterr().out


def _path_without(tmp_path: Path, prefixes: tuple[str, ...]) -> str:
    """A PATH of one folder holding every program of this PATH but those whose names start with ``prefixes``."""
    shadow = tmp_path / "bin"
    shadow.mkdir()
    for folder in os.environ.get("PATH", "").split(os.pathsep):
        if not folder or not Path(folder).is_dir():
            continue
        for prog in Path(folder).iterdir():
            if not prog.name.startswith(prefixes) and not (shadow / prog.name).exists() and os.access(prog, os.X_OK):
                (shadow / prog.name).symlink_to(prog)
    return str(shadow)


def test_without_the_cross_compiler_and_clang_the_groups_skip_and_the_last_line_names_them(pipeline, tmp_path):
    env = dict(os.environ, PATH=_path_without(tmp_path, ("powerpc-", "clang", "llvm")))
    env.pop("DG_PPC_CC", None)
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
                        "tests/hil/budget", "tests/codegen/test_a2l.py", "tests/firmware/test_fuzz.py"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    lines = p.stdout.strip().splitlines()
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    assert " error" not in lines[-2] and " failed" not in lines[-2], lines[-2]
    assert lines[-1].startswith("skipped: budget ("), lines[-1]
    assert "PowerPC A2L (" in lines[-1] and "fuzz (" in lines[-1]
    assert "apt-get install -y clang gcc-powerpc-linux-gnu libclang-rt-dev llvm" in lines[-1]
