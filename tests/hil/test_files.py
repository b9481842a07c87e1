"""Output files and folders written whole or not at all (hil/files.py): files and folders with the
umask's permissions, an output folder replaced as a whole, an interrupt (also of a whole `dieselgov sil`)
leaving the old results intact."""

import os
import stat

import pytest

import hil.files
from hil.cli.app import main
from hil.files import output_folder, write_text

SIL = ["sil", "--scenarios", "steady", "--controllers", "DOLMMPC", "--log", "none"]


@pytest.fixture
def umask():
    """Run under a given umask, restored after."""
    old = os.umask(0o022)
    yield lambda m: os.umask(m)
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def beside(folder):
    """Entries next to ``folder`` other than it (temporary folders left behind)."""
    return sorted(p.name for p in folder.parent.iterdir() if p != folder)


# ---------------------------------------------------------------------------- files --
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_files_and_folders_get_the_umask_permissions(tmp_path, umask, mask):
    umask(mask)
    p = write_text(tmp_path / "a" / "x.txt", "x")
    assert mode(p) == 0o666 & ~mask
    with output_folder(tmp_path / "out") as tmp:
        write_text(tmp / "m.md", "m")
        (tmp / "plain.txt").write_text("p")
    assert mode(tmp_path / "out") == 0o777 & ~mask
    assert mode(tmp_path / "out" / "m.md") == mode(tmp_path / "out" / "plain.txt") == 0o666 & ~mask


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_an_output_folder_is_replaced_as_a_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(hil.files, "_RENAMEAT2", None)
    out = tmp_path / "sil"
    out.mkdir()
    for name in ("metrics.md", "PID_start_trace.csv", "fig3_demo.png"):
        (out / name).write_text(f"old {name}")
    (out / "notes").mkdir()
    (out / "notes" / "n.txt").write_text("mine")
    with output_folder(out, owns=("metrics.*", "PID_*", "DOLMMPC_*")) as tmp:
        assert tmp.parent == out.parent and tmp != out
        write_text(tmp / "metrics.md", "new")
        write_text(tmp / "DOLMMPC_steady_trace.csv", "new trace")
    # the run's old results are gone (no PID trace of an earlier run beside the new metrics); what it
    # does not own (another command's figure, a user's notes) is kept
    assert tree(out) == {"metrics.md": b"new", "DOLMMPC_steady_trace.csv": b"new trace",
                         "fig3_demo.png": b"old fig3_demo.png", "notes/n.txt": b"mine"}
    assert beside(out) == []


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_an_interrupted_run_leaves_the_old_folder_intact(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(hil.files, "_RENAMEAT2", None)
    out = tmp_path / "sil"
    out.mkdir()
    (out / "metrics.md").write_text("old")
    (out / "DOLMMPC_steady_trace.csv").write_text("old trace")
    before = tree(out)
    with pytest.raises(KeyboardInterrupt):
        with output_folder(out) as tmp:
            write_text(tmp / "DOLMMPC_steady_trace.csv", "new")
            raise KeyboardInterrupt
    assert tree(out) == before and beside(out) == []


def test_an_interrupted_sil_command_leaves_the_old_results_intact(tmp_path, monkeypatch):
    """The reported case: interrupted while writing metrics.md, after the new traces were written.

    What was written before the interrupt is read from the new folder at that moment: a list of the
    writes that went through a patched ``hil.files.write_atomic`` depended on whether the module
    writing the MDF4 trace had bound it before the patch (imported by an earlier test) or after
    (this test alone), so the test passed in the suite and failed on its own."""
    out = tmp_path / "sil"
    out.mkdir()
    (out / "metrics.md").write_text("old metrics")
    (out / "DOLMMPC_first_loading_trace.csv").write_text("old trace")
    before = tree(out)
    real = hil.files.write_atomic
    seen = {}

    def interrupted(path, write):
        if path.name == "metrics.md":
            seen["folder"] = path.parent
            seen["names"] = sorted(p.name for p in path.parent.iterdir())
            raise KeyboardInterrupt
        return real(path, write)

    monkeypatch.setattr(hil.files, "write_atomic", interrupted)
    assert main(SIL + ["--out", str(out)]) == 130
    # the new traces were written, into the new folder beside --out ...
    assert seen["folder"].parent == out.parent and seen["folder"] != out
    assert seen["names"] == ["DOLMMPC_steady_trace.csv", "DOLMMPC_steady_trace.mf4"]
    assert tree(out) == before and beside(out) == []  # ... and the old results are as they were
