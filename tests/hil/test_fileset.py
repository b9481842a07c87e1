"""A set of output files written all or none (hil/fileset.py): a failure while writing or renaming
changes nothing, no folder is left behind, files get the umask's permissions, unchanged ones are not
rewritten."""

import os

import pytest

from tests.support.snapshot import snapshot


def test_a_failure_while_writing_the_output_set_changes_nothing(tmp_path, monkeypatch):
    import hil.fileset as fs

    out = tmp_path / "gen"
    out.mkdir()
    (out / "a.h").write_text("old a\n")
    (out / "same.c").write_text("same\n")
    before = snapshot(tmp_path)
    real = os.replace
    calls = []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(dst))
        real(src, dst)

    monkeypatch.setattr(fs.os, "replace", flaky)
    with pytest.raises(OSError, match="No space"):
        fs.write_all_or_none(out, {"a.h": "new a\n", "b.c": "new b\n", "same.c": "same\n"})
    monkeypatch.setattr(fs.os, "replace", real)
    assert len(calls) == 2 and (out / "a.h").read_text() == "old a\n"  # a.h was renamed, then put back
    assert not (out / "b.c").exists() and sorted(p.name for p in out.iterdir()) == ["a.h", "same.c"]
    assert snapshot(out / "same.c") == {k: v for k, v in before.items() if k.endswith("same.c")}


def test_a_failure_before_the_renames_leaves_no_folder_behind(tmp_path, monkeypatch):
    import hil.fileset as fs

    made = []

    def full(*args, **kwargs):
        if made:
            raise OSError(28, "No space left on device")
        made.append(1)
        return real(*args, **kwargs)

    real = fs.os.open  # the temporary files are made with os.open (the umask's permissions)
    monkeypatch.setattr(fs.os, "open", full)
    (tmp_path / "keep.txt").write_text("keep\n")
    before = snapshot(tmp_path)
    with pytest.raises(OSError):
        fs.write_all_or_none(tmp_path / "new" / "gen", {"a.h": "a\n", "b.c": "b\n"})
    monkeypatch.setattr(fs.os, "open", real)
    after = snapshot(tmp_path)
    # the same entries and files; only tmp_path's own time moved (a folder was made and removed
    # again: the one thing a disk failing mid-write leaves)
    assert after.keys() == before.keys()
    assert {k: v for k, v in after.items() if not v[0]} == {k: v for k, v in before.items() if not v[0]}


def test_generated_files_get_the_umask_permissions(tmp_path):
    from hil.fileset import write_all_or_none

    old = os.umask(0o027)
    try:
        write_all_or_none(tmp_path / "g", {"a.h": "a\n"})
    finally:
        os.umask(old)
    assert (tmp_path / "g" / "a.h").stat().st_mode & 0o777 == 0o640


def test_unchanged_outputs_are_not_rewritten(tmp_path):
    from hil.fileset import write_all_or_none

    assert write_all_or_none(tmp_path / "g", {"a.h": "a\n", "b.c": "b\n"}) == [tmp_path / "g" / "a.h",
                                                                             tmp_path / "g" / "b.c"]
    before = snapshot(tmp_path)
    assert write_all_or_none(tmp_path / "g", {"a.h": "a\n", "b.c": "b\n"}) == []
    assert snapshot(tmp_path) == before
