"""hil.study.fingerprint: the tolerance has teeth (a real change is caught, last bits are not), the
exact part is exact, and the command line fails with one line on a file it cannot use."""

import json

import numpy as np
import pytest

from hil.study.fingerprint import (RTOL, Record, _main, case_record, compare, dumps, load_reference, reference,
                                   summarise)


def _record(**change):
    n = 40
    cols = {"t_s": np.arange(n) * 0.03, "speed_rpm": 1500.0 + np.sin(np.arange(n)), "u_mg": np.round(np.linspace(50, 60, n), 3),
            "z1": np.full(n, np.nan), "due": np.ones(n, bool)}
    for name, f in change.items():
        cols[name] = f(cols[name].copy())
    return Record(cols, "counters", exact=("u_mg",))


def _at(k, f):
    def g(a):
        a[k] = f(a[k])
        return a
    return g


REF = summarise(_record())


def test_the_same_record_is_the_same():
    assert compare(summarise(_record()), REF) == []


def test_last_bits_are_within_the_tolerance_and_a_real_change_is_not():
    assert compare(summarise(_record(speed_rpm=lambda a: a * (1 + 4e-13))), REF) == []
    # one row (a sampled one: the last) moved by 1e-6 of the column's magnitude
    diffs = compare(summarise(_record(speed_rpm=_at(-1, lambda v: v + 1501 * 1e-6))), REF)
    assert len(diffs) == 1 and diffs[0].startswith("speed_rpm: ") and "over the tolerance" in diffs[0]
    # at the tolerance's edge: 10 RTOL is caught, RTOL / 10 is not
    assert compare(summarise(_record(t_s=lambda a: a + 10 * RTOL * 1.17)), REF)
    assert compare(summarise(_record(t_s=lambda a: a + 0.1 * RTOL * 1.17)), REF) == []


def test_the_exact_part_is_exact():
    assert compare(summarise(_record(u_mg=_at(7, lambda v: np.nextafter(v, np.inf)))), REF) == ["u_mg: differs (pinned exactly)"]
    assert compare(summarise(_record(due=_at(3, lambda v: False))), REF) == ["due: differs (pinned exactly)"]
    assert compare(summarise(_record(speed_rpm=_at(5, lambda v: np.nan))), REF)[0] == "which values are NaN differs"
    assert compare(summarise(_record(**{name: (lambda a: a[:-1]) for name in ("t_s", "speed_rpm", "u_mg", "z1", "due")})),
                   REF) == ["rows 39, the reference 40"]
    other = summarise(Record(_record().columns, "other counters", exact=("u_mg",)))
    assert compare(other, REF) == ["counters and verdict other counters, the reference counters"]


def test_a_run_with_another_seed_differs_from_the_reference(pipeline):
    ref = summarise(case_record("direct", "PID", "load_step", {}, 0, short=True))
    assert compare(summarise(case_record("direct", "PID", "load_step", {}, 0, short=True)), ref) == []
    diffs = compare(summarise(case_record("direct", "PID", "load_step", {}, 1, short=True)), ref)
    assert any("pinned exactly" in d for d in diffs) and any("over the tolerance" in d for d in diffs), diffs


def test_a_reference_reads_back_as_written(monkeypatch):
    from hil.study import fingerprint

    monkeypatch.setattr(fingerprint, "records", lambda **kw: iter([("a:b", _record()), ("c", _record(u_mg=lambda a: a + 1))]))
    ref = reference(short=True)
    assert json.loads(dumps(ref)) == json.loads(json.dumps(ref))
    assert ref["_short_s"] == fingerprint.SHORT_S and ref["_made_with"]["numpy"] == np.__version__


@pytest.mark.parametrize("content, says", [
    (None, "no such reference file"),
    ("{not json", "not a readable JSON reference"),
    ('{"a": 1}', "not a fingerprint reference"),
    ('{"_short_s": 9.0, "cases": {}}', "cut to 9.0 s"),
])
def test_check_on_a_file_it_cannot_use_is_one_line_and_exit_2(tmp_path, capsys, content, says):
    path = tmp_path / "ref.json"
    if content is not None:
        path.write_text(content)
    assert _main(["--check", str(path)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err.count("\n") == 1 and out.err.startswith("error: ") and says in out.err
    assert "--write" in out.err
    with pytest.raises(ValueError, match=says):
        load_reference(path)


def test_a_missing_design_file_is_one_line_and_exit_2(tmp_path, capsys):
    assert _main(["--design", str(tmp_path / "none.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such design file" in err and "dieselgov identify" in err


def test_bitwise_goes_with_check(capsys):
    with pytest.raises(SystemExit) as exc:
        _main(["--bitwise"])
    assert exc.value.code == 2 and "--bitwise goes with --check" in capsys.readouterr().err


def test_an_unbuilt_tree_is_one_line_naming_make_build(tmp_path, capsys, monkeypatch):
    from hil.host import build

    # the design and generated folder as a fresh clone has them: none (the stage checks, never regenerates)
    monkeypatch.setattr(build, "GENERATED", tmp_path / "generated")
    monkeypatch.setattr(build, "DESIGN", tmp_path / "design.json")
    monkeypatch.delitem(__import__("sys").modules, build.module_name("release"), raising=False)
    assert _main(["--short", "--write", str(tmp_path / "ref.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "is missing" in err and "make build" in err, err
    assert not (tmp_path / "ref.json").exists()
