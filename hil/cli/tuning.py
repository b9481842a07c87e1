"""``dieselgov tune``: the PID tuner (PID-T, PID-GS) and the MPC tuner (``--mpc``) with its Pareto plot,
each writing a tuned design file (and, asked for, the tuned-gains file); the command line parses,
:mod:`hil.tuning.tune` and :mod:`hil.tuning.tune_mpc` tune."""

from __future__ import annotations

from controllers.config import DesignError
from plant.params import load_engine_params


def cmd_tune(args) -> int:
    from hil.cli.inputs import read_design
    from hil.files import write_text
    from hil.tuning.tune import DEFAULT_SCENARIOS, FUEL_WEIGHT, tune_design

    if args.mpc and args.family:
        raise DesignError("--mpc and --family each choose what to tune: give one")
    if args.mpc:
        return _cmd_tune_mpc(args)
    if args.family:
        return _cmd_tune_family(args)
    params = load_engine_params(args.params)
    weight = FUEL_WEIGHT if args.fuel_weight is None else args.fuel_weight
    design = read_design(args.design)
    r = tune_design(design, scenarios=args.scenarios or DEFAULT_SCENARIOS, params=params,
                    seed=args.seed, weight=weight, tune_td=args.derivative, max_evals=args.max_evals,
                    schedule_evals=args.schedule_evals, progress=True)
    new = r.design
    kept = _tuned_mpc_of_out(args, design)  # both tuned parts in one file: an earlier `tune --mpc`'s params kept
    if kept is not None:
        new = kept.apply(new)
        print(f"kept the tuned DOLMMPC params of {args.out} ({kept.label()})")
    write_text(args.out, new.to_json())
    print(f"wrote {args.out} (sha256 {new.digest()[:16]}); {args.design} unchanged")
    if args.gains_out is not None:
        from controllers.design_file import gains_toml

        tu = new.pid_tuning
        write_text(args.gains_out, gains_toml(new, header=(
            "dieselgov tuned PID gains (PID-T: one set; PID-GS: one set per reference speed), written by\n"
            f"`dieselgov tune` over closed loops of {', '.join(tu.scenarios)}, nominal engine unless stated,\n"
            f"seed {tu.seed}, J = sum(IAE + {tu.fuel_weight:g} x fuel activity): SIMC {tu.objective_simc:.1f}, "
            f"PID-T {tu.objective_tuned:.1f}, PID-GS {tu.objective_schedule:.1f}.\n"
            "`dieselgov identify` attaches them to the design it identifies (--gains).")))
        print(f"wrote {args.gains_out}")
    print(f"  objective sum(IAE + {weight:g} x fuel activity) over {', '.join(r.design.pid_tuning.scenarios)}:")

    def line(label, g, e):
        iae = sum(e.iae_rpm_s.values())
        fa = sum(e.fuel_activity_mg.values())
        gains = f"Kp = {g.kp:.3f} mg per r/min, Ti = {g.ti_s:.3f} s, Td = {g.td_s:.3f} s" if g is not None else "scheduled"
        failed = f", FAILED {', '.join(e.failed)}" if e.failed else ""
        print(f"  {label:14s} J = {e.objective:8.1f} (IAE {iae:7.1f} r/min s, fuel activity {fa:5.2f} mg/firing summed)"
              f"  {gains}{failed}")
    line("PID (SIMC)", r.design.pid, r.simc)
    line("PID-T", r.design.pid_tuned, r.tuned)
    line("PID-GS", None, r.scheduled)
    for v, res in zip(r.design.params.speeds_rpm, r.schedule.per_speed):
        g = res.gains
        print(f"    PID-GS at {v:6.0f} r/min: Kp = {g.kp:.3f} mg per r/min, Ti = {g.ti_s:.3f} s, Td = {g.td_s:.3f} s;"
              f" local J {res.start_eval.objective:.1f} -> {res.best.objective:.1f} ({res.evaluations} evaluations)")
    print(f"  PID-T: {r.single.evaluations} evaluations in {r.single.wall_s:.1f} s; PID-GS: "
          f"{sum(x.evaluations for x in r.schedule.per_speed)} in {r.schedule.wall_s:.1f} s; total {r.wall_s:.1f} s")
    return 0


def _tuned_mpc_of_out(args, design):
    """The tuned MPC params of an existing ``--out`` made from ``design``'s models (None if none)."""
    from hil.cli.inputs import read_design
    from hil.tuning.tune_mpc import tuned_mpc_of

    if not args.out.exists() or args.out.resolve() == args.design.resolve():
        return None
    try:
        return tuned_mpc_of(read_design(args.out), design)
    except (DesignError, OSError):
        return None


def _cmd_tune_mpc(args) -> int:
    from dataclasses import replace

    from hil.cli.inputs import read_design
    from hil.files import output_folder, write_text
    from hil.tuning.pareto import PARETO_FILES, write_pareto
    from hil.tuning.tune import DEFAULT_SCENARIOS, FUEL_WEIGHT
    from hil.tuning.tune_mpc import load_variants, point, tune_mpc_design

    params = load_engine_params(args.params)
    weight = FUEL_WEIGHT if args.fuel_weight is None else args.fuel_weight
    variants = load_variants(args.variants, params) if args.variants is not None else {"nominal": params}
    design = read_design(args.design)
    # both tuned parts in one file: the PID gains of an existing --out made from the same models are kept
    if args.out.exists() and args.out.resolve() != args.design.resolve():
        try:
            old = read_design(args.out)
        except (DesignError, OSError):
            old = None
        if old is not None and old.linear == design.linear and old.nonlinear == design.nonlinear and old.pid_tuned:
            design = replace(design, pid_tuned=old.pid_tuned, pid_schedule=old.pid_schedule, pid_tuning=old.pid_tuning)
            print(f"kept PID-T{' and PID-GS' if old.pid_schedule else ''} of {args.out}")
    scenarios = args.scenarios or DEFAULT_SCENARIOS
    r = tune_mpc_design(design, scenarios=scenarios, variants=variants, seed=args.seed, weight=weight,
                        horizons=args.horizons, max_evals=60 if args.budget is None else args.budget,
                        progress=True)
    s = r.search
    write_text(args.out, r.design.to_json())
    print(f"wrote {args.out} (sha256 {r.design.digest()[:16]}); {args.design} unchanged")
    over = "" if len(variants) == 1 else ", mean over plant variants " + ", ".join(variants)
    print(f"  objective sum(IAE + {weight:g} x fuel activity) over {', '.join(scenarios)}{over}:")
    print(f"  DOLMMPC start   {s.start.label()}: J = {s.start_eval.objective:.1f}")
    print(f"  DOLMMPC tuned   {s.params.label()}: J = {s.best.objective:.1f}"
          f"{'' if not s.best.failed else ', FAILED ' + ', '.join(s.best.failed)}")
    if r.adopted:
        print(f"  J {s.start_eval.objective:.1f} -> {s.best.objective:.1f}: the tuned params are the design's MPC params")
    else:
        print(f"  J not improved ({s.best.objective:.1f} >= {s.start_eval.objective:.1f}): the design gets the "
              "paper's MPC params")
    cols = {"DOLMMPC paper": s.start_eval, "DOLMMPC tuned": s.best,
            **{k: v for k, v in r.references.items() if k != "DOLMMPC (paper)"}}
    print("  IAE per scenario, r/min s (fuel activity, mg per firing):")
    print("    " + f"{'scenario':16s}" + "".join(f"{c:>22s}" for c in cols))
    for name in scenarios:
        print("    " + f"{name:16s}" + "".join(f"{e.iae_rpm_s[name]:12.1f} ({e.fuel_activity_mg[name]:5.2f})   "
                                            for e in cols.values()))
    print("    " + f"{'J':16s}" + "".join(f"{e.objective:12.1f}          " for e in cols.values()))
    chosen = point(s.params.label() if r.adopted else "DOLMMPC (paper)", s.best if r.adopted else s.start_eval,
                   s.params if r.adopted else s.start)
    refs = [point(k, v) for k, v in r.references.items()]
    with output_folder(args.plots, owns=PARETO_FILES) as tmp:
        written = write_pareto(tmp, list(s.points), refs, chosen,
                               title=f"DOLMMPC tuning: {s.evaluations} designs, J = IAE + {weight:g} x fuel activity "
                                     f"over {len(scenarios)} scenarios, seed {args.seed}")
    for p in written:
        print(f"wrote {args.plots / p.relative_to(tmp)}")
    print(f"  {s.evaluations} evaluations in {s.wall_s:.1f} s; total {r.wall_s:.1f} s")
    return 0


def _cmd_tune_family(args) -> int:
    """``dieselgov tune --family NAME``: the global tuner (:mod:`hil.tuning.cmaes`) on the tuning set,
    reported on the evaluation set (:mod:`hil.tuning.sets`)."""
    from dataclasses import replace

    from controllers.registry import make_controller
    from hil.cli.inputs import read_design
    from hil.files import output_folder, write_text
    from hil.tuning import cmaes, sets
    from hil.tuning.families import family
    from hil.tuning.tune import FUEL_WEIGHT, TuningError, evaluate, tuning_set

    params = load_engine_params(args.params)
    weight = FUEL_WEIGHT if args.fuel_weight is None else args.fuel_weight
    design = read_design(args.design)
    fam = family(args.family, design, derivative=args.derivative)  # refused before any run
    fam.start(design)  # a design the family cannot start from is refused before any run too
    if args.gains_out is not None and fam.name not in ("PID-GS", "PID-W"):
        raise TuningError(f"--gains-out writes PID gains; {fam.name}'s result is the design --out (its values are "
                          "printed: copy them into controllers/design-predictive.toml to ship them)")
    scen = args.scenarios or sets.DEFAULT_SCENARIOS
    tset, eset = sets.tuning_set(scenarios=scen, base=params), sets.evaluation_set(base=params)
    print(tset.describe())
    print(eset.describe())
    r = cmaes.tune_family(fam, design, tset, eset, seed=args.seed, restarts=args.restarts,
                          budget=cmaes.BUDGET if args.budget is None else args.budget, refine_evals=args.refine_evals,
                          weight=weight, jobs=args.jobs, progress=True)
    print(cmaes.format_convergence(r))
    with output_folder(args.plots, owns=(cmaes.CONVERGENCE_FILE.format(family=fam.name.lower().replace("-", "_")),)) \
            as tmp:
        written = cmaes.write_convergence(tmp, r)
    print(f"wrote {args.plots / written.name}")
    new = r.design
    tu = new.pid_tuning
    if fam.name == "PID-GS" and tu is not None:  # pid_tuning's figure of the new schedule, on its own runs
        sched = evaluate(lambda: make_controller("PID-GS", new), tuning_set(tu.scenarios), design=new, params=params,
                         seed=tu.seed, weight=tu.fuel_weight)
        new = replace(new, pid_tuning=replace(tu, objective_schedule=sched.objective))
        print(f"  PID-GS on pid_tuning's runs ({', '.join(tu.scenarios)}, seed {tu.seed}, nominal engine): "
              f"J {tu.objective_schedule:.1f} -> {sched.objective:.1f}")
    write_text(args.out, new.to_json())
    print(f"wrote {args.out} (sha256 {new.digest()[:16]}); {args.design} unchanged")
    if args.gains_out is not None:
        if not r.better_on_evaluation:
            print(f"not written: {args.gains_out} (the tuned {fam.name} is not better than the design's on the "
                  f"evaluation set: J {r.final_evaluation.objective:.1f} >= {r.start_evaluation.objective:.1f})")
            return 0
        from controllers.design_file import gains_toml

        write_text(args.gains_out, gains_toml(new, header=family_gains_header(r, tset, new, args.restarts, weight)))
        print(f"wrote {args.gains_out}")
    return 0


def family_gains_header(r, tset, design, restarts: int, weight: float) -> str:
    """The header of the tuned-gains file of a family tuning ``r`` (:class:`hil.tuning.cmaes.FamilyTuning`)
    on the tuning set ``tset``: how it was tuned and its J on both sets beside today's."""
    name, tu = r.family.name, design.pid_tuning
    return (f"dieselgov tuned PID gains (PID-T: one set; {name}: one set per reference speed).\n"
            f"{name}: `dieselgov tune --family {name}` (CMA-ES, {restarts} restarts, then Powell; seed {r.seed};\n"
            f"{r.evaluations} evaluations) on the tuning set of hil/tuning/sets.py ({len(tset.cases)} runs: "
            f"{', '.join(tset.scenarios)}\nx seeds {', '.join(map(str, tset.seeds))} x engines "
            f"{', '.join(tset.engines)}); J = mean over engine x seed of sum(IAE + {weight:g} x fuel activity):\n"
            f"tuning set {r.final_tuning.objective:.1f} (the schedule before: {r.start_tuning.objective:.1f}), "
            f"evaluation set {r.final_evaluation.objective:.1f} (before: {r.start_evaluation.objective:.1f}).\n"
            + (f"pid_tuning: PID-T by `dieselgov tune` over closed loops of {', '.join(tu.scenarios)}, nominal engine,\n"
               f"seed {tu.seed}, J = sum(IAE + {tu.fuel_weight:g} x fuel activity): SIMC {tu.objective_simc:.1f}, "
               f"PID-T {tu.objective_tuned:.1f}, PID-GS (the schedule here) {tu.objective_schedule:.1f}.\n"
               if tu is not None else "")
            + "`dieselgov identify` attaches them to the design it identifies (--gains).")
