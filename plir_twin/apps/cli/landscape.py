"""``plir landscape``: enumerated, checkpointed cost landscapes (Sections 4.1.1, 4.2.1), local or Dask."""

from __future__ import annotations

import argparse
from pathlib import Path

from plir_twin.apps.cli.common import bar, dumps, params_of, warn
from plir_twin.apps.cli.options import add_limits_option, at_least_one, check_limits_option
from plir_twin.choices import Method, Model, Sensors, values
from plir_twin.exceptions import UsageError

#: plir_twin.optimise.sweep.MAX_POINTS (not imported here: the parser must not import numpy or MuJoCo)
MAX_GRID_POINTS = 100_000


def cmd_landscape(args) -> int:
    from plir_twin.optimise.sweep import check_scheduler, run, spec_from
    from plir_twin.scenario import load as load_scenario

    at_least_one(workers=args.workers, chunk=args.chunk, max_points=args.max_points)
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    check_limits_option(args)
    if args.sensors != Sensors.IDEAL and args.model != Model.FULL:
        raise UsageError("--sensors lab goes with --model full (the ID model has no sensors)")
    scenario = load_scenario(args.scenario)
    spec = spec_from(scenario, args.method, args.model, args.grid, params_of(args), args.limits, args.sensors)
    from plir_twin.viz.plots import read_trace, write_landscape_figure

    trace = read_trace(args.trace, spec.method, spec.n_vars) if args.trace else None  # before the sweep: a bad file fails at once
    out = Path(args.out) if args.out else Path("renders") / "landscape" / f"{Path(args.scenario).stem}_{args.method}_{args.model}"
    result = run(spec, out, workers=args.workers, scheduler=args.scheduler, resume=args.resume, chunk=args.chunk, progress=bar(quiet=args.json),
                 max_points=args.max_points, log=warn)
    figure, result["figure_note"] = write_landscape_figure(result, out / "landscape.png", trace)
    result["files"] = [str(out / "landscape.json"), str(out / "checkpoint.jsonl")] + ([str(figure)] if figure else [])
    if args.json:
        print(dumps(result))
        return 0
    g = result["global_min"]
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{result['workers']} local worker(s)"
    print(f"{result['scenario']}: {args.method.upper()} landscape on the {'ID' if args.model == Model.ID else 'closed-loop'} model, "
          f"{len(result['points'])} points ({result['computed']} computed, {result['reused']} from the checkpoint) on {where}")
    print(f"  global minimum: r = {', '.join(f'{v:.3f}' for v in g['r'])} s, J = {g['charge_C']:.3f} C (cost {g['cost_C']:.3f} C)")
    if result["rate_points_per_s"]:
        print(f"  {result['rate_points_per_s']:.1f} points/s over {result['wall_s']:.1f} s")
    for f in result["files"]:
        print(f"  {f}")
    if result["figure_note"]:
        print(f"  {result['figure_note']}")
    return 0


def add_landscape_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir landscape`` subcommand."""
    land = sub.add_parser("landscape", help="enumerated cost landscape (Sections 4.1.1, 4.2.1), checkpointed, local or Dask", parents=[common])
    land.add_argument("scenario", help="scenario file (TOML)")
    land.add_argument("--method", choices=values(Method, Method.interval()), default=Method.ITO.value,
                      help="TRO (J over r'_0) or ITO (J^P over r) (default ito)")
    land.add_argument("--model", choices=values(Model), default=Model.ID.value, help="ID model or closed-loop twin (default id)")
    add_limits_option(land)
    land.add_argument("--sensors", choices=values(Sensors), default=Sensors.IDEAL.value,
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
