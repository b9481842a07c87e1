"""The one transport table (hil/loop/transport.py): which laws each transport runs comes from the
registry alone, and every path (the request, the campaign file, the CLI's type test) gives the same
refusal for a law the transport cannot run (DOLMPC over SIL: the ECU's CAN mapping selects only the
registry's ``on_ecu`` laws; PID-GS and PID-W are among them since issue 24)."""

from __future__ import annotations

import dataclasses

import pytest

from controllers import registry
from hil.loop import transport as tr


def test_the_laws_of_each_transport_come_from_the_registry():
    assert tr.governors("float") == registry.ALL_NAMES
    assert tr.governors("direct") == registry.FIRMWARE_NAMES
    assert tr.governors("sil") == registry.ECU_GOVERNORS
    with pytest.raises(tr.TransportError, match="transport 'can'; allowed: float, direct, sil"):
        tr.governors("can")


def test_a_new_registry_entry_reaches_every_transport_with_no_edit(monkeypatch):
    new = dataclasses.replace(registry.spec("PID"), name="PID-X", code=9)
    monkeypatch.setattr(registry, "CONTROLLERS", registry.CONTROLLERS + (new,))
    monkeypatch.setattr(registry, "ECU_GOVERNORS", registry.ECU_GOVERNORS + ("PID-X",))
    assert "PID-X" in tr.governors("float") and "PID-X" in tr.governors("direct") and "PID-X" in tr.governors("sil")
    tr.check_governor("sil", "PID-X")


@pytest.mark.parametrize("transport, governor, message", [
    ("sil", "DOLMPC", "DOLMPC cannot run over the SIL bus"),
    ("sil", "PID-T", "PID-T cannot run over the SIL bus"),
    ("direct", "DONMPC", "the firmware has no DONMPC"),
    ("float", "MPC", "unknown controller 'MPC'"),
])
def test_a_law_a_transport_cannot_run_is_refused_by_the_request(transport, governor, message):
    with pytest.raises(tr.TransportError, match=message):
        tr.LoopRequest(transport, governor, scenario=None, seed=0, design=object())


def test_a_firmware_law_off_the_ecu_over_sil_is_refused_by_the_campaign_file_as_by_the_request():
    """Before the one table the campaign file let a law over SIL through that the ECU cannot select
    (hil/campaign/spec.py) where the CLI's type test refused it; PID-GS and PID-W are selectable now."""
    from hil.campaign.spec import CampaignError, spec_from_dict

    raw = {"campaign": {"runs": 1, "governors": ["DOLMMPC", "DOLMPC"], "transport": "sil"}}
    with pytest.raises(CampaignError, match="DOLMPC cannot run over the SIL bus: .*over sil: DOLMMPC, PID, PID-GS, "
                                            "PID-W"):
        spec_from_dict(raw)
    raw["campaign"]["governors"] = ["DOLMMPC", "PID-GS", "PID-W"]
    assert spec_from_dict(raw).governors == ("DOLMMPC", "PID-GS", "PID-W")
    for law in ("PID-GS", "PID-W"):
        tr.check_governor("sil", law)


def test_a_firmware_law_off_the_ecu_over_sil_is_refused_by_the_cli_typetest(capsys):
    from hil.cli.app import main

    assert main(["typetest", "--governor", "DOLMPC", "--transport", "sil", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "DOLMPC cannot run over the SIL bus" in err and "Traceback" not in err


def test_the_bus_arguments_are_refused_off_the_bus():
    with pytest.raises(tr.TransportError, match="the SIL bus's"):
        tr.LoopRequest("direct", "PID", scenario=None, seed=0, log="x.asc")
    with pytest.raises(tr.TransportError, match="needs a design file"):
        tr.LoopRequest("float", "PID", scenario=None, seed=0)
