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
from hil.cli.firmware import cmd_budget, cmd_ecu, cmd_plant, cmd_sil, cmd_wcet, per_run_line
from hil.cli.parser import build_parser
from hil.cli.tuning import cmd_tune
from hil.cli.xcp import cmd_xcp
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
    print(per_run_line(args.out, len(traces), "trace", ("_trace.mf4",), who="controller"))
    print((args.out / "metrics.md").read_text(encoding="utf-8"))
    return verdict_status("report", runs.values())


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
            "report": _cmd_report, "sil": cmd_sil, "ecu": cmd_ecu, "plant": cmd_plant, "budget": cmd_budget,
            "wcet": cmd_wcet,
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
