"""The ``plir`` command line.

Every :class:`~plir_twin.exceptions.PlirError` and every usage error becomes exit status 2
and one line on stderr (``plir: error: ...``), never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from plir_twin.exceptions import PlanningError, PlirError, UnacceptableResult, UsageError

#: plir_twin.optimise.sweep.MAX_POINTS (not imported here: the parser must not import numpy or MuJoCo)
MAX_GRID_POINTS = 100_000


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        raise UsageError(f"{message} (see '{self.prog} --help')")


def _dumps(obj, **kwargs) -> str:
    """JSON for standard output; a non-finite number is refused (OutputError naming its key), never printed as NaN/Infinity."""
    from plir_twin.io import dumps_finite

    return dumps_finite(obj, "standard output", **kwargs)


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def _params(args):
    from plir_twin.params import load

    return load(args.params)


def _bar(quiet: bool = False):
    """The progress bar of a long command (tqdm on stderr; drawn only when stderr is a terminal)."""
    from plir_twin.apps.progress_bar import Bar

    return Bar(quiet=quiet)


def _load_record(path):
    """A record.npz, else UsageError naming the file (exit 2)."""
    from plir_twin.sim.record import TrajectoryRecord

    try:
        return TrajectoryRecord.load(path)
    except (OSError, EOFError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path}: not a record written by plir solve/simulate/optimise --out ({exc.__class__.__name__})") from None


def _round(x, n=6):
    return [round(float(v), n) for v in x]


def _emit(args, summary: dict, record, lines) -> int:
    """Write the record's files if --out, then print the JSON summary or the text lines (a callable)."""
    if getattr(args, "out", None):
        for path in record.write_outputs(args.out):
            summary.setdefault("files", []).append(str(path))
    if args.json:
        print(_dumps(summary, indent=2))
        return 0
    for line in lines():
        print(line)
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    return 0


# ------------------------------------------------------------------ model info
def cmd_model_export(args) -> int:
    from plir_twin.model.export import export

    paths = export(args.out, _params(args), args.gripper)
    if args.json:
        print(_dumps({"gripper": args.gripper, "files": [str(p) for p in paths]}, indent=2))
        return 0
    for path in paths:
        print(f"wrote {path}")
    return 0


def cmd_model_info(args) -> int:
    import mujoco

    from plir_twin.model.mjcf import build_model, configuration, home_angles

    p = _params(args)
    cfg = configuration(args.gripper)
    m = build_model(p, args.gripper)
    joints = []
    for name in cfg.joints:
        ap = p.actuator(name)
        joints.append(
            {
                "name": name,
                "axis": [round(float(v), 6) for v in m.joint(f"{name}_motor").axis],
                "range_rad": [ap["range_min"], ap["range_max"]],
                "backlash_rad": ap["backlash"],
            }
        )
    actuators = []
    for name in cfg.joints:
        ap = p.actuator(name)
        k, r = ap["motor_constant"], ap["gear"]
        actuators.append(
            {
                "name": name,
                "type": "dcmotor",
                "gear": r,
                "motor_constant_NmA": k,
                "resistance_ohm": ap["resistance"],
                "inductance_H": ap["inductance"],
                "armature_kgm2": ap["armature"],
                "reflected_armature_kgm2": ap["armature"] * r * r,
                "viscous_friction_Nms": ap["viscous_friction"],
                "coulomb_friction_Nm": ap["coulomb_friction"],
                "static_friction_Nm": ap["static_friction"],
                "breakaway_torque_joint_Nm": ap["static_friction"] * r,
                "supply_voltage_V": ap["supply_voltage"],
                "torque_limit_Nm": ap["torque_limit"],
                "no_load_speed_rad_s": ap["supply_voltage"] / (k * r),
                "stall_current_A": ap["supply_voltage"] / ap["resistance"],
            }
        )
    masses = {m.body(i).name: round(float(m.body_mass[i]), 6) for i in range(1, m.nbody) if m.body_mass[i] > 0}
    info = {
        "model": "plir",
        "gripper": cfg.detached,
        "attached_gripper": cfg.attached,
        "frame": "line frame of the attached gripper: x up (gravity -x), z along the line, y lateral; metres",
        "passive_joint": {"name": "line_rotation", "axis": [0.0, 0.0, 1.0], "damping_Nms": p["line.damping"]},
        "joints": joints,
        "actuators": actuators,
        "masses_kg": masses,
        "total_mass_kg": round(sum(masses.values()), 6),
        "supply_voltage_V": p["rear_arm.supply_voltage"],
        "torque_limits_Nm": {n: p[f"{n}.torque_limit"] for n in cfg.joints},
        "home_theta": _round([0.0, *home_angles(p)]),
        "timestep_s": m.opt.timestep,
        "mujoco_version": mujoco.__version__,
    }
    if args.json:
        print(_dumps(info, indent=2))
        return 0
    print(f"PLIR twin, {cfg.detached} gripper detached ({cfg.attached} attached); MuJoCo {info['mujoco_version']}")
    print(f"frame: {info['frame']}")
    print(f"total mass {info['total_mass_kg']:.3f} kg: " + ", ".join(f"{k} {v:.3f}" for k, v in masses.items()))
    print(f"{'joint':<10} {'range [rad]':<16} {'gear':>5} {'k_phi':>6} {'R':>5} {'V_max':>5} {'w_max':>6} {'tau_lim':>7} {'break-away':>10}")
    for j, a in zip(joints, actuators):
        print(
            f"{j['name']:<10} [{j['range_rad'][0]:+.2f}, {j['range_rad'][1]:+.2f}]   {a['gear']:>5.0f} {a['motor_constant_NmA']:>6.3f} "
            f"{a['resistance_ohm']:>5.2f} {a['supply_voltage_V']:>5.1f} {a['no_load_speed_rad_s']:>6.3f} {a['torque_limit_Nm']:>7.1f} "
            f"{a['breakaway_torque_joint_Nm']:>8.2f} Nm"
        )
    print("w_max: no-load speed V_max/(k_phi r) in rad/s; break-away: gear x static friction, joint side")
    return 0


# ------------------------------------------------------------------ ik
def _ik_record(k, result) -> dict:
    return {
        "gripper": k.config.detached,
        "target": _round(result.target),
        "theta": _round(result.theta, 9),
        "joints": ["line_rotation", *k.joints],
        "position": _round(result.position, 9),
        "residual_m": float(result.residual_m),
        "iterations": result.iterations,
        "static_torque_Nm": _round(k.static_torque(result.q), 6),
    }


def cmd_ik(args) -> int:
    from plir_twin.model.kinematics import Kinematics

    k = Kinematics(_params(args), args.gripper)
    rec = _ik_record(k, k.ik([args.x, args.y, args.z]))
    if args.json:
        print(_dumps(rec, indent=2))
        return 0
    print(f"target ({args.x:g}, {args.y:g}, {args.z:g}) m, {rec['gripper']} gripper: residual {rec['residual_m'] * 1000:.3f} mm "
          f"after {rec['iterations']} iterations")
    for name, value, tau in zip(rec["joints"], rec["theta"], [None, *rec["static_torque_Nm"]]):
        extra = "" if tau is None else f"   static torque {tau:+7.3f} N m"
        print(f"  {name:<14} {value:+.6f} rad ({math.degrees(value):+8.3f} deg){extra}")
    return 0


def _with_avoidance(scenario, params):
    """``[avoidance] mode = manual|automatic``: the planner's front (or only) manoeuvre replaces the waypoints."""
    if scenario.avoidance.mode == "off":
        return scenario
    from dataclasses import replace

    from plir_twin.plan.avoid import OK, avoid

    try:
        man = avoid(scenario, params)[0]
    except PlanningError as exc:
        raise UsageError(f"{scenario.source}: {exc}") from None
    if man.status != OK:
        c = man.collision or {}
        raise UnacceptableResult(f"{scenario.source}: {man.status} ({man.message or 'collision'}"
                         + (f"; {c.get('part')} hits {c.get('obstacle')} at t = {c.get('time_s', 0):.2f} s" if c else "") + ")")
    return replace(scenario, waypoints=man.waypoints, gripper=man.gripper, interval_times=None if scenario.interval_times is None or
                   len(scenario.interval_times) != len(man.waypoints) - 1 else scenario.interval_times)


def _clearance(scenario, params, commanded, simulated=None) -> dict:
    """The JSON ``clearance`` of a manoeuvre (plir_twin.plan.clearance): commanded and, for a rollout, simulated."""
    from plir_twin.plan.clearance import manoeuvre_clearance

    return manoeuvre_clearance(scenario, commanded, simulated, params)


def _unsuccessful(summary: dict) -> int:
    """3 (with the reason on stderr, one line) when the optimiser's result is not acceptable, else 0."""
    o = summary["optimiser"]
    if o["success"]:
        return 0
    print(f"plir: optimisation unsuccessful: {o['reason']}", file=sys.stderr)
    return 3


# ------------------------------------------------------------------ solve
def cmd_solve(args) -> int:
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.solver import solve

    scenario = _with_avoidance(load_scenario(args.scenario), _params(args))
    record = solve(scenario, _params(args))
    summary = record.summary()
    summary["clearance"] = _clearance(scenario, _params(args), record)
    r = summary["limit_ratio"]
    return _emit(args, summary, record, lambda: [
        f"{scenario.name or scenario.source}: {record.gripper} gripper, {len(record.waypoints)} waypoints, ID model",
        f"  interval times {', '.join(f'{v:.3f}' for v in summary['interval_times_s'])} s -> duration {record.duration_s:.3f} s",
        f"  charge J = {record.charge_C:.3f} C (J^P = {record.charge_penalised_C:.3f} C)",
        f"  limit ratios: torque {r['torque']:.3f}, speed {r['speed']:.3f}, current {r['current']:.3f}; binding: {record.binding_limit}",
    ])


# ------------------------------------------------------------------ simulate
def _probability(text: str) -> float:
    v = _finite(text)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text!r}")
    return v


def _nonnegative(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def _hold(text: str) -> float:
    """A hold in seconds, within the bounds of protocol.pre_hold / post_hold."""
    from plir_twin.params import spec

    v = _nonnegative(text)
    top = spec("protocol.pre_hold").maximum
    if v > top:
        raise argparse.ArgumentTypeError(f"must be <= {top:g} s (the bound of protocol.pre_hold and post_hold), got {text!r}")
    return v


def _positive(text: str) -> float:
    v = _finite(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def _count(text: str) -> int:
    try:
        v = int(float(text)) if "e" in text.lower() else int(text)
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if v <= 0 or (("e" in text.lower()) and float(text) != v):
        raise argparse.ArgumentTypeError(f"must be a whole number > 0, got {text!r}")
    return v


def cmd_simulate(args) -> int:
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.logs import LabLog
    from plir_twin.sim.solver import solve

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    p = _params(args)
    scenario = _with_avoidance(load_scenario(args.scenario), p)
    command = solve(scenario, p)
    options = Options(
        seed=args.seed,
        faults=args.faults,
        ideal_sensors=args.sensors == "ideal",
        integrator_off_at_setpoint=args.integrator_off_at_setpoint,
        pre_hold_s=args.pre_hold,
        post_hold_s=args.post_hold,
        limits=args.limits,
    )
    record = simulate(command.command, p, options)
    summary = record.summary()
    summary["id_charge_C"] = command.charge_C
    summary["clearance"] = _clearance(scenario, p, command, record)
    if args.out:
        for path in record.write_outputs(args.out):
            summary.setdefault("files", []).append(str(path))
    if args.log:
        log = LabLog.from_record(record, source="plir-twin closed-loop simulation (not hardware)",
                                 meta={"seed": args.seed, "faults": args.faults, "sensors": args.sensors})
        summary.setdefault("files", []).append(str(log.write(args.log)))
    if args.json:
        print(_dumps(summary, indent=2))
        return 0
    rm = summary["tracking_rmse_rad"]
    print(f"{scenario.name or scenario.source}: {record.gripper} gripper, closed loop (full twin), seed {args.seed}, "
          f"sensors {args.sensors}, faults {args.faults:g}")
    print(f"  trajectory {record.duration_s:.3f} s inside {summary['pre_hold_s']:.1f} s + {summary['post_hold_s']:.1f} s holds")
    print(f"  charge J = {record.charge_C:.3f} C over the trajectory (ID model: {command.charge_C:.3f} C); whole run {summary['charge_run_C']:.3f} C")
    print("  tracking RMSE " + ", ".join(f"{k} {v * 1000:.1f} mrad" for k, v in rm.items()))
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    return 0


def _robust_model(args, scenario):
    """``plir optimise --robust N``: ITO or spacetime over N fixed samples of --dist (plir_twin.optimise.ensemble.RobustEvaluator)."""
    if args.robust is None:
        if args.dist is not None or args.robust_quantile is not None:
            raise UsageError("--dist and --robust-quantile go with --robust N")
        if args.limits != "simulated":
            from plir_twin.sim.closed_loop import Options
            from plir_twin.sim.evaluator import ClosedLoopEvaluator

            return ClosedLoopEvaluator(_params(args), Options(limits=args.limits))
        return args.model
    if args.method not in ("ito", "spacetime") or args.model != "full":
        raise UsageError("--robust needs --method ito or spacetime with --model full (J^P over perturbed closed-loop twins)")
    if args.dist is None:
        raise UsageError("--robust needs --dist FILE (the parameter distribution)")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    from plir_twin.optimise.distribution import read
    from plir_twin.optimise.ensemble import RobustEvaluator

    return RobustEvaluator(read(args.dist), args.robust, args.seed, _params(args), scenario.obstacles, scenario.avoidance.clearance,
                           args.robust_quantile)


def _spacetime(args, scenario):
    """``--method spacetime``: the result (from guarded ITO's result unless ``--start scenario``) and its text lines."""
    from plir_twin.optimise import spacetime

    kw = {"seed": args.seed, "population": args.population, "max_generations": args.generations, "box_m": args.box,
          "workers": args.workers, "restarts": args.restarts, "progress": _bar(quiet=args.json)}
    model = _robust_model(args, scenario)  # the closed loop over --robust N perturbed twins, or args.model
    if args.start == "ito":
        return spacetime.after_ito(scenario, model, _params(args), **kw)[1]
    return spacetime.optimise(scenario, model, _params(args), **kw)


def _spacetime_lines(o: dict, waypoints) -> list[str]:
    ito = f"; ITO's {o['ito']['charge_C']:.3f} C ({'successful' if o['ito']['success'] else 'unsuccessful'})" if o["ito"] else ""
    return [f"  waypoints {'; '.join('(' + ', '.join(f'{v:.3f}' for v in w) + ')' for w in waypoints)} m "
            f"(moved {', '.join(f'{d * 1000:.0f}' for d in o['waypoint_displacements_m'])} mm){ito}",
            f"  {o['generations']} generations of {o['population']} (CMA-ES, seed {o['seed']}), {o['evaluations']} evaluations"]


def _limits_lines(summary: dict) -> list[str]:
    """With ``--limits command``: the command's check gave the penalties; say what the simulation itself showed."""
    if summary.get("limits") != "command":
        return []
    ratios = lambda d: ", ".join(f"{k} {v:.2f}" for k, v in d.items())  # noqa: E731
    return [f"  limits checked on the command (ID model): {ratios(summary['limit_ratio'])}; "
            f"the simulated rollout's own: {ratios(summary['simulated_limit_ratio'])}"]


def _robust_lines(r: dict | None) -> list[str]:
    if not r:
        return []
    return [f"  robust: {r['statistic']} J^P over {r['samples']} perturbed twins (seed {r['seed']}) {r['charge_penalised_C']:.3f} C "
            f"+ clearance penalty {r['clearance_penalty_C']:.3f} C; {r['violating_samples']} violating, {r['unstable_samples']} unstable"]


def cmd_optimise(args) -> int:
    from plir_twin.optimise.intervals import optimise
    from plir_twin.scenario import load as load_scenario

    _check_limits_option(args)
    scenario = _with_avoidance(load_scenario(args.scenario), _params(args))
    if args.method == "spacetime":
        result = _spacetime(args, scenario)
    else:
        result = optimise(scenario, args.method, _robust_model(args, scenario), _params(args), progress=_bar(quiet=args.json))
    summary = result.summary()
    o = summary["optimiser"]
    c = summary["clearance"]
    _emit(args, summary, result.record, lambda: [
        f"{scenario.name or scenario.source}: {args.method.upper()} on the {'ID' if args.model == 'id' else 'closed-loop'} model",
        *(_spacetime_lines(o, summary["waypoints"]) if args.method == "spacetime" else []),
        f"  optimum interval times {', '.join(f'{v:.3f}' for v in summary['interval_times_s'])} s -> duration {summary['duration_s']:.3f} s",
        f"  charge {summary['charge_C']:.3f} C (cost {o['cost_C']:.3f} C, start {o['start_cost_C']:.3f} C); equal intervals "
        f"{o['baseline_charge_C']:.3f} C: {o['charge_reduction'] * 100:.1f}% less",
        *_robust_lines(summary.get("robust")),
        *_limits_lines(summary),
        f"  {o['evaluations']} cost evaluations, {o['iterations']} {'generations' if args.method == 'spacetime' else 'Nelder-Mead iterations'}"
        f", {o['wall_s']:.2f} s",
        *(f"  clearance, {path} path: " + ("no obstacle" if v["distance_m"] is None else
          f"{v['distance_m'] * 1000:.1f} mm ({v['part']} to {v['obstacle']} at {v['time_s']:.2f} s)") for path, v in c.items()),
        f"  {'successful' if o['success'] else 'unsuccessful: ' + o['reason']}",
    ])
    return _unsuccessful(summary)


def _ensemble_input(args, p):
    """The command an ensemble plays (a scenario's, solved as plir simulate does, or a record's) and the obstacles
    and clearance it is checked against (the scenario's; a record's from --scenario)."""
    from plir_twin.scenario import load as load_scenario

    if args.input.endswith(".npz"):

        record = _load_record(args.input)
        scenario = load_scenario(args.scenario) if args.scenario else None
        boxes = scenario.obstacles if scenario else ()
        return record.command, boxes, scenario.avoidance.clearance if scenario else 0.0, record.name or args.input
    if args.scenario:
        raise UsageError("--scenario goes with a RECORD.npz (a scenario file brings its own obstacles)")
    from plir_twin.sim.solver import solve

    scenario = _with_avoidance(load_scenario(args.input), p)
    return solve(scenario, p).command, scenario.obstacles, scenario.avoidance.clearance, scenario.name or args.input


def cmd_ensemble(args) -> int:
    from plir_twin.optimise.distribution import read
    from plir_twin.optimise.ensemble import check_samples, run, text_lines, write_outputs

    check_samples(args.samples)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    _at_least_one(workers=args.workers)
    p = _params(args)
    dist = read(args.dist)
    command, boxes, clearance, name = _ensemble_input(args, p)
    result = run(command, dist, args.samples, args.seed, p, boxes, clearance, workers=args.workers, progress=_bar(quiet=args.json), name=name)
    summary = result.summary()
    if args.out:
        summary["files"] = [str(f) for f in write_outputs(result, args.out, boxes)]
    if args.json:
        print(_dumps(summary, indent=2))
        return 0
    print(f"{name}: {summary['samples']} perturbed twins from {args.dist} (seed {args.seed}; sensors {dist.sensors}, faults "
          f"{dist.faults:g}); {summary['unstable']} unstable; {summary['wall_s']:.1f} s on {summary['workers']} worker(s)")
    for line in text_lines(summary):  # every risk figure, the ranking with its bootstrap intervals, the conclusion
        print(line)
    for path in summary.get("files", []):
        print(f"  wrote {path}")
    print("  (simulated twins, not hardware)")
    return 0


def _at_least_one(**values) -> None:
    """Counts given on the command line (--workers, --chunk, --starts, ...) must be whole numbers >= 1."""
    for name, v in values.items():
        if v is not None and v < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, got {v}")


def _warn(message: str) -> None:
    """A library's warning line (the ``log`` of plir_twin.progress): on stderr, so that --json output stays JSON."""
    print(f"plir: warning: {message}", file=sys.stderr)


def cmd_landscape(args) -> int:
    from plir_twin.optimise.sweep import check_scheduler, run, spec_from
    from plir_twin.scenario import load as load_scenario

    _at_least_one(workers=args.workers, chunk=args.chunk, max_points=args.max_points)
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    _check_limits_option(args)
    if args.sensors != "ideal" and args.model != "full":
        raise UsageError("--sensors lab goes with --model full (the ID model has no sensors)")
    scenario = load_scenario(args.scenario)
    spec = spec_from(scenario, args.method, args.model, args.grid, _params(args), args.limits, args.sensors)
    from plir_twin.viz.plots import read_trace, write_landscape_figure

    trace = read_trace(args.trace, spec.method, spec.n_vars) if args.trace else None  # before the sweep: a bad file fails at once
    out = Path(args.out) if args.out else Path("renders") / "landscape" / f"{Path(args.scenario).stem}_{args.method}_{args.model}"
    result = run(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, chunk=args.chunk, progress=_bar(quiet=args.json),
                 max_points=args.max_points, log=_warn)
    figure, result["figure_note"] = write_landscape_figure(result, out / "landscape.png", trace)
    result["files"] = [str(out / "landscape.json"), str(out / "checkpoint.jsonl")] + ([str(figure)] if figure else [])
    if args.json:
        print(_dumps(result))
        return 0
    g = result["global_min"]
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{result['workers']} local worker(s)"
    print(f"{result['scenario']}: {args.method.upper()} landscape on the {'ID' if args.model == 'id' else 'closed-loop'} model, "
          f"{len(result['points'])} points ({result['computed']} computed, {result['reused']} from the checkpoint) on {where}")
    print(f"  global minimum: r = {', '.join(f'{v:.3f}' for v in g['r'])} s, J = {g['charge_C']:.3f} C (cost {g['cost_C']:.3f} C)")
    if result["rate_points_per_s"]:
        print(f"  {result['rate_points_per_s']:.1f} points/s over {result['wall_s']:.1f} s")
    for f in result["files"]:
        print(f"  {f}")
    if result["figure_note"]:
        print(f"  {result['figure_note']}")
    return 0


def cmd_avoid(args) -> int:
    from plir_twin.plan.avoid import run_cli_summary
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.evaluator import evaluator

    scenario = load_scenario(args.scenario)
    p = _params(args)
    summary = run_cli_summary(scenario, p, evaluator("full", p) if args.model == "full" else None)
    status = _avoid_status(summary)
    if args.json:
        print(_dumps(summary, indent=2))
        return status
    for m in summary["manoeuvres"]:
        print(f"{m['gripper']} gripper: {m['status']} after {m['replans']} re-plan(s); waypoints "
              + ", ".join(f"({', '.join(f'{v:.2f}' for v in w)})" for w in m["waypoints"]))
        if m["path_length_m"] is not None:
            print(f"  path {m['path_length_m']:.3f} m (A* {m['astar_length_m']:.3f} m), planned in {m['plan_s'] * 1000:.0f} ms")
        if m["duration_s"] is not None:
            print(f"  trajectory {m['duration_s']:.2f} s, J = {m['charge_C']:.2f} C")
        for path, v in (m["clearance"] or {}).items():
            if v["distance_m"] is not None:
                print(f"  clearance, {path} path: {v['distance_m'] * 1000:.1f} mm ({v['part']} to {v['obstacle']} at {v['time_s']:.2f} s)")
        if m["collision"]:
            c = m["collision"]
            print(f"  collision at t = {c['time_s']:.2f} s: {c['part']} with {c['obstacle']} ({c['path']} path)")
        if m["message"]:
            print(f"  {m['message']}")
    return status


def _avoid_status(summary: dict) -> int:
    """3 (with the reason on stderr) when a manoeuvre needs operator assistance or has no admissible path."""
    bad = [m for m in summary["manoeuvres"] if m["status"] != "ok"]
    if not bad:
        return 0
    m = bad[0]
    print(f"plir: {m['gripper']} gripper: {m['status']}" + (f": {m['message']}" if m["message"] else ""), file=sys.stderr)
    return 3


def cmd_bench(args) -> int:
    from plir_twin.apps.bench import format_report, run

    result = run(repeats=args.repeats)
    print(_dumps(result, indent=2) if args.json else format_report(result))
    return 0


# ------------------------------------------------------------------ demo
def cmd_demo(args) -> int:
    from plir_twin.viz.render import select_backend

    t0 = time.perf_counter()
    backend = select_backend()
    from plir_twin.apps.demo import run

    print(f"plir demo: rendering with {backend}; outputs in {args.out}/")
    metrics = run(Path(args.out), _params(args), log=print, progress=_bar())
    print(f"done in {time.perf_counter() - t0:.1f} s:")
    for m in metrics["manoeuvres"]:
        print(f"  {m['gripper']} gripper: r = {', '.join(f'{v:.2f}' for v in m['interval_times_s'])} s, {m['duration_s']:.2f} s; "
              f"J = {m['charge_simulated_C']:.2f} C simulated, {m['charge_actual_C']:.2f} C actual (lab stand-in, not hardware)")
    for f in metrics["files"]:
        print(f"  {f}")
    return 0


def cmd_reproduce(args) -> int:
    from plir_twin.viz.render import select_backend

    select_backend()
    from plir_twin.apps.reproduce import CASES, run, unacceptable

    names = list(CASES) if args.name == "all" else [args.name]
    if args.name != "all" and args.name not in CASES:
        raise UsageError(f"unknown reproduction {args.name!r} (one of {', '.join(CASES)}, all)")
    if args.actual and len(names) > 1:
        raise UsageError("--actual takes the log of one manoeuvre: name one reproduction")
    failed = []
    for name in names:
        m = run(name, Path(args.out_root) / name, _params(args), actual=args.actual, log=print, progress=_bar())
        print(f"{name}: {m['wall_s']:.1f} s; report {Path(args.out_root) / name / 'report.md'}")
        failed.append(unacceptable(name, m))
    if any(failed):  # every output written; a result that is not acceptable: status 3
        raise UnacceptableResult("; ".join(f for f in failed if f))
    return 0


def cmd_render(args) -> int:
    from plir_twin.viz.render import select_backend

    select_backend()
    from plir_twin.scenario import load as load_scenario
    from plir_twin.viz.render import render_video

    record = _load_record(args.record)
    scenario = load_scenario(args.scenario) if args.scenario else None
    obstacles = scenario.obstacles if scenario else ()
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size must be WIDTHxHEIGHT, got {args.size!r}") from None
    if width <= 0 or height <= 0 or args.fps <= 0:
        raise UsageError(f"--size and --fps must be positive, got {args.size!r} at {args.fps} fps")
    path = render_video(record, args.out, _params(args), obstacles, args.camera, fps=args.fps, width=width, height=height,
                        title=record.name, note=f"{'simulated: the twin' if record.model != 'actual' else 'actual'} ({record.model} model)",
                        progress=_bar(), jumper=scenario.jumper if scenario else None)
    print(f"wrote {path}")
    return 0


def cmd_view(args) -> int:
    from plir_twin.apps.view import run

    if args.speed <= 0:
        raise UsageError(f"--speed must be > 0, got {args.speed:g}")
    frames = run(args.source, _params(args), args.camera, loop=not args.once, speed=args.speed, scenario=args.scenario)
    print(f"plir view: {frames} frames shown")
    return 0


# ------------------------------------------------------------------ parser
def _assignments(items, kind: str, parse) -> dict:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise UsageError(f"--{kind} expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = parse(value)
        except (ValueError, argparse.ArgumentTypeError):
            raise UsageError(f"--{kind} {item!r}: not a valid value") from None
    return out


def _bound(text: str):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise ValueError(text)
    return (_finite(lo), _finite(hi))


#: plir_twin.identify.fit.SOLVERS (not imported here: the parser must not import numpy or MuJoCo)
IDENTIFY_SOLVERS = ("least_squares", "pattern")
IDENTIFY_DEFAULT_SOLVER = "pattern"  # plir_twin.identify.fit.DEFAULT_SOLVER


def _identify_base(args):
    """The parameters a fit starts from: the global ``--params`` overlay, then ``--base`` over it. A ``--params``
    that names parameters instead of a file is the old spelling of ``--fit``: said so in one line."""
    from plir_twin.params import NAMES, load

    given = getattr(args, "params", None)
    if given and not Path(given).exists() and all(n.strip() in NAMES for n in given.split(",") if n.strip()):
        raise UsageError(f"--params takes a parameter overlay FILE, and {given!r} is no file: name the parameters to fit with "
                         f"--fit {given}")
    base = load(given)
    return base.with_overlay(args.base) if args.base else base


def _identify_figures(args, logs, best, base, out: Path) -> list:
    """Measured vs simulated before and after the fit, one figure per log."""
    from plir_twin.identify.fit import fit_figure, simulated_signals
    from plir_twin.viz.plots import save_figure

    note = "logs: " + "; ".join(sorted({lg.source for lg in logs}))
    before = simulated_signals(logs, base.replace(best.start), args.sensors, args.integrator_off_at_setpoint, args.replay_spikes)
    after = simulated_signals(logs, base.replace(best.estimates), args.sensors, args.integrator_off_at_setpoint, args.replay_spikes)
    return [save_figure(fit_figure(lg, b, a, f"identification fit: {Path(args.logs[k]).name}", note), out / f"fit_{k}_{Path(args.logs[k]).stem}.png")
            for k, (lg, b, a) in enumerate(zip(logs, before, after))]


def cmd_identify(args) -> int:
    from plir_twin.identify.fit import identify_multistart, report_markdown
    from plir_twin.io import write_json_atomic, write_text_atomic
    from plir_twin.sim.logs import read as read_log

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    _at_least_one(starts=args.starts, workers=args.workers, max_iterations=args.max_iterations)
    if args.scheduler is not None:
        from plir_twin.optimise.sweep import check_scheduler

        check_scheduler(args.scheduler)
    names = [n for n in (args.fit or "").split(",") if n.strip()]
    start = _assignments(args.start, "start", _finite)
    bounds = _assignments(args.bounds, "bounds", _bound)
    base = _identify_base(args)
    logs = [read_log(path) for path in args.logs]
    best, runs = identify_multistart(
        logs, names, starts=args.starts, seed=args.seed, workers=args.workers, scheduler=args.scheduler, base=base,
        start=start, bounds=bounds, sensors=args.sensors, current_cutoff_hz=args.cutoff or None,
        integrator_off_at_setpoint=args.integrator_off_at_setpoint, max_iterations=args.max_iterations,
        log_names=[str(p) for p in args.logs], replay_spikes_A=args.replay_spikes, progress=_bar(quiet=args.json), solver=args.solver,
    )
    doc = best.to_json()
    doc["overlay_files"] = [f for f in (getattr(args, "params", None), args.base) if f]
    doc["starts"] = [{"start": r.start, "estimates": r.estimates, "cost": r.cost} for r in runs]
    out = Path(args.out)
    model = getattr(args, "params", None)  # the model's overlay is kept in identified.toml, --base (the test's settings) is not
    carry = [n for n, src in best.base_sources.items() if model and src == str(model)]
    files = [write_text_atomic(out / "identified.toml", best.overlay("Overlay for --params, written by plir identify"
                                                                      + "".join(f" (started from {f})" for f in doc["overlay_files"]), carry))]
    files += _identify_figures(args, logs, best, base, out)
    note = "logs: " + "; ".join(sorted({lg.source for lg in logs}))
    files.append(write_text_atomic(out / "report.md", report_markdown(best) + f"\nData: {note}\n"))
    doc["files"] = [str(f) for f in files]
    files.append(write_json_atomic(out / "identification.json", doc))
    for warning in best.warnings:  # once everything is written: a failure above stays one line on stderr
        print(f"plir: warning: {warning}", file=sys.stderr)
    if args.json:
        print(_dumps(doc, indent=2))
        return 0
    print(f"identified {len(best.names)} parameters from {len(logs)} logs ({best.solver}): {best.rollouts} rollouts, {best.wall_s:.1f} s")
    for n in best.names:
        lo, hi = best.ci95[n]
        flag = "" if best.identifiable[n] else f"  NOT IDENTIFIABLE: {best.notes[n]}"
        print(f"  {n} = {best.estimates[n]:.6g}  (start {best.start[n]:.6g}; 95% [{lo:.6g}, {hi:.6g}]){flag}")
    print("  residual RMS " + ", ".join(f"{k} {v:.3g}" for k, v in best.residual_rms.items()))
    for f in files:
        print(f"  wrote {f}")
    return 0


def _add_model_parser(sub, common: argparse.ArgumentParser) -> None:
    """``plir model`` and its ``info`` subcommand."""
    model = sub.add_parser("model", help="model information", parents=[common])
    msub = model.add_subparsers(dest="model_command", metavar="SUBCOMMAND", parser_class=_Parser)
    info = msub.add_parser("info", help="joints, actuators, masses, limits, supply voltage", parents=[common])
    info.add_argument("--gripper", choices=("front", "rear"), default="front", help="detached gripper (default front)")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=cmd_model_info)
    exp = msub.add_parser("export", help="self-contained robot and scene MJCF for any parameters (defaults, --params overlay, identified.toml)",
                          parents=[common])
    exp.add_argument("--gripper", choices=("front", "rear"), default="front", help="detached gripper (default front)")
    exp.add_argument("--out", required=True, metavar="DIR", help="output folder (robot and scene XML, overlay.toml, README.md)")
    exp.add_argument("--json", action="store_true", help="machine-readable output")
    exp.set_defaults(func=cmd_model_export)


def _add_ik_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir ik`` subcommand."""
    ik = sub.add_parser("ik", help="inverse kinematics of one target", parents=[common])
    ik.add_argument("x", type=_finite, help="target x (m, up)")
    ik.add_argument("y", type=_finite, help="target y (m, lateral)")
    ik.add_argument("z", type=_finite, help="target z (m, along the line)")
    ik.add_argument("--gripper", choices=("front", "rear"), default="front", help="detached gripper (default front)")
    ik.add_argument("--json", action="store_true", help="machine-readable output")
    ik.set_defaults(func=cmd_ik)


def _limits_parser(rollouts: bool) -> argparse.ArgumentParser:
    """The work limits of plir_twin.budget as options (``rollouts``: also the closed loop's steps and frames)."""
    from plir_twin.budget import DEFAULT

    lim = argparse.ArgumentParser(add_help=False)
    group = lim.add_argument_group("work limits (checked before the work starts; a run that would exceed one exits 2)")
    group.add_argument("--max-duration", type=_positive, metavar="S", dest="max_duration",
                       help=f"longest trajectory solved or time-scaled, holds excluded (default {DEFAULT.trajectory_s:g} s)")
    if rollouts:
        group.add_argument("--max-steps", type=_count, metavar="N", dest="max_steps",
                           help=f"most physics steps of one closed-loop rollout, holds included (default {DEFAULT.steps:.0e})")
        group.add_argument("--max-frames", type=_count, metavar="N", dest="max_frames",
                           help=f"most controller frames of one rollout, holds included (default {DEFAULT.frames:.0e})")
    return lim


LIMITS_HELP = ("which limit check gives the closed loop's limit ratios and J^P penalties: 'simulated' (default: its own "
               "simulated torque, speed and currents) or 'command' (the ID model's check of the command, the dissertation's "
               "flow for its Simulink ITO, Sections 5.1.2.3-5.1.2.5; the charge is still the closed loop's)")


def _add_limits_option(parser) -> None:
    parser.add_argument("--limits", choices=("simulated", "command"), default="simulated", help=LIMITS_HELP)


def _check_limits_option(args) -> None:
    if args.limits != "simulated" and args.model != "full":
        raise UsageError("--limits command goes with --model full (the ID model checks the command anyway)")
    if args.limits != "simulated" and getattr(args, "robust", None) is not None:
        raise UsageError("--limits command goes with the nominal twin: --robust judges every sample on its simulated limits")


def _add_solve_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir solve`` subcommand."""
    solve = sub.add_parser("solve", help="solve a scenario: IK, B-spline, ID model, time scaling, charge", parents=[common, _limits_parser(False)])
    solve.add_argument("scenario", help="scenario file (TOML)")
    solve.add_argument("--model", choices=("id",), default="id", help="model (default id)")
    solve.add_argument("--json", action="store_true", help="machine-readable output")
    solve.add_argument("--out", metavar="DIR", help="write record.npz, summary.json and command.csv here")
    solve.set_defaults(func=cmd_solve)


def _add_simulate_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir simulate`` subcommand."""
    sim = sub.add_parser("simulate", help="closed-loop simulation of a scenario on the full twin", parents=[common, _limits_parser(True)])
    sim.add_argument("scenario", help="scenario file (TOML)")
    sim.add_argument("--model", choices=("full",), default="full", help="model (default full: the closed-loop twin)")
    sim.add_argument("--seed", type=int, default=0, help="seed of sensor noise and faults (default 0)")
    sim.add_argument("--faults", type=_probability, default=0.0, metavar="P", help="probability of a dropped command packet per frame")
    sim.add_argument("--sensors", choices=("ideal", "lab"), default="ideal", help="ideal, or the lab's ADCs with noise (sensors.*; default ideal)")
    sim.add_argument("--integrator-off-at-setpoint", action="store_true", help="Section 6.1.1's improvement: stop integrating once the held set-point is met")
    _add_limits_option(sim)
    sim.add_argument("--pre-hold", type=_hold, metavar="S", help="seconds the initial angles are commanded first, 0..60 (default protocol.pre_hold)")
    sim.add_argument("--post-hold", type=_hold, metavar="S", help="seconds the final angles are held after, 0..60 (default protocol.post_hold)")
    sim.add_argument("--json", action="store_true", help="machine-readable output")
    sim.add_argument("--out", metavar="DIR", help="write record.npz, summary.json and command.csv here")
    sim.add_argument("--log", metavar="FILE.csv", help="write a lab log (the CSV format of plir_twin.sim.logs)")
    sim.set_defaults(func=cmd_simulate)


def _add_optimise_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir optimise`` subcommand."""
    opt = sub.add_parser("optimise", help="TRO or ITO with Nelder-Mead (Chapter 4) on the ID or closed-loop model", parents=[common, _limits_parser(True)])
    opt.add_argument("scenario", help="scenario file (TOML)")
    opt.add_argument("--method", choices=("tro", "ito", "spacetime"), default="ito",
                     help="time ratio or interval time optimisation, or spacetime: waypoints and times with CMA-ES (default ito)")
    opt.add_argument("--model", choices=("id", "full"), default="id", help="ID model or closed-loop twin (default id)")
    _add_limits_option(opt)
    st = opt.add_argument_group("spacetime (plir_twin.optimise.spacetime)")
    opt.add_argument("--seed", type=_seed, default=0, help="seed of spacetime's CMA-ES draws and of the --robust samples (default 0)")
    st.add_argument("--population", type=_count, help="CMA-ES population, >= 4 (default 4 + 3 ln d)")
    st.add_argument("--generations", type=_count, default=120, help="most generations, restarts included (default 120)")
    st.add_argument("--restarts", type=_seed, default=2, metavar="N",
                    help="CMA-ES restarts from the best point, the population doubled each time (IPOP; default 2, 0: none)")
    st.add_argument("--box", type=_positive, default=0.1, metavar="M", help="+- box round each intermediate waypoint per axis (default 0.1 m)")
    st.add_argument("--start", choices=("ito", "scenario"), default="ito",
                    help="start from guarded ITO's result (default) or the scenario's waypoints and times")
    st.add_argument("--workers", type=_count, metavar="N", help="processes computing a generation's points on the ID model "
                    "(default: the idle cores; the result is the same with any number)")
    opt.add_argument("--json", action="store_true", help="machine-readable output")
    opt.add_argument("--out", metavar="DIR", help="write the optimum's record.npz, summary.json and command.csv here (also when unsuccessful)")
    opt.add_argument("--robust", type=int, metavar="N", help="ITO or spacetime on the mean (or --robust-quantile) of J^P over N fixed perturbed twins "
                     "drawn from --dist, the clearance required on every one (plir_twin.optimise.ensemble)")
    opt.add_argument("--dist", metavar="FILE", help="parameter distribution (TOML, or identified.toml) for --robust")
    opt.add_argument("--robust-quantile", type=_probability, metavar="Q", help="optimise this quantile of J^P instead of the mean")
    opt.set_defaults(func=cmd_optimise)


def _add_ensemble_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir ensemble`` subcommand."""
    ens = sub.add_parser("ensemble", help="N perturbed closed-loop twins of one command: charge, limit, collision and clearance statistics",
                         parents=[common, _limits_parser(True)])
    ens.add_argument("input", metavar="SCENARIO|RECORD", help="scenario file (TOML) or record.npz from plir solve/simulate/optimise --out")
    ens.add_argument("--dist", required=True, metavar="FILE", help="parameter distribution (TOML; identified.toml is accepted)")
    ens.add_argument("--samples", type=int, required=True, metavar="N", help="number of perturbed twins (>= 2)")
    ens.add_argument("--seed", type=int, default=0, help="seed of the samples (default 0; the same seed draws the same samples)")
    ens.add_argument("--scenario", metavar="FILE", help="for a RECORD: the scenario whose obstacles and clearance it is checked against")
    ens.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    ens.add_argument("--json", action="store_true", help="machine-readable output")
    ens.add_argument("--out", metavar="DIR", help="write ensemble.json, samples.csv and the figures here")
    ens.set_defaults(func=cmd_ensemble)


def _add_landscape_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir landscape`` subcommand."""
    land = sub.add_parser("landscape", help="enumerated cost landscape (Sections 4.1.1, 4.2.1), checkpointed, local or Dask", parents=[common])
    land.add_argument("scenario", help="scenario file (TOML)")
    land.add_argument("--method", choices=("tro", "ito"), default="ito", help="TRO (J over r'_0) or ITO (J^P over r) (default ito)")
    land.add_argument("--model", choices=("id", "full"), default="id", help="ID model or closed-loop twin (default id)")
    _add_limits_option(land)
    land.add_argument("--sensors", choices=("ideal", "lab"), default="ideal",
                      help="the closed loop's sensors: ideal, or the lab's ADCs with noise (sensors.*, seed 0, no dropped packets; "
                           "the dissertation's Simulink model had sensor noise and quantisation, Section 5.3.2) (default ideal)")
    land.add_argument("--grid", metavar="START:STOP:STEP", help="seconds, stop included (default: the dissertation's grid)")
    where = land.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler, e.g. tcp://10.0.0.5:8786")
    land.add_argument("--resume", action="store_true", help="finish the sweep whose checkpoint is in the output folder")
    land.add_argument("--out", metavar="DIR", help="output folder (default renders/landscape/SCENARIO_METHOD_MODEL)")
    land.add_argument("--chunk", type=int, help=argparse.SUPPRESS)
    land.add_argument("--max-points", type=int, default=MAX_GRID_POINTS, metavar="N",
                      help=f"refuse a grid of more than N points (default {MAX_GRID_POINTS:,}; the count is checked before anything runs)")
    land.add_argument("--trace", metavar="FILE.json", help="Nelder-Mead evaluations to draw on the figure (plir optimise --json output)")
    land.add_argument("--json", action="store_true", help="machine-readable output")
    land.set_defaults(func=cmd_landscape)


def _add_avoid_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir avoid`` subcommand."""
    av = sub.add_parser("avoid", help="obstacle avoidance: Lazy Theta* waypoints, FCL collision checks, re-planning", parents=[common])
    av.add_argument("scenario", help="scenario file with [avoidance] mode = manual or automatic and [[obstacle]] boxes")
    av.add_argument("--model", choices=("id", "full"), default="id", help="check the commanded path (id) or also the simulated one (full)")
    av.add_argument("--json", action="store_true", help="machine-readable output")
    av.set_defaults(func=cmd_avoid)


def _add_bench_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir bench`` subcommand."""
    bench = sub.add_parser("bench", help="benchmarks: rollout overhead, batch speed-up, ID vs closed loop", parents=[common])
    bench.add_argument("--json", action="store_true", help="machine-readable output")
    bench.add_argument("--repeats", type=int, default=3, help="repeats per figure (best is kept)")
    bench.set_defaults(func=cmd_bench)


def _add_reproduce_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir reproduce`` subcommand."""
    rep = sub.add_parser("reproduce", help="Chapter 6 lab-test reproductions: clamp_full, clamp_id, jumper, all", parents=[common])
    rep.add_argument("name", help="clamp_full, clamp_id, jumper or all")
    rep.add_argument("--actual", metavar="LOG.csv", help="a real lab log to use as the actual curves (default: the lab stand-in)")
    rep.add_argument("--out-root", default="renders", help="outputs go to OUT_ROOT/NAME/ (default renders)")
    rep.set_defaults(func=cmd_reproduce)


def _add_render_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir render`` subcommand."""
    ren = sub.add_parser("render", help="off-screen video of a saved record (record.npz)", parents=[common])
    ren.add_argument("record", help="record.npz from plir solve/simulate/optimise --out")
    ren.add_argument("--scenario", help="scenario file whose obstacles (and [scene.jumper]) are drawn")
    ren.add_argument("--camera", choices=("side", "oblique", "follow", "top"), default="side",
                     help="camera: side (along the line), oblique, follow (tracks the moving gripper), or top (above the line, looking down); default side")
    ren.add_argument("--fps", type=int, default=30, help="frames per second of the video (default 30)")
    ren.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (default 640x480)")
    ren.add_argument("--out", default="renders/video.mp4", help="output MP4 (default renders/video.mp4)")
    ren.set_defaults(func=cmd_render)


def _add_view_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir view`` subcommand."""
    view = sub.add_parser("view", help="replay a record (or a simulated scenario) in real time in MuJoCo's viewer (needs a display)",
                          parents=[common])
    view.add_argument("source", metavar="RECORD.npz|SCENARIO", help="record.npz from plir solve/simulate/optimise --out, or a scenario file "
                      "(solved and simulated on the closed-loop twin first)")
    view.add_argument("--scenario", help="scenario file whose obstacles are drawn (with a record)")
    view.add_argument("--camera", choices=("side", "oblique", "follow", "top"), default="side",
                      help="the scene's fixed camera the viewer starts on (default side: the line horizontal; Esc frees it)")
    view.add_argument("--speed", type=_finite, default=1.0, help="playback speed, 1 = real time (default 1)")
    view.add_argument("--once", action="store_true", help="play once and close (default: loop until the window is closed)")
    view.set_defaults(func=cmd_view)


def _add_identify_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir identify`` subcommand (``--params FILE``: the overlay the fit starts from, as for every command)."""
    idf = sub.add_parser("identify", help="fit twin parameters to lab logs (least squares on batched closed-loop rollouts)", parents=[common])
    idf.add_argument("logs", nargs="+", metavar="LOG.csv", help="lab logs (plir_twin.sim.logs format)")
    idf.add_argument("--fit", required=True, metavar="NAME[,NAME...]", help="parameters to fit, e.g. rear_arm.static_friction,core.backlash")
    idf.add_argument("--base", metavar="FILE", help="an overlay applied over --params for the fit only, e.g. the break-away test's "
                     "controller (identified.toml keeps --params' values, names --base's)")
    idf.add_argument("--solver", choices=IDENTIFY_SOLVERS, default=IDENTIFY_DEFAULT_SOLVER,
                     help=f"least_squares (scipy's trust-region reflective, soft-L1) or pattern (batched compass search); default {IDENTIFY_DEFAULT_SOLVER}")
    idf.add_argument("--start", action="append", metavar="NAME=VALUE", help="start value of a parameter (repeatable)")
    idf.add_argument("--bounds", action="append", metavar="NAME=LOW:HIGH", help="bounds of a parameter (repeatable; default start/10 .. 10 start)")
    idf.add_argument("--sensors", choices=("ideal", "lab"), default="ideal", help="sensor model in the simulated loop (default ideal)")
    idf.add_argument("--cutoff", type=_nonnegative, default=2.0, metavar="HZ", help="low-pass of the currents before comparison (0: none; default 2 Hz)")
    idf.add_argument("--integrator-off-at-setpoint", action="store_true", help="the logs were recorded with Section 6.1.1's integrator switch-off")
    idf.add_argument("--replay-spikes", type=_nonnegative, metavar="A", default=None,
                     help="replay the logs' one-frame current spikes above A amperes (dropped packets) into the simulated loop; "
                          "for logs of a soft loop such as the break-away test (plir_twin.identify.manoeuvres), not the Table A.3 loops")
    idf.add_argument("--max-iterations", type=int, default=30, metavar="N",
                     help="per start, at most N iterations: Jacobians (least_squares) or search steps (pattern) (default 30)")
    idf.add_argument("--starts", type=int, default=1, metavar="N", help="multi-start: N fits from the start and N-1 random starts (default 1)")
    idf.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    idf.add_argument("--workers", type=int, default=None, metavar="N", help="local worker processes for multi-start")
    idf.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler for multi-start (e.g. tcp://host:8786)")
    idf.add_argument("--json", action="store_true", help="print the result as JSON")
    idf.add_argument("--out", default="renders/identify", help="output folder (default renders/identify)")
    idf.set_defaults(func=cmd_identify)


def _add_demo_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir demo`` subcommand."""
    demo = sub.add_parser("demo", help="the main job: the automatic clamp pass (front and rear) planned, optimised, simulated, rendered, reported",
                          parents=[common])
    demo.add_argument("--out", default="renders/demo", help="output folder (default renders/demo)")
    demo.set_defaults(func=cmd_demo)


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(add_help=False)
    top.add_argument("--params", metavar="FILE", help="parameter overlay file (TOML) applied to the model")
    # Subcommands accept --params too; SUPPRESS keeps a value given before the subcommand.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params", metavar="FILE", default=argparse.SUPPRESS, help="parameter overlay file (TOML) applied to the model")
    ap = _Parser(prog="plir", description="MuJoCo digital twin of the power line inspection robot (Rowell 2012).", parents=[top])
    ap.add_argument("--version", action="version", version="plir-twin 0.1.0")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_model_parser(sub, common)
    _add_ik_parser(sub, common)
    _add_solve_parser(sub, common)
    _add_simulate_parser(sub, common)
    _add_optimise_parser(sub, common)
    _add_ensemble_parser(sub, common)
    _add_landscape_parser(sub, common)
    _add_avoid_parser(sub, common)
    _add_bench_parser(sub, common)
    _add_reproduce_parser(sub, common)
    _add_render_parser(sub, common)
    _add_view_parser(sub, common)
    _add_identify_parser(sub, common)
    _add_demo_parser(sub, common)
    return ap


#: Exit status after the reader of standard output went away (``plir ... | head``): 128 + SIGPIPE, what a shell
#: reports for a program a closed pipe ended, and nothing on stderr.
EXIT_CLOSED_PIPE = 141


def _stdout_closed() -> bool:
    """Whether standard output is a pipe whose reader has gone (poll says POLLERR on its write end)."""
    try:
        import select

        fd = sys.stdout.fileno()
        poller = select.poll()
        poller.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no select.poll, or stdout is no file: it was stdout that broke
        return True


def _silence_stdout() -> None:
    """Point the standard output's descriptor at /dev/null, so that the interpreter's flush at exit (of what is
    still buffered for the closed pipe) succeeds instead of printing "Exception ignored ... BrokenPipeError"."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (AttributeError, OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):
            if getattr(args, "command", None) == "model":
                raise UsageError("missing subcommand: 'plir model info'")
            parser.print_help()
            return 2
        from plir_twin import budget

        with budget.raised(trajectory_s=getattr(args, "max_duration", None), steps=getattr(args, "max_steps", None),
                           frames=getattr(args, "max_frames", None)):
            status = args.func(args)
        sys.stdout.flush()  # here, where a closed pipe can still be told apart, not at exit
        return status
    except BrokenPipeError as exc:
        if _stdout_closed():  # the reader of our output went away (| head): end quietly, like any Unix tool
            _silence_stdout()
            return EXIT_CLOSED_PIPE
        print(f"plir: error: {exc.filename + ': ' if exc.filename else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except UnacceptableResult as exc:  # a result, not an error of the input: status 3
        print(f"plir: {exc}", file=sys.stderr)
        return exc.exit_status
    except PlirError as exc:
        print(f"plir: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print("plir: error: out of memory: the work asked for does not fit in this machine (see the work limits in 'plir COMMAND --help')",
              file=sys.stderr)
        return 2
    except OSError as exc:  # a file the library did not name (its writers raise OutputError): the path and the reason
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f)
        print(f"plir: error: {where + ': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("plir: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
