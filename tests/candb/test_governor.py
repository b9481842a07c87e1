"""candb/governor.py and ``python -m candb``: SpeedReference.Governor follows the registry's on_ecu laws."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import cantools
import pytest

from candb import (DBC_PATH, GovernorChoiceError, check_governor_signal, governor_choices, governor_dbc_text,
                   law_macro, load_database)
from candb.__main__ import main
from controllers.registry import CONTROLLERS


def _with_law(name: str, code: int, on_ecu: bool = True):
    """The registry with one more firmware law (what an engineer adding a law writes)."""
    return (*CONTROLLERS, dataclasses.replace(CONTROLLERS[0], name=name, on_ecu=on_ecu, code=code))


def test_the_shipped_dbc_is_the_registrys():
    """The file an outside tool reads names exactly the ECU's laws by their codes (`make generate` keeps it so)."""
    text = DBC_PATH.read_text(encoding="utf-8")
    assert governor_dbc_text(text) == text, "candb/engine.dbc is stale: run `make generate` (python -m candb --write)"
    choices = {c.code: c.name for c in CONTROLLERS if c.on_ecu}
    assert governor_choices() == dict(sorted(choices.items())) == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W"}
    check_governor_signal()
    # what cantools (any outside reader) sees in the shipped file
    sig = cantools.database.load_file(DBC_PATH).get_message_by_name("SpeedReference").get_signal_by_name("Governor")
    assert {k: str(v) for k, v in sig.choices.items()} == choices and (sig.minimum, sig.maximum) == (0, 4)
    assert "0 DOLMMPC, 1 PID, 3 PID-GS, 4 PID-W" in sig.comment
    # 4 bits (12 .. 15), between E2E_Counter (8 .. 11) and TargetSpeed (16 .. 31): no overlap in the frame
    assert (sig.start, sig.length) == (12, 4)
    msg = cantools.database.load_file(DBC_PATH).get_message_by_name("SpeedReference")
    bits = [b for s in msg.signals for b in range(s.start, s.start + s.length)]
    assert len(bits) == len(set(bits)) and max(bits) < 8 * msg.length


def test_a_new_law_on_the_ecu_rewrites_only_the_governor_lines(tmp_path):
    text = DBC_PATH.read_text(encoding="utf-8")
    choices = governor_choices(_with_law("LQR", 5))
    assert choices == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W", 5: "LQR"}
    new = governor_dbc_text(text, choices)
    changed = [(a, b) for a, b in zip(text.splitlines(), new.splitlines()) if a != b]
    assert len(text.splitlines()) == len(new.splitlines()) and len(changed) == 3
    assert [b.split(" ")[0:3] for _a, b in changed] == [["", "SG_", "Governor"], ["CM_", "SG_", "256"],
                                                        ["VAL_", "256", "Governor"]]
    path = tmp_path / "engine.dbc"
    path.write_text(new, encoding="utf-8")
    db = load_database(path)  # still a bench DBC
    sig = db.get_message_by_name("SpeedReference").get_signal_by_name("Governor")
    assert {k: str(v) for k, v in sig.choices.items()} == choices and (sig.minimum, sig.maximum) == (0, 5)
    check_governor_signal(db, choices)
    with pytest.raises(GovernorChoiceError, match=r"not the registry's on_ecu laws .*run `make generate`"):
        check_governor_signal(load_database(), choices)  # the shipped file, before the rewrite
    assert governor_dbc_text(new, choices) == new  # idempotent


def test_a_code_the_signal_cannot_carry_is_refused():
    text = DBC_PATH.read_text(encoding="utf-8")
    # the 4-bit signal carries codes 0 .. 15: 15 is written, 16 refused
    assert '15 "LQR"' in governor_dbc_text(text, governor_choices(_with_law("LQR", 15)))
    with pytest.raises(GovernorChoiceError, match=r"Governor has 4 bit\(s\), too few for code 16 of LQR; widen"):
        governor_dbc_text(text, governor_choices(_with_law("LQR", 16)))
    with pytest.raises(GovernorChoiceError, match=r"Governor has 4 bit\(s\), too few for code 16"):
        check_governor_signal(load_database(), governor_choices(_with_law("LQR", 16)))


def test_the_registry_must_give_every_ecu_law_its_own_code():
    with pytest.raises(GovernorChoiceError, match="LQR and PID share code 1"):
        governor_choices(_with_law("LQR", 1))
    with pytest.raises(GovernorChoiceError, match="LQR runs on the ECU .* its code is None"):
        governor_choices(_with_law("LQR", None))
    assert governor_choices(_with_law("LQR", 1, on_ecu=False)) == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W"}  # firmware only
    with pytest.raises(GovernorChoiceError, match="no on_ecu law"):
        governor_choices([c for c in CONTROLLERS if not c.on_ecu])
    assert law_macro("PID-GS") == "DG_GOV_PID_GS" and law_macro("DOLMMPC") == "DG_GOV_DOLMMPC"


def test_a_dbc_without_the_governor_signal_is_refused_by_name():
    text = DBC_PATH.read_text(encoding="utf-8")
    with pytest.raises(GovernorChoiceError, match="no signal Governor in a frame SpeedReference"):
        governor_dbc_text(text.replace(" SG_ Governor ", " SG_ Selector "))
    with pytest.raises(GovernorChoiceError, match="no VAL_ line of SpeedReference.Governor"):
        governor_dbc_text("\n".join(l for l in text.splitlines() if not l.startswith("VAL_ 256 ")))


def test_the_command_checks_and_writes_the_file(tmp_path, capsys):
    stale = tmp_path / "engine.dbc"
    text = DBC_PATH.read_text(encoding="utf-8")
    stale.write_text(text.replace('VAL_ 256 Governor 0 "DOLMMPC" 1 "PID" 3 "PID-GS" 4 "PID-W" ;',
                                  'VAL_ 256 Governor 0 "DOLMMPC" ;'),
                     encoding="utf-8")
    assert main(["--check", "--dbc", str(stale)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "engine.dbc: SpeedReference.Governor is not the registry's" in err
    assert main(["--write", "--dbc", str(stale)]) == 0
    assert stale.read_text(encoding="utf-8") == text and not list(tmp_path.glob("*.tmp"))
    assert main(["--dbc", str(stale)]) == 0
    missing = tmp_path / "nope.dbc"
    assert main(["--write", "--dbc", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot read" in err and "nope.dbc" in err and not missing.exists()


def test_the_command_runs_as_a_module():
    out = subprocess.run([sys.executable, "-m", "candb", "--check"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_make_generate_writes_the_governor_choices_before_it_renders():
    """The fix every stale-DBC message names: `make generate` rewrites the DBC, then generates from it."""
    from pathlib import Path

    makefile = (Path(__file__).resolve().parents[2] / "Makefile").read_text(encoding="utf-8")
    recipe = makefile.split("\n$(GEN_STAMP): ")[1].split("\n\n")[0]
    assert "controllers/registry.py" in makefile.split("\nCODEGEN_INPUTS := ")[1].split("\n")[0]
    assert recipe.index("-m candb --write") < recipe.index("generate --design")


def test_a_law_added_to_the_registry_is_seen_at_the_call(monkeypatch):
    """The registry alone: a law put into ``controllers.registry.CONTROLLERS`` is a Governor choice."""
    from controllers import registry

    monkeypatch.setattr(registry, "CONTROLLERS", _with_law("LQR", 5))
    assert governor_choices() == {0: "DOLMMPC", 1: "PID", 3: "PID-GS", 4: "PID-W", 5: "LQR"}
    with pytest.raises(GovernorChoiceError, match="run `make generate`"):
        check_governor_signal()  # the shipped DBC does not have it yet
