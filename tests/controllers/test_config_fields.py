"""The design keys' one declaration (controllers/config.py FIELDS): the dataclass, the reader's
checks, the writer and the key table follow from it."""

import dataclasses
import pickle
import tomllib

import pytest

from controllers.config import (BY_NAME, DEFAULT_PATH, FIELDS, DesignError, DesignParams, design_from_dict, key_table,
                                load_design_params)


def test_the_file_has_exactly_the_declared_keys_and_the_writer_writes_them_back():
    raw = tomllib.loads(DEFAULT_PATH.read_text(encoding="utf-8"))
    assert {f"{s}.{k}" for s, t in raw.items() for k in t} == set(BY_NAME)
    dp = load_design_params()
    assert dp.to_dict() == {s: {k: (list(v) if isinstance(v, list) else v) for k, v in t.items()} for s, t in raw.items()}
    assert design_from_dict(dp.to_dict(), source=dp.source) == dp
    assert pickle.loads(pickle.dumps(dp)) == dp  # a campaign's workers receive it


def test_the_dataclass_has_one_field_per_declared_key():
    names = [f.name for f in dataclasses.fields(DesignParams)]
    tops = list(dict.fromkeys(f.attr.split(".")[0] for f in FIELDS))
    assert names == tops + ["source"]


@pytest.mark.parametrize("field", FIELDS, ids=lambda f: f.name)
def test_each_key_is_checked_against_its_declared_range(field):
    raw = load_design_params().to_dict()
    bad = field.hi * 2 + 1 if field.kind != "floats" else [field.hi * 2 + 1]
    raw[field.section][field.key] = int(bad) if field.kind == "int" else bad
    with pytest.raises(DesignError, match=field.name.replace(".", r"\.")):
        design_from_dict(raw)
    del raw[field.section][field.key]
    with pytest.raises(DesignError, match=f"missing key.*{field.name}"):
        design_from_dict(raw)


def test_the_key_table_lists_every_key_with_its_range():
    table = key_table()
    for f in FIELDS:
        assert f"| `{f.name}` | {f.kind} | [{f.lo:g}, {f.hi:g}] |" in table


def test_with_keys_sets_by_name_without_touching_the_others():
    dp = load_design_params()
    new = dp.with_keys({"observer_linear.k_h": 20.0, "limits.u_max_mg": 300.0, "pid.tf_s": 0.03})
    assert (new.observer_linear.k_h, new.u_max_mg, new.pid_tf_s) == (20.0, 300.0, 0.03)
    assert new.observer_nonlinear == dp.observer_nonlinear and new.observer_linear.r0 == dp.observer_linear.r0
    with pytest.raises(DesignError, match="'limits.u_max' is not a key"):
        dp.with_keys({"limits.u_max": 1.0})


def test_the_readme_carries_the_key_table():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "controllers" / "README.md").read_text(encoding="utf-8")
    assert key_table() in readme
