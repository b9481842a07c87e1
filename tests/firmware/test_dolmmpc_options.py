"""DOLMMPC's scheduled weights in the firmware (mpc_options.scheduled_weights, codegen/options.py,
dg_law_dolmmpc.c): a build generated from a design with the switch on, held to the float DOLMMPC of
that design; a design with every switch off renders the C it always did. The build runs in its own
process (dolmmpc_options_runner.py: one host build per process, in its own folder)."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

from codegen.generate import generate

RUNNER = Path(__file__).with_name("dolmmpc_options_runner.py")
ROOT = Path(__file__).resolve().parents[2]


def with_switches(design, **switches):
    return dataclasses.replace(design, params=design.params.replace(mpc_options=switches))


def run_options(tmp_path, design, scenarios, want="sched"):
    path = tmp_path / "design.json"
    path.write_text(design.to_json())
    gen = tmp_path / "generated"
    from hil.cli.app import main

    assert main(["generate", "--design", str(path), "--out", str(gen)]) == 0
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, str(RUNNER), str(tmp_path / "ecu"), str(gen), str(path), ",".join(scenarios),
                           want], capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _masked(files):
    import re

    return {k: re.sub(r"\b[0-9a-f]{64}\b", "<sha256>", v) for k, v in files.items()}


def test_a_design_without_the_switch_renders_the_c_it_always_did(design):
    """The options' parameters (not the switch) changed: the same C but for the banners' digests."""
    other = with_switches(design, gamma_u_transient=0.2, gamma_u_steady=30.0, blend_error_rpm=3.0)
    a, b = _masked(generate(design)), _masked(generate(other))
    a.pop("dg_context.json"), b.pop("dg_context.json")
    assert a == b
    assert "DG_DOLMMPC_SCHED" not in a["dg_tables.h"]


def test_the_scheduled_firmware_follows_the_float_law(tmp_path, design):
    res = run_options(tmp_path, with_switches(design, scheduled_weights=1), ["steady", "load_step"])
    for name, r in res.items():
        # fed the float run's inputs the firmware's fuel is the float law's within the fixed point
        assert r["replay_steps"] > 500 and r["replay_max"] < 1e-4, (name, r)
        assert r["arith"] == 0
        # closed loop, the firmware called directly beside the float loop: the loops' own difference
        # (today's DOLMMPC measures 0.6-0.9 r/min the same way), not the law's
        assert r["dn"] <= 1 and r["speed_rms"] < 2.0, (name, r)


def test_an_option_the_firmware_has_not_is_refused_by_name(design):
    import pytest

    from codegen.generate import GenerationError

    for key in ("disturbance_ramp", "constrained_moves", "kalman_observer"):  # (a)'s oscillator: test_dolmmpc_osc.py
        with pytest.raises(GenerationError, match=f"mpc_options.{key} = 1 is in the float DOLMMPC only"):
            generate(with_switches(design, **{key: 1}))
