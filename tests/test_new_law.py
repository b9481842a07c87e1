"""A new governor law in three places (controllers/README.md, "Adding a law"): a copy of the tree gets
the test law PID-TWIN — its float law (``controllers/pid_twin.py``), its firmware law
(``firmware/src/dg_law_pid_twin.c`` and ``.h``) and one registry entry — and nothing else; generated and
built there as ``make generate build`` does, every list of laws follows: the transports, the study, the
budget, the CLI's choices, the campaign, the firmware's code and dispatch table. Its arithmetic is the
PID's, so its runs are the PID's bit for bit, over float and over the firmware called directly."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TWIN = ROOT / "tests" / "support" / "law_twin"
ENTRY = '    ControllerSpec("PID-TWIN", law("pid_twin", "PidTwin"), in_firmware=True, on_ecu=False, code=5),\n'


def _tracked_copy(dest: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in files.decode().split("\0"):
        if name and (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    for built in ("build/design", "build/xcp"):  # the identified design and the XCP secret: inputs here
        shutil.copytree(ROOT / built, dest / built)


def _add_the_law(tree: Path) -> list[str]:
    """The three places; returns the tree's files that differ from the original's."""
    shutil.copy2(TWIN / "pid_twin.py", tree / "controllers" / "pid_twin.py")
    for name in ("dg_law_pid_twin.c", "dg_law_pid_twin.h"):
        shutil.copy2(TWIN / name, tree / "firmware" / "src" / name)
    registry = tree / "controllers" / "registry.py"
    text = registry.read_text()
    anchor = next(line for line in text.splitlines(keepends=True) if line.lstrip().startswith('ControllerSpec("PID-GS"'))
    registry.write_text(text.replace(anchor, anchor + ENTRY, 1))
    return ["controllers/pid_twin.py", "controllers/registry.py", "firmware/src/dg_law_pid_twin.c",
            "firmware/src/dg_law_pid_twin.h"]


def _run(tree: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    p = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, f"{' '.join(args)}: {p.stdout[-2000:]}\n{p.stderr[-3000:]}"
    return p


@pytest.fixture(scope="module")
def twin_tree(tmp_path_factory, pipeline):
    tree = tmp_path_factory.mktemp("twin") / "tree"
    _tracked_copy(tree)
    changed = _add_the_law(tree)
    # make generate, make build (the Makefile's recipes)
    _run(tree, "-m", "candb", "--write")
    _run(tree, "-m", "hil.cli", "generate", "--design", "build/design/design.json", "--out", "build/generated")
    _run(tree, "-m", "hil.host.build", "--generated", "build/generated")
    return tree, changed


@pytest.fixture(scope="module")
def twin_report(twin_tree):
    """What followed from the entry in the copy (tests/support/law_twin/check.py), run once."""
    tree, _ = twin_tree
    return json.loads(_run(tree, str(TWIN / "check.py")).stdout)


def test_the_law_is_three_places_and_nothing_else_is_edited(twin_tree):
    tree, changed = twin_tree
    diff = subprocess.run(["git", "diff", "--no-index", "--name-only", str(ROOT / "controllers"), str(tree / "controllers")],
                          capture_output=True, text=True).stdout
    assert {Path(p).name for p in diff.split()} == {"registry.py", "pid_twin.py"}  # the entry, the float law
    fw = subprocess.run(["git", "diff", "--no-index", "--name-only", str(ROOT / "firmware"), str(tree / "firmware")],
                        capture_output=True, text=True).stdout
    assert {Path(p).name for p in fw.split()} == {"dg_law_pid_twin.c", "dg_law_pid_twin.h"}  # the firmware law
    assert (tree / "candb" / "engine.dbc").read_text() == (ROOT / "candb" / "engine.dbc").read_text()  # not on the ECU
    registry_diff = subprocess.run(["git", "diff", "--no-index", "-U0", str(ROOT / "controllers" / "registry.py"),
                                    str(tree / "controllers" / "registry.py")], capture_output=True, text=True).stdout
    added = [ln for ln in registry_diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    assert added == ["+" + ENTRY.rstrip("\n")]
    assert len(changed) == 4


def test_every_list_of_laws_and_the_firmware_follow_the_entry(twin_report):
    out = twin_report
    assert "PID-TWIN" in out["registry"]
    assert "PID-TWIN" in out["transports"]["float"] and "PID-TWIN" in out["transports"]["direct"]
    assert "PID-TWIN" not in out["transports"]["sil"]  # on_ecu=False: not a Governor choice
    assert "cannot run over the SIL bus" in out["sil_refusal"] and "PID-TWIN runs over float or direct" in out["sil_refusal"]
    assert "PID-TWIN" in out["study"] and "PID-TWIN" in out["budget"]
    assert out["cli_typetest"] == "PID-TWIN"
    assert out["campaign_governors"] == ["PID-TWIN", "PID"]
    assert out["firmware"] == {"code": 5, "n_laws": 6}
    assert out["dbc_choices"] == ["DOLMMPC", "PID", "PID-GS", "PID-W"]


def test_the_twin_runs_as_the_pid_bit_for_bit(twin_report):
    out = twin_report
    for transport in ("float", "direct"):
        same = out["same_as_pid"][transport]
        assert same["columns"] and same["equal"], (transport, same)
        assert same["rows"] > 100 and same["verdict"] == "governed", (transport, same)
