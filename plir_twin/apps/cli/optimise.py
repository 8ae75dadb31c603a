"""``plir optimise``: TRO and ITO with Nelder-Mead (Chapter 4), spacetime with CMA-ES, ``--robust N`` and ``--online``."""

from __future__ import annotations

import argparse
import sys

from plir_twin.apps.cli.common import bar, clearance_lines, dumps, emit, params_of, result_lines, unsuccessful, with_avoidance
from plir_twin.apps.cli.options import add_limits_option, check_limits_option, count, limits_parser, nonnegative_int, positive, probability, work_parser
from plir_twin.choices import Limits, Method, Model, values
from plir_twin.exceptions import UsageError

#: ``--objective``'s choices: plir_twin.sim.evaluator.OBJECTIVES, named here so that parsing the command line imports no model
#: (tests/test_settled_objective.py checks they agree); the first is the default.
OBJECTIVES = ("window", "settled")
WINDOW = OBJECTIVES[0]


def _objective(args) -> str:
    """``--objective``: what the closed-loop optimiser minimises (plir_twin.sim.evaluator.OBJECTIVES; default "window"), refused on the ID model."""
    if args.objective is not None and args.model != Model.FULL:
        raise UsageError(f"--objective {args.objective} goes with --model full (the ID model follows its command exactly: it has no lag and "
                         "nothing after the window, so its optimisers minimise J / J^P of eq. 2.33 / 4.3)")
    return args.objective or WINDOW


def _robust_model(args, scenario):
    """``plir optimise --robust N``: ITO or spacetime over N fixed samples of --dist (plir_twin.optimise.ensemble.RobustEvaluator);
    else the closed loop with --limits and --objective, or args.model."""
    objective = _objective(args)
    if args.robust is None:
        if args.dist is not None or args.robust_quantile is not None:
            raise UsageError("--dist and --robust-quantile go with --robust N")
        if args.limits != Limits.SIMULATED or objective != WINDOW:
            from plir_twin.sim.closed_loop import Options
            from plir_twin.sim.evaluator import ClosedLoopEvaluator

            return ClosedLoopEvaluator(params_of(args), Options(limits=args.limits), objective=objective)
        return args.model
    if args.method not in (Method.ITO, Method.SPACETIME) or args.model != Model.FULL:
        raise UsageError("--robust needs --method ito or spacetime with --model full (J^P over perturbed closed-loop twins)")
    if args.dist is None:
        raise UsageError("--robust needs --dist FILE (the parameter distribution)")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    from plir_twin.optimise.distribution import read
    from plir_twin.optimise.ensemble import RobustEvaluator

    return RobustEvaluator(read(args.dist), args.robust, args.seed, params_of(args), scenario.obstacles, scenario.avoidance.clearance,
                           args.robust_quantile, objective=objective)


def _spacetime(args, scenario):
    """``--method spacetime``: the result (from guarded ITO's result unless ``--start scenario``) and its text lines."""
    from plir_twin.optimise import spacetime

    kw = {"seed": args.seed, "population": args.population, "max_generations": args.generations, "box_m": args.box,
          "workers": args.workers, "restarts": args.restarts, "progress": bar(quiet=args.json)}
    model = _robust_model(args, scenario)  # the closed loop over --robust N perturbed twins, or args.model
    if args.start == Method.ITO:
        return spacetime.after_ito(scenario, model, params_of(args), **kw)[1]
    return spacetime.optimise(scenario, model, params_of(args), **kw)


def _spacetime_lines(o: dict, waypoints) -> list[str]:
    ito = f"; ITO's {o['ito']['charge_C']:.3f} C ({'successful' if o['ito']['success'] else 'unsuccessful'})" if o["ito"] else ""
    return [f"  waypoints {'; '.join('(' + ', '.join(f'{v:.3f}' for v in w) + ')' for w in waypoints)} m "
            f"(moved {', '.join(f'{d * 1000:.0f}' for d in o['waypoint_displacements_m'])} mm){ito}",
            f"  {o['generations']} generations of {o['population']} (CMA-ES, seed {o['seed']}), {o['evaluations']} evaluations"]


def _baseline_line(summary: dict) -> str:
    """The charge against the baseline the optimiser is judged by: the scenario's interval times when it gives them,
    else equal intervals, time-scaled (``optimiser.baseline_interval_times_s``); "more" when the charge went up."""
    o = summary["optimiser"]
    r = o["baseline_interval_times_s"]
    kind = "equal intervals" if max(r) - min(r) <= 1e-9 * max(r) else "the scenario's interval times"
    change = o["charge_reduction"] * 100
    return (f"  charge {summary['charge_C']:.3f} C (cost {o['cost_C']:.3f} C, start {o['start_cost_C']:.3f} C); baseline, {kind} "
            f"r = {', '.join(f'{v:.3f}' for v in r)} s: {o['baseline_charge_C']:.3f} C, {abs(change):.1f}% {'less' if change >= 0 else 'more'}")


def _objective_lines(o: dict) -> list[str]:
    """The objective minimised and both charges (J, the settled charge) of the result and its baseline, with the lag (closed loop only)."""
    if o["settled_charge_C"] is None:
        return []
    return [f"  objective {o['objective']} ({'J until settled' if o['objective'] != WINDOW else 'J over the window'}); settled charge "
            f"{o['settled_charge_C']:.3f} C, baseline {o['baseline_settled_charge_C']:.3f} C; lag at the window's end "
            f"{o['lag_m'] * 1000:.1f} mm, baseline {o['baseline_lag_m'] * 1000:.1f} mm"]


def _robust_lines(r: dict | None) -> list[str]:
    if not r:
        return []
    return [f"  robust: {r['statistic']} J^P over {r['samples']} perturbed twins (seed {r['seed']}) {r['charge_penalised_C']:.3f} C "
            f"+ clearance penalty {r['clearance_penalty_C']:.3f} C; {r['violating_samples']} violating, {r['unstable_samples']} unstable"]


def _check_online_options(args) -> None:
    """``--online`` runs its own pipeline (guarded ITO on the ID model, judged on the closed loop): what it cannot honour is refused."""
    given = [flag for flag, on in (("--method " + str(args.method), args.method != Method.ITO), ("--model " + str(args.model), args.model != Model.ID),
                                   ("--limits " + str(args.limits), args.limits != Limits.SIMULATED), ("--robust", args.robust is not None),
                                   ("--dist", args.dist is not None), ("--robust-quantile", args.robust_quantile is not None),
                                   ("--objective " + str(args.objective), args.objective is not None),
                                   ("--out", args.out is not None)) if on]
    if given:
        raise UsageError(f"--online does not go with {', '.join(given)} (it plans, runs guarded ITO on the ID model and judges the result "
                         "on the closed loop itself; plir_twin.optimise.online)")


def _ratios(r) -> str:
    return ", ".join(f"{v:.3f}" for v in r) + " s" if r else "none"


def _pays_text(b: dict) -> str:
    """Section 4.3.3's verdict on one pass (or the sums): the share of the saving its computing costs, against PAYS_SHARE."""
    from plir_twin.optimise.online import PAYS_SHARE

    if b["computing_share"] is None:
        return "pays: no (nothing saved)"
    other = b["computing_share_with_rollouts"]
    other = "" if other is None else f"; {other:.3f} with the measuring rollouts counted"
    return f"pays: {'yes' if b['pays'] else 'no'} (share {b['computing_share']:.3f} {'<=' if b['pays'] else '>'} {PAYS_SHARE:g}, on board{other})"


def _pass_lines(b: dict, required_m: float) -> list[str]:
    """One manoeuvre of ``plir optimise --online`` as text, every number from its JSON block."""
    out = [f"  {b['gripper']} gripper: plan {b['plan_s']:.3f} s, optimise {b['optimise_s']:.3f} s on board (CPU {b['optimise_cpu_s']:.3f} s), "
           f"computing {b['computing_charge_C']:.3f} C = {b['component_current_A']:g} A x {b['optimise_cpu_s']:.3f} s; "
           f"{b['evaluations']} ID-model evaluations, {b['iterations']} Nelder-Mead iterations; measuring rollouts {b['verify_s']:.3f} s (not on board)"]
    push = b.get("push")
    if push is not None:
        moved = (f"moved {push['push_m'] * 1000:.1f} mm along the clearance's gradient (the feasible reference's push)" if push["push_m"] is not None
                 else "no push up to 80 mm kept the clearance")
        out.append(f"    waypoints: the scenario's own break the clearance at the time-scaled baseline (commanded {push['from_m'] * 1000:.1f} mm); {moved}")
    if b["predicted_baseline_charge_C"] is not None:
        cand = "" if b["predicted_candidate_charge_C"] is None else (
            f"; candidate J {b['predicted_candidate_charge_C']:.3f} C, settled {b['predicted_candidate_settled_charge_C']:.3f} C")
        out.append(f"    on-board objective: baseline J {b['predicted_baseline_charge_C']:.3f} C, "
                   f"settled {b['predicted_baseline_settled_charge_C']:.3f} C{cand}")
    if b["baseline_charge_C"] is not None:
        out.append(f"    baseline (time-scaled, r = {_ratios(b['baseline_interval_times_s'])}): closed-loop J {b['baseline_charge_C']:.3f} C, "
                   f"settled {b['baseline_settled_charge_C']:.3f} C (ID model {b['baseline_id_charge_C']:.3f} C)")
    if b["candidate_charge_C"] is not None:
        share = "" if b["candidate_share"] is None else f" for {b['computing_charge_C']:.3f} C of computing (share {b['candidate_share']:.3f})"
        d = b["candidate_saved_C"]
        saving = f"{d:.3f} C saved{share}" if d >= 0 else f"{-d:.3f} C more than the baseline"
        out.append(f"    candidate (r = {_ratios(b['candidate_interval_times_s'])}): closed-loop J {b['candidate_charge_C']:.3f} C, "
                   f"settled {b['candidate_settled_charge_C']:.3f} C: {saving}")
    if b["charge_C"] is None or not (b["success"] or b["decision_wrong"]):
        out.append("    kept: nothing (no acceptable manoeuvre)")
    else:  # what the pass ends with, also where the measurement proved its decision wrong (the reason follows)
        kept = "the optimised result" if b["optimised"] else "the baseline"
        out.append(f"    kept: {kept}, closed-loop J {b['charge_C']:.3f} C, settled {b['settled_charge_C']:.3f} C; saved {b['saved_C']:.3f} C "
                   f"against the baseline (settled, closed loop); {_pays_text(b)}")
    clear = (b["clearance"] or {}).get("result") or (b["clearance"] or {}).get("baseline") or {}
    out += ["  " + line for line in clearance_lines(clear, required_m)]
    out += [f"    {b['note']}"] if b["note"] else []
    out += [f"    not acceptable: {b['reason']}"] if not b["success"] else []
    return out


def online_lines(doc: dict) -> list[str]:
    """The text of ``plir optimise --online`` from its JSON (``doc``: ``scenario``, ``clearance_required_m``, ``online``)."""
    s = doc["online"]
    passes = s.get("passes", [s])
    out = [f"{doc['scenario']}: online optimisation (Section 4.3.3), avoidance {s['mode']}, {len(passes)} pass(es); guarded ITO on the "
           "on-board objective (ID model, perfect tracking, the PID's lag), decided on board, measured on the closed loop"]
    for b in passes:
        out += _pass_lines(b, doc["clearance_required_m"])
    if len(passes) > 1:
        out.append(f"  all passes: computing {s['computing_charge_C']:.3f} C, saved {s['saved_C']:.3f} C; {_pays_text(s)}")
    out.append(f"  {'successful' if s['success'] else 'unsuccessful: ' + s['reason']}")
    return out


def _planning_scenario(scenario):
    """An ``[instance]`` scenario as the robot meeting it online would plan it: its class's boxes, inflation and
    clearance in automatic mode (:meth:`plir_twin.library.classes.ObstacleClass.scenario`), its own boxes beside them;
    any other scenario as it is."""
    if scenario.instance is None:
        return scenario
    from dataclasses import replace

    from plir_twin.library.classes import get

    cls = get(scenario.instance["class"])
    planned = cls.scenario(scenario.instance["dimensions"], scenario.name or None)
    return replace(planned, obstacles=planned.obstacles + scenario.obstacles, source=scenario.source)


def cmd_online(args) -> int:
    """``plir optimise --online``: plan, time-scale and optimise on the ID model, judge on the closed loop (plir_twin.optimise.online);
    exit 3 (reason on stderr) when a pass has no acceptable manoeuvre, the baseline kept counting as acceptable."""
    from plir_twin.optimise.online import online
    from plir_twin.scenario import load as load_scenario

    _check_online_options(args)
    scenario = _planning_scenario(load_scenario(args.scenario))
    doc = {"scenario": scenario.name or str(scenario.source), "source": str(scenario.source),
           "clearance_required_m": scenario.avoidance.clearance, "online": online(scenario, params_of(args)).summary()}
    if args.json:
        print(dumps(doc, indent=2))
    else:
        print("\n".join(online_lines(doc)))
    if doc["online"]["success"]:
        return 0
    print(f"plir: online optimisation unsuccessful: {doc['online']['reason']}", file=sys.stderr)
    return 3


def cmd_optimise(args) -> int:
    from plir_twin.optimise.intervals import optimise
    from plir_twin.scenario import load as load_scenario

    if args.online:
        return cmd_online(args)
    check_limits_option(args)
    scenario = with_avoidance(load_scenario(args.scenario), params_of(args))
    if args.method == Method.SPACETIME:
        result = _spacetime(args, scenario)
    else:
        result = optimise(scenario, args.method, _robust_model(args, scenario), params_of(args), progress=bar(quiet=args.json))
    summary = result.summary()
    o = summary["optimiser"]
    emit(args, summary, result.record, scenario=scenario, lines=lambda: [
        f"{scenario.name or scenario.source}: {args.method.upper()} on the {'ID' if args.model == Model.ID else 'closed-loop'} model",
        *(_spacetime_lines(o, summary["waypoints"]) if args.method == Method.SPACETIME else []),
        f"  optimum interval times {', '.join(f'{v:.3f}' for v in summary['interval_times_s'])} s -> duration {summary['duration_s']:.3f} s",
        _baseline_line(summary),
        *_objective_lines(o),
        *_robust_lines(summary.get("robust")),
        f"  {o['evaluations']} cost evaluations, {o['iterations']} {'generations' if args.method == Method.SPACETIME else 'Nelder-Mead iterations'}"
        f", {o['wall_s']:.2f} s",
        *result_lines(summary, o["clearance_required_m"]),
        f"  {'successful' if o['success'] else 'unsuccessful: ' + o['reason']}",
    ])
    return unsuccessful(summary)


def add_optimise_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir optimise`` subcommand."""
    opt = sub.add_parser("optimise", help="TRO or ITO with Nelder-Mead (Chapter 4), or spacetime (waypoints and times with CMA-ES), "
                         "on the ID or closed-loop model", parents=[common, limits_parser(True), work_parser("evaluations", "samples")])
    opt.add_argument("scenario", help="scenario file (TOML)")
    opt.add_argument("--method", choices=values(Method), default=Method.ITO.value,
                     help="time ratio or interval time optimisation, or spacetime: waypoints and times with CMA-ES (default ito)")
    opt.add_argument("--model", choices=values(Model), default=Model.ID.value, help="ID model or closed-loop twin (default id)")
    add_limits_option(opt)
    opt.add_argument("--objective", choices=OBJECTIVES, help="what the closed-loop optimiser minimises (--model full): 'window', J (eq. 2.33; "
                     "J^P of eq. 4.3 for ITO and spacetime) over the command's window (the default), or 'settled', the charge until the gripper "
                     "is within 5 mm of the final waypoint and the current has fallen to the holding current (plir_twin.sim.settle), J^P's "
                     "limit penalties kept; --robust takes it per perturbed twin")
    st = opt.add_argument_group("spacetime (plir_twin.optimise.spacetime)")
    opt.add_argument("--seed", type=nonnegative_int, default=0, help="seed of spacetime's CMA-ES draws and of the --robust samples (default 0)")
    st.add_argument("--population", type=count, help="CMA-ES population, >= 4 (default 4 + 3 ln d)")
    st.add_argument("--generations", type=count, default=120, help="most generations, restarts included (default 120)")
    st.add_argument("--restarts", type=nonnegative_int, default=2, metavar="N",
                    help="CMA-ES restarts from the best point, the population doubled each time (IPOP; default 2, 0: none)")
    st.add_argument("--box", type=positive, default=0.1, metavar="M", help="+- box round each intermediate waypoint per axis (default 0.1 m)")
    st.add_argument("--start", choices=(Method.ITO.value, "scenario"), default=Method.ITO.value,
                    help="start from guarded ITO's result (default) or the scenario's waypoints and times")
    st.add_argument("--workers", type=count, metavar="N", help="processes computing a generation's points on the ID model "
                    "(default: the idle cores; the result is the same with any number)")
    opt.add_argument("--online", action="store_true", help="Section 4.3.3's online test: plan (the scenario's avoidance mode), time-scale, "
                     "guarded ITO on the on-board objective (the ID model, perfect tracking and the PID's lag) with a stopping rule, decided on board, "
                     "then the result and the baseline measured on the closed loop; the result kept only where its computing charge I_C x its CPU "
                     "time is at most 0.1 x the charge it saves (plir_twin.optimise.online)")
    opt.add_argument("--json", action="store_true", help="machine-readable output")
    opt.add_argument("--out", metavar="DIR", help="write the optimum's record.npz, summary.json and command.csv here (also when unsuccessful)")
    opt.add_argument("--robust", type=int, metavar="N", help="ITO or spacetime on the mean (or --robust-quantile) of J^P over N fixed perturbed twins "
                     "drawn from --dist, the clearance required on every one (plir_twin.optimise.ensemble)")
    opt.add_argument("--dist", metavar="FILE", help="parameter distribution (TOML, or identified.toml) for --robust")
    opt.add_argument("--robust-quantile", type=probability, metavar="Q", help="optimise this quantile of J^P instead of the mean")
    opt.set_defaults(func=cmd_optimise)
