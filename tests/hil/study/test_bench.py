"""The benchmarks of hil.study.bench print their figures (the soak run on the lockstep bus, the
direct loop the campaign uses)."""


def test_the_soak_benchmark_prints_its_figures(tmp_path, capsys):
    """`python -m hil.study.bench soak` (here one simulated second; its figures are printed, not asserted)."""
    from hil.study.bench import _main

    assert _main(["soak", "--seconds", "1", "--log", "blf", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "soak: 1 s simulated on the lockstep bus" in out and "peak RSS" in out and "MB goal" in out
    assert "verdict: governed" in out and (tmp_path / "soak.blf").stat().st_size > 10_000


def test_the_direct_loop_benchmark_prints_its_figures():
    """bench_direct, the campaign's figure (here half a second simulated; printed, not asserted)."""
    from plant.params import load_engine_params

    from hil.study.bench import bench_direct
    from hil.study.report import DIRECT_GOAL_X, bench_direct_lines

    benches = bench_direct(load_engine_params(), controllers=("PID",), scenarios=("load_step",), simulated_s=0.5,
                           repeats=1)
    assert [(b.controller, b.scenario, b.simulated_s) for b in benches] == [("PID", "load_step", 0.5)]
    assert benches[0].firings > 0 and benches[0].cpu_s > 0
    lines = bench_direct_lines(benches)
    assert len(lines) == 2 and f"{DIRECT_GOAL_X:.0f} x real time a core" in lines[0] and "PID" in lines[1]
