"""The commands that run the firmware: ``dieselgov sil`` (over the bus), ``plant`` (the engine model as
a CAN node), ``ecu`` (the firmware as one) and ``budget`` (on the emulated e200z4), and the choice of
another design's firmware for them (``--generated``: :func:`use_firmware_of`)."""

from __future__ import annotations

import sys

from controllers.config import DesignError
from hil.loop.transport import governors
from plant.params import load_engine_params
from plant.scenarios import ALL_SCENARIO_NAMES, ScenarioError


def per_run_line(out, runs: int, what: str, endings, who: str = "governor") -> str:
    """One line for the files every run writes (``what``: singular), e.g. ``wrote 12 traces:
    build/sil/<governor>_<scenario>_trace.csv, _trace.mf4``."""
    return f"wrote {runs} {what}{'' if runs == 1 else 's'}: {out}/<{who}>_<scenario>" + ", ".join(endings)


def cmd_sil(args) -> int:
    from tqdm import tqdm

    from hil.files import output_folder
    from hil.canbus import LOCKSTEP_INTERFACE
    from hil.sil import SIL_FILES, Effects, Faults, open_bus, run_sil, write_trace_csv, write_trace_mf4
    from hil.study.sil_report import write_report
    from hil.study.report import verdict_status
    from plant.scenarios import scenario

    controllers = [x.strip() for x in args.controllers.split(",") if x.strip()]
    scenarios = [x.strip() for x in args.scenarios.split(",") if x.strip()]
    sil_governors = governors("sil")  # the laws the ECU runs over the bus (hil/loop/transport.py)
    bad = [x for x in controllers if x not in sil_governors] + [x for x in scenarios if x not in ALL_SCENARIO_NAMES]
    if bad or not controllers or not scenarios:
        raise ScenarioError(f"unknown or empty choice {bad or '(none)'}; firmware governors: {', '.join(sil_governors)}; "
                            f"scenarios: {', '.join(ALL_SCENARIO_NAMES)}")
    for name, v in (("--loss", args.loss), ("--corrupt", args.corrupt)):
        if not 0.0 <= v < 1.0:
            raise ScenarioError(f"{name} = {v} must be a probability in [0, 1)")
    # out-of-range effects and faults, and an unknown --expect, are refused here (SilError: exit 2)
    effects = Effects(args.latency_ms * 1e-3, args.jitter_ms * 1e-3, max(1, args.timer_us))
    faults = Faults(frame_loss=args.loss, corrupt=args.corrupt, command_delay_s=args.command_delay_ms * 1e-3,
                    missing_tooth_every=args.missing_tooth_every, extra_tooth_every=args.extra_tooth_every,
                    cam_loss=args.cam_loss, silence=tuple(args.silence) if args.silence else None,
                    expect=args.expect, cam_fails_at_s=args.cam_fails_at,
                    reference_loss=tuple(args.reference_loss) if args.reference_loss else None)
    params = load_engine_params(None)
    if args.channel is not None or args.interface not in ("virtual", LOCKSTEP_INTERFACE):
        open_bus(args.interface, args.channel).shutdown()  # a missing interface fails before any file is made
    if args.generated is not None:  # another design's firmware (DOLMMPC-P's): its host build, loaded first
        from hil.sil import SilError

        if args.design is None or not args.design.exists():
            raise SilError(f"--generated {args.generated} needs --design, the design file it was generated from "
                           "(e.g. build/design/predictive.json)")
        use_firmware_of(args.generated, args.design, SilError)
    results = {}
    # the bus log in the chosen format and as ASAM MDF4 bus logging beside it
    suffixes = () if args.log == "none" else (f".{args.log}", ".mf4")
    with output_folder(args.out, owns=SIL_FILES) as tmp:  # the results replace the old ones as a whole
        for c, s in tqdm([(c, s) for s in scenarios for c in controllers], desc="sil", unit="run", disable=None):
            stem = tmp / f"{c}_{s}"
            res = run_sil(c, scenario(s), args.seed, params=params, interface=args.interface, channel=args.channel,
                          effects=effects, faults=faults, log=[stem.with_suffix(x) for x in suffixes])
            results[(c, s)] = res
            write_trace_csv(stem.with_name(stem.name + "_trace.csv"), res)
            write_trace_mf4(stem.with_name(stem.name + "_trace.mf4"), res)
        md, bench, figures = write_report(results, tmp, controllers)
    for path in figures:
        print(f"wrote {args.out / path.relative_to(tmp)}")
    print(per_run_line(args.out, len(results), "trace", ("_trace.csv", "_trace.mf4")))
    if suffixes:
        print(per_run_line(args.out, len(results), "bus log", suffixes))
    print(md)
    print(bench)
    runs = {k: r.run for k, r in results.items()}
    return verdict_status("sil", runs.values())


def cmd_plant(args) -> int:
    from hil.files import output_folder
    from hil.loop.metrics import compute
    from hil.study.report import verdict_status
    from hil.sil import Faults, open_bus, run_plant, write_trace_csv, write_trace_mf4
    from plant.scenarios import scenario

    faults = Faults(expect=getattr(args, "expect", None))  # an unknown --expect is refused here (exit 2)
    open_bus(args.interface, args.channel).shutdown()  # a missing interface fails before any file is made
    name = f"plant_{args.scenario}"
    with output_folder(args.out, owns=(f"{name}.*", f"{name}_*")) as tmp:  # replaces this run's old results
        res = run_plant(args.governor, scenario(args.scenario), args.seed, interface=args.interface,
                        channel=args.channel, wait_s=args.wait_ms * 1e-3, faults=faults,
                        log=[tmp / f"{name}.blf", tmp / f"{name}.mf4"])
        write_trace_csv(tmp / f"{name}_trace.csv", res)
        write_trace_mf4(tmp / f"{name}_trace.mf4", res)
    m = compute(res.run)
    sim = float(res.run.t_s[-1]) if res.run.t_s.size else 0.0
    print(f"{args.scenario}: {sim:.1f} s simulated, {res.deadline_misses} deadline misses, "
          f"IAE {m.iae_rpm_s:.1f} r/min s, bus load {res.bus_load_pct:.1f} %; log {args.out / (name + '.blf')}, .mf4; "
          f"trace {args.out / (name + '_trace.csv')}, .mf4")
    print(f"verdict: {res.verdict}")
    return verdict_status("plant", [res.run])


def use_firmware_of(generated, design, error, *, elf: bool = False):
    """Make the generated folder ``generated`` of ``design`` this process's firmware: its host module
    built beside it (``<folder>-ecu/``) and loaded (the SIL and the recordings run it), with ``elf``
    its PowerPC ELF too (``<folder>-ppc/``, returned). Raises ``error`` (the command's exception): a
    folder that is not the design's (naming ``dieselgov generate``), or a host module of another folder
    already loaded in this process (one host build per process)."""
    import sys as _sys
    from pathlib import Path

    from codegen.artifacts import GeneratedError
    import hil.budget.elf as he
    import hil.host.build as hb

    folder = generated.resolve()
    try:
        hb.generated_folder(folder, design)  # checked before anything is built or patched
    except GeneratedError as exc:
        raise error(f"--generated {generated}: {exc}") from None
    if hb.module_name("release") in _sys.modules:
        raise error(f"--generated {generated}: this process has loaded another host build of the firmware "
                    "already; run the command in a process of its own")
    # the folder and its design made the process's defaults, so that every stage that builds or reads "the"
    # firmware (the cache profile's ELF, the XCP prices' context, the host module) takes this one
    saved = hb.BUILD, hb.GENERATED, hb.DESIGN, he.ELF
    hb.BUILD = folder.with_name(folder.name + "-ecu")
    hb.GENERATED, hb.DESIGN = folder, Path(design).resolve()
    he.ELF = folder.with_name(folder.name + "-ppc") / "dg_ecu.elf"
    try:
        hb.load("release")
        return he.build_elf() if elf else None
    except (GeneratedError, hb.BuildError) as exc:
        hb.BUILD, hb.GENERATED, hb.DESIGN, he.ELF = saved
        raise error(f"--generated {generated}: {exc}") from None


def other_firmware(generated, design):
    """The ELF and the loaded host module of another design's generated folder (:func:`use_firmware_of`)."""
    from hil.budget import BudgetError

    return use_firmware_of(generated, design, BudgetError, elf=True)


def cmd_budget(args) -> int:
    from tqdm import tqdm

    from hil.budget import BudgetError, build_elf, collect, load_timing, write_report

    scenarios = [x.strip() for x in args.scenarios.split(",") if x.strip()]
    bad = [x for x in scenarios if x not in ALL_SCENARIO_NAMES]
    if bad or not scenarios:
        raise ScenarioError(f"unknown or empty scenarios {bad or '(none)'}; the catalog has: {', '.join(ALL_SCENARIO_NAMES)}")
    if not 0.0 < args.share <= 1.0:
        raise ScenarioError(f"--share = {args.share} must be in (0, 1]")
    if not args.design.exists():
        print(f"dieselgov budget: error: design file {args.design} not found; run `make identify` "
              "(or pass --design) so the host float times come from the design the firmware was generated from",
              file=sys.stderr)
        return 2
    from hil.cli.inputs import read_text_file

    # the design the host float times come from, readable before minutes of runs (collect checks its content)
    read_text_file(args.design, "design file", DesignError, "the JSON `dieselgov identify` writes")
    try:
        from hil.budget.memory import load_memory

        timing = load_timing(args.timing)
        load_memory(args.timing)  # its [memory] checked before minutes of runs
        if args.generated is not None:  # another design's firmware: its own ELF and host build, loaded first
            elf = other_firmware(args.generated, args.design)
        else:
            elf = build_elf()
    except BudgetError as exc:
        print(f"dieselgov budget: error: {exc}", file=sys.stderr)
        return 2
    from hil.budget.report import FAULT_RUNS

    report = collect(args.controller, scenarios, elf=elf, timing=timing, timing_path=args.timing, share=args.share,
                     goal_cycles=args.goal_cycles, design_path=args.design,
                     progress=lambda it: tqdm(list(it), desc="budget", unit="run", disable=None),
                     faults=FAULT_RUNS if args.faults is None else args.faults, warm=args.warm)
    print(write_report(report, args.out))
    rc = 0
    from hil.budget.wcet_check import budget_over

    over = budget_over(report)
    if over:
        print("dieselgov budget: error: a measured interrupt exceeds its static bound (the analysis is wrong): "
              + "; ".join(over), file=sys.stderr)
        rc = 1
    if report.over:
        print(f"dieselgov budget: the speed governor exceeds its {args.share:.0%} share of an interval", file=sys.stderr)
        rc = 1
    if report.over_goal:
        worst = max((r for r in report.honest if not r.summary["within_goal"]), key=lambda r: r.summary["worst"])
        print(f"dieselgov budget: {'error' if args.enforce else 'note'}: all CPU work in a 120 deg window reaches "
              f"{worst.summary['worst']:.0f} cycles ({worst.label}), over the goal of "
              f"{worst.goal_cycles or args.goal_cycles:.0f}"
              + ("" if args.enforce else " (--no-enforce given: not failing on it)"), file=sys.stderr)
        rc = 1 if args.enforce else rc
    return rc


def cmd_wcet(args) -> int:
    """``dieselgov wcet``: the handlers' static bounds beside a short replay's measured worst; exit 1 when
    a measure exceeds its bound (the analysis is wrong) or a handler has no bound yet."""
    from hil.budget import BudgetError, build_elf
    from hil.budget.wcet_check import check_replay, render

    from hil.budget.memory import load_memory
    from plant.scenarios import scenario

    try:
        load_memory(args.timing)
        elf = build_elf()
    except BudgetError as exc:
        print(f"dieselgov wcet: error: {exc}", file=sys.stderr)
        return 2
    duration = args.duration_s if args.duration_s is not None else (2.0 if args.scenario == "steady" else None)
    sc = scenario(args.scenario) if duration is None else scenario(args.scenario, duration_s=duration)
    inputs = teeth = None
    if args.fault is not None:
        from hil.budget.isr import RandomTeeth
        from hil.budget.replay import record_inputs

        if args.fault == "random teeth":
            teeth = RandomTeeth(1)
        else:
            from hil.sil.matrix import case_by_name

            from hil.sil.matrix import CASES

            try:
                case = case_by_name(args.fault)
            except KeyError:
                print(f"dieselgov wcet: error: --fault {args.fault!r} is not a case; the cases: "
                      f"{', '.join(c.name for c in CASES)}, random teeth", file=sys.stderr)
                return 2
            inputs = record_inputs(args.controller, sc, 0, faults=case.faults, effects=case.effects)
    report = check_replay(args.controller, sc, timing_path=args.timing, law_all=args.all_laws, elf=elf,
                          xcp_tool=args.xcp_tool, inputs=inputs, teeth=teeth)
    text = render(report)
    from hil.files import write_text

    write_text(args.out / "wcet.md", text)
    print(text)
    if report.violations:
        print("dieselgov wcet: error: the analysis is wrong: " + "; ".join(report.violations), file=sys.stderr)
        return 1
    if report.unbounded:
        print(f"dieselgov wcet: {sum(r.bound is None for r in report.rows)} handler(s) without a bound: loops "
              "without one (listed in the report)", file=sys.stderr)
        return 1
    return 0


def cmd_ecu(args) -> int:
    from hil.sil import serve_ecu

    node = serve_ecu(args.interface, args.channel, select=args.governor, duration_s=args.seconds)
    print(f"ECU node stopped: {node.counters}")
    if node.error is not None:  # no engine timeline here, so no verdict: a dead node is the failure
        print(f"dieselgov ecu: the ECU node died: {node.error}\n{node.traceback}", file=sys.stderr)
        return 1
    return 0
