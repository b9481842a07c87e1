"""``dieselgov``: the command line of the toolchain and test bench."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading

from controllers.config import DesignError
from controllers.registry import ALL_NAMES
from controllers.identify import IdentificationError
from hil.cli.calibration import cmd_a2l
from hil.cli.campaign import cmd_campaign, cmd_replay
from hil.cli.parser import build_parser
from hil.cli.tuning import cmd_tune
from hil.cli.xcp import cmd_xcp
from hil.loop.transport import governors
from plant.params import ParameterError, load_engine_params
from plant.scenarios import ALL_SCENARIO_NAMES, SCENARIO_NAMES, ScenarioError


def _cmd_demo(args) -> int:
    from tqdm import tqdm

    from hil.study.figures import fig3_compound_torque, fig4_fuel_step, fig_cylinder_pressure

    params = load_engine_params(args.params)
    jobs = [("Fig. 3 compound torque", fig3_compound_torque), ("Fig. 4 fuel step, both models", fig4_fuel_step),
            ("cylinder pressure", fig_cylinder_pressure)]
    written = []
    for label, job in tqdm(jobs, desc="demo", unit="figure", disable=None):
        written.append(job(params, args.out, seed=args.seed))
    for path in written:
        print(f"wrote {path}")
    return 0


def _cmd_bench(args) -> int:
    from hil.cli.inputs import read_design
    from hil.study.bench import bench_controllers, bench_direct, bench_plant, bench_sil
    from hil.study.report import (bench_controller_lines, bench_direct_lines, bench_plant_heading, bench_plant_line,
                                  bench_sil_line)

    if not (args.seconds > 0 and math.isfinite(args.seconds)) or args.repeats < 1:
        raise ParameterError("--seconds must be a positive number and --repeats at least 1")
    params = load_engine_params(args.params)
    print(bench_plant_heading(params, resolution_deg=args.resolution))
    for record in (True, False):
        r = bench_plant(params, simulated_s=args.seconds, resolution_deg=args.resolution, record=record,
                        repeats=args.repeats)
        print(bench_plant_line(r, record=record, repeats=args.repeats))
    if not args.design.exists():
        raise DesignError(f"{args.design} not found: make it with `make identify` (or dieselgov identify --out "
                          f"{args.design})")
    design = read_design(args.design)
    from hil.sil import LOCKSTEP

    print("\n".join(bench_direct_lines(bench_direct(params, repeats=args.repeats))))
    for interface in (LOCKSTEP, "virtual"):
        print(bench_sil_line(params, bench_sil(params, interface=interface)))
    print("\n".join(bench_controller_lines(bench_controllers(design, params))))
    return 0


def _cmd_identify(args) -> int:
    from controllers.config import load_design_params
    from controllers.identification import identify

    params = load_engine_params(args.params)
    dp = load_design_params(args.design_params)
    if args.gains is not None:
        from hil.cli.inputs import check_gains_file

        check_gains_file(args.gains)  # a file that cannot be read: refused before the identification, not after
    design = identify(params, dp, seed=args.seed, progress=True)
    if args.gains is not None:
        from controllers.design_file import attach_gains

        design = attach_gains(design, args.gains)
    from hil.files import write_text

    write_text(args.out, design.to_json())
    print(f"wrote {args.out} (sha256 {design.digest()[:16]})")
    nl = design.nonlinear
    f = design.fits["nonlinear"]
    print(f"  eq (20): A0 = {nl.a0:.4g} 1/(r/min s), B0 = {nl.b0:.4g} 1/s, g0 = {nl.g0:.4g} r/min/s per mg"
          f"   R^2 {f.r_squared:.3f}, {f.samples} samples")
    for m in design.linear:
        fl = design.fits[f"linear_{m.speed_rpm:g}"]
        print(f"  eq (36) at {m.speed_rpm:6.0f} r/min: B = {m.b:8.4f} 1/s, C = {m.c:7.4f} r/min/s per mg"
              f"   R^2 {fl.r_squared:.3f}")
    p = design.pid
    print(f"  PID (SIMC): Kp = {p.kp:.3f} mg per r/min, Ti = {p.ti_s:.3f} s")
    return 0


def _cmd_generate(args) -> int:
    from codegen.artifacts import generated_files
    from codegen.generate import GenerationError
    from controllers.design_file import design_from_json
    from hil.fileset import write_all_or_none

    params = load_engine_params(args.params)
    try:
        text = args.design.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not a UTF-8 text file"
        raise DesignError(f"cannot read design file {args.design}: {why}") from None
    try:
        files = generated_files(design_from_json(text, source=str(args.design)), design_text=text, engine=params,
                                source=str(args.design))
    except GenerationError as exc:
        raise DesignError(f"{args.design}: generation refused: {exc}") from None
    # everything checked and rendered (the tables from the design, the CAN code from the DBC): only
    # now is anything written, all of it or none, and only into --out
    changed = write_all_or_none(args.out, files)
    for name in sorted(files):
        print(f"{'wrote' if args.out / name in changed else 'unchanged'} {args.out / name}")
    ctx = __import__("json").loads(files["dg_context.json"])
    print(f"  worst-case error of the quantised law {ctx['error_bound_mg']:.3g} mg (tolerance {ctx['tolerance_mg']:.3g} mg)")
    return 0


def _cmd_report(args) -> int:
    from hil.cli.inputs import read_design
    from hil.files import output_folder
    from hil.study.report import REPORT_FILES, run_all, verdict_status, write_report, write_traces

    from hil.study.runs import TUNED_PIDS, study_controllers

    params = load_engine_params(args.params)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()] if args.controllers is not None else None
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    bad = [c for c in controllers or () if c not in ALL_NAMES] + [s for s in scenarios if s not in ALL_SCENARIO_NAMES]
    if bad or controllers == [] or not scenarios:
        raise ScenarioError(
            f"unknown or empty choice {bad or '(none)'}; controllers: {', '.join(ALL_NAMES)}; "
            f"scenarios: {', '.join(ALL_SCENARIO_NAMES)}"
        )
    if not args.design.exists():
        raise DesignError(f"{args.design} not found: make it with `make identify` (or dieselgov identify --out "
                          f"{args.design})")
    design = read_design(args.design)
    if controllers is None:  # the default set, and the tuned PIDs when the design has them
        controllers = list(study_controllers(design))
    from controllers.registry import make_controller

    for c in controllers:  # a tuned PID on an untuned design: refused before any run
        make_controller(c, design)
    runs = run_all(design, params, seed=args.seed, controllers=controllers, scenarios=scenarios)
    bounds = {}
    if "DOLMMPC" in controllers and any(c in TUNED_PIDS for c in controllers):  # the registry's tuned laws
        from hil.study.bound import limiter_bound
        from plant.scenarios import scenario

        bounds = {s: limiter_bound(scenario(s), args.seed, design=design, params=params) for s in scenarios}
    with output_folder(args.out, owns=REPORT_FILES) as tmp:  # the results replace the old ones as a whole
        written = write_report(runs, tmp, bounds)
        traces = write_traces(runs, tmp)
    for path in written:
        print(f"wrote {args.out / path.relative_to(tmp)}")
    print(_per_run_line(args.out, len(traces), "trace", ("_trace.mf4",), who="controller"))
    print((args.out / "metrics.md").read_text(encoding="utf-8"))
    return verdict_status("report", runs.values())


def _cmd_sil(args) -> int:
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
        _use_firmware_of(args.generated, args.design, SilError)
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
    print(_per_run_line(args.out, len(results), "trace", ("_trace.csv", "_trace.mf4")))
    if suffixes:
        print(_per_run_line(args.out, len(results), "bus log", suffixes))
    print(md)
    print(bench)
    runs = {k: r.run for k, r in results.items()}
    return verdict_status("sil", runs.values())


def _per_run_line(out, runs: int, what: str, endings, who: str = "governor") -> str:
    """One line for the files every run writes (``what``: singular), e.g. ``wrote 12 traces:
    build/sil/<governor>_<scenario>_trace.csv, _trace.mf4``."""
    return f"wrote {runs} {what}{'' if runs == 1 else 's'}: {out}/<{who}>_<scenario>" + ", ".join(endings)


def _cmd_plant(args) -> int:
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


def _use_firmware_of(generated, design, error, *, elf: bool = False):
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


def _other_firmware(generated, design):
    """The ELF and the loaded host module of another design's generated folder (:func:`_use_firmware_of`)."""
    from hil.budget import BudgetError

    return _use_firmware_of(generated, design, BudgetError, elf=True)


def _cmd_budget(args) -> int:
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
            elf = _other_firmware(args.generated, args.design)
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
    if report.over:
        print(f"dieselgov budget: the speed governor exceeds its {args.share:.0%} share of an interval", file=sys.stderr)
        rc = 1
    if report.over_goal:
        worst = max(report.honest, key=lambda r: r.summary["worst"])
        print(f"dieselgov budget: {'error' if args.enforce else 'note'}: all CPU work in a 120 deg window reaches "
              f"{worst.summary['worst']:.0f} cycles ({worst.label}), over the goal of {args.goal_cycles:.0f}"
              + ("" if args.enforce else " (--no-enforce given: not failing on it)"), file=sys.stderr)
        rc = 1 if args.enforce else rc
    return rc


def _cmd_ecu(args) -> int:
    from hil.sil import serve_ecu

    node = serve_ecu(args.interface, args.channel, select=args.governor, duration_s=args.seconds)
    print(f"ECU node stopped: {node.counters}")
    if node.error is not None:  # no engine timeline here, so no verdict: a dead node is the failure
        print(f"dieselgov ecu: the ECU node died: {node.error}\n{node.traceback}", file=sys.stderr)
        return 1
    return 0


def _cmd_params(args) -> int:
    from plant.params import describe

    print(describe(load_engine_params(args.params)))
    return 0


def _cmd_scenarios(args) -> int:
    from plant.scenarios import catalog

    for name, sc in catalog().items():
        print(f"  {name:18s} {sc.duration_s:5.1f} s  {sc.description}")
    return 0


def _cmd_faults(args) -> int:
    from hil.sil.matrix import CASE_NAMES, FIRMWARE_GOVERNORS, describe, run_matrix, table, write_report
    from hil.sil.pairs import CI_CASES, CI_SCENARIOS, describe_pair_losses, pair_cases, pair_table, write_pairs_report

    if args.list:
        print(describe() + ("\n" + describe_pair_losses() if args.pairs else ""))
        return 0
    if args.pairs:
        ci = args.pairs == "ci"
        cases = pair_cases(args.cases or (CI_CASES if ci else None))
        scenarios = args.scenarios or (CI_SCENARIOS if ci else SCENARIO_NAMES)
    else:
        cases, scenarios = args.cases or CASE_NAMES, args.scenarios or SCENARIO_NAMES
    rows = run_matrix(cases, scenarios, args.controllers or FIRMWARE_GOVERNORS, seed=args.seed, jobs=args.jobs,
                      progress=True)
    for path in (write_pairs_report if args.pairs else write_report)(rows, args.out):
        print(f"wrote {path}")
    print((pair_table if args.pairs else table)(rows))
    failed = [r for r in rows if not r.ok]
    if failed:
        print(f"dieselgov faults: {len(failed)} of {len(rows)} runs failed a check (see {args.out / 'faults.md'})",
              file=sys.stderr)
        return 1
    print(f"all {len(rows)} runs pass")
    return 0


def _cmd_typetest(args) -> int:
    from hil.files import output_folder
    from hil.typetest import TYPETEST_FILES, load_classes, run_typetest, sequence_for, write_report
    from hil.typetest.limits import TypeTestError

    from hil.cli.inputs import read_text_file

    params = load_engine_params(args.params)
    for path, what in ((args.classes, "class-limits file"), (args.steps, "load-step file")):
        if path is not None:
            read_text_file(path, what, TypeTestError)
    classes = load_classes(args.classes)
    if args.klass not in classes:
        raise TypeTestError(f"--class {args.klass}: unknown; the classes are {', '.join(classes)}")
    from hil.loop.transport import TransportError, check_governor

    try:  # the one table of which law runs over which transport (hil/loop/transport.py)
        check_governor(args.transport, args.governor)
    except TransportError as exc:
        raise TypeTestError(f"--governor {args.governor}: {exc}") from None
    design = None
    if args.transport == "float":
        from hil.cli.inputs import read_design

        if not args.design.exists():
            raise DesignError(f"{args.design} not found: make it with `make identify` (or dieselgov identify --out "
                              f"{args.design})")
        design = read_design(args.design)
        from controllers.registry import make_controller

        make_controller(args.governor, design)  # a tuned PID on an untuned design: refused before any run
    result = run_typetest(args.governor, transport=args.transport, seed=args.seed, classes=classes,
                          sequence=sequence_for(params, args.steps), design=design, params=params,
                          max_runs=args.max_runs)
    with output_folder(args.out, owns=TYPETEST_FILES) as tmp:  # the results replace the old ones as a whole
        written = write_report(result, tmp, args.klass)
    for path in written:
        print(f"wrote {args.out / path.relative_to(tmp)}")
    print((args.out / "typetest.md").read_text(encoding="utf-8"))
    verdict = result.outcomes[args.klass].verdict
    if verdict == "fail":
        print(f"dieselgov typetest: {args.governor} ({args.transport}) fails class {args.klass}", file=sys.stderr)
        return 1
    return 0


COMMANDS = {"faults": _cmd_faults, "demo": _cmd_demo, "bench": _cmd_bench, "identify": _cmd_identify, "tune": cmd_tune,
            "xcp": cmd_xcp, "generate": _cmd_generate, "a2l": cmd_a2l,
            "report": _cmd_report, "sil": _cmd_sil, "ecu": _cmd_ecu, "plant": _cmd_plant, "budget": _cmd_budget,
            "params": _cmd_params, "scenarios": _cmd_scenarios, "typetest": _cmd_typetest,
            "campaign": cmd_campaign, "replay": cmd_replay}


def _expected_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that carry a message for the user (imported only when one is raised)."""
    errors: list[type[BaseException]] = [ParameterError, ScenarioError, DesignError, IdentificationError]
    for module, names in (("hil.tuning.tune", ("TuningError",)), ("codegen.fixedpoint", ("FormatError",)), ("codegen.generate", ("GenerationError",)),
                          ("codegen.a2l", ("A2lError",)),
                          ("hil.sil", ("SilError",)), ("hil.budget", ("BudgetError",)),
                          ("hil.host.build", ("BuildError",)), ("hil.canbus", ("DbcError", "FrameError")),
                          ("hil.typetest.limits", ("TypeTestError",)), ("hil.loop.transport", ("TransportError",)), ("hil.campaign.spec", ("CampaignError",))):
        try:
            mod = __import__(module, fromlist=list(names))
        except Exception:  # a module that cannot be imported raised none of its errors
            continue
        errors += [getattr(mod, n) for n in names]
    return tuple(errors)


def _one_line(exc: BaseException) -> str:
    text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return text or type(exc).__name__


def _os_error(exc: OSError) -> str:
    names = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
    return f"{exc.strerror or _one_line(exc)}: {names}" if names else _one_line(exc)


def main(argv: list[str] | None = None) -> int:
    """Run one ``dieselgov`` command; no traceback reaches the user unless DIESELGOV_TRACEBACK=1.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``dieselgov`` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 done; 1 a run failed its verdict or an internal error; 2 bad input
        (argparse's one-line error, or the command's); 130 interrupted.

    Raises
    ------
    SystemExit
        From argparse, on a refused argument (code 2) or ``--help`` (code 0).
    """
    args = build_parser().parse_args(argv)
    prog = f"dieselgov {args.command}"
    with _sigterm_as_interrupt():
        return _run(prog, args)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (``kill``, a cancelled CI job) raises KeyboardInterrupt as Ctrl-C does, so that every
    command cleans up the same way (a temporary output folder removed, the old results kept)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(prog: str, args) -> int:
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # a file that cannot be read or written
        print(f"{prog}: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:
        if isinstance(exc, _expected_errors()):
            print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        if os.environ.get("DIESELGOV_TRACEBACK") == "1":
            raise
        print(f"{prog}: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(set DIESELGOV_TRACEBACK=1 for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
