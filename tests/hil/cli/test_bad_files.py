"""A file a command is given that is binary, empty or missing is one line naming it (exit 2), found
before any run, and nothing is written (issue 22: a binary design file was "internal error:
UnicodeDecodeError" for report, bench, tune, typetest and budget; a binary class-limits file for
typetest; a binary tuned-gains file was found only after the identification)."""

from __future__ import annotations

import pytest

from tests.support.cli import one_line, run

BINARY = b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4


@pytest.mark.parametrize("verb", ["report", "bench", "tune", "typetest", "budget"])
def test_a_binary_design_file_is_one_line_naming_it(verb, tmp_path, capsys):
    bad = tmp_path / "design.json"
    bad.write_bytes(BINARY)
    out = ["--out", str(tmp_path / ("t.json" if verb == "tune" else "out"))] if verb != "bench" else []
    rc, _, err = run([verb, "--design", str(bad), *out], capsys)
    one_line(rc, err, f"dieselgov {verb}: error:", str(bad), "not a UTF-8 text file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["design.json"]


@pytest.mark.parametrize("option,what", [("--classes", "class-limits file"), ("--steps", "load-step file")])
def test_a_binary_typetest_file_is_one_line_naming_it(option, what, tmp_path, capsys):
    bad = tmp_path / "x.toml"
    bad.write_bytes(BINARY)
    rc, _, err = run(["typetest", option, str(bad), "--out", str(tmp_path / "out")], capsys)
    one_line(rc, err, str(bad), "not a UTF-8 text file", what)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.toml"]


@pytest.mark.parametrize("content,says", [(BINARY, "not a UTF-8 text file"), (b"", "no gains"),
                                          (b"[pid_tuned\n", "not a TOML tuned-gains file")])
def test_a_bad_gains_file_is_refused_before_the_identification(content, says, tmp_path, capsys, monkeypatch):
    import controllers.identification

    def never(*a, **k):
        raise AssertionError("identified before the gains file was read")

    monkeypatch.setattr(controllers.identification, "identify", never)
    bad = tmp_path / "gains.toml"
    bad.write_bytes(content)
    rc, out, err = run(["identify", "--gains", str(bad), "--out", str(tmp_path / "d.json")], capsys)
    one_line(rc, err, str(bad), says)
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == ["gains.toml"]
