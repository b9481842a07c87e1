"""The fuzz corpus generator (firmware/fuzz/make_corpus.py): its hand-written seeds are the ones
committed, and its bench seeds come from a real SIL run's frames (the IDs from the DBC)."""

import importlib.util
from pathlib import Path

CORPUS = Path(__file__).resolve().parents[2] / "firmware" / "fuzz"


def _module():
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS / "make_corpus.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_hand_seeds_are_the_committed_ones():
    mc = _module()
    for name, data in mc.hand_seeds().items():
        assert (CORPUS / "corpus" / name).read_bytes() == data, name


def test_a_bench_seed_is_made_from_the_sil_runs_frames():
    mc = _module()
    seed = mc.bench_seed("PID", "steady", 0.1, max_frames=50, start=0)
    assert len(seed) > 50 * 9  # every frame an opcode, an ID and its bytes
    assert mc.ECU_TX == {mc.frame_id(n) for n in ("InjectorCommand", "EcuStatus", "EcuMode", "XcpRes")}
