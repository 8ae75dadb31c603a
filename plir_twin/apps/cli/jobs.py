"""The application commands: ``plir bench``, ``plir demo`` (the main job) and ``plir reproduce`` (Chapter 6)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from plir_twin.apps.cli.common import bar, dumps, params_of
from plir_twin.exceptions import UnacceptableResult, UsageError


def cmd_bench(args) -> int:
    from plir_twin.apps.bench import format_report, run

    result = run(repeats=args.repeats)
    print(dumps(result, indent=2) if args.json else format_report(result))
    return 0


def cmd_demo(args) -> int:
    from plir_twin.viz.render import select_backend

    t0 = time.perf_counter()
    backend = select_backend()
    from plir_twin.apps.demo import run

    print(f"plir demo: rendering with {backend}; outputs in {args.out}/")
    metrics = run(Path(args.out), params_of(args), log=print, progress=bar())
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
        m = run(name, Path(args.out_root) / name, params_of(args), actual=args.actual, log=print, progress=bar())
        print(f"{name}: {m['wall_s']:.1f} s; report {Path(args.out_root) / name / 'report.md'}")
        failed.append(unacceptable(name, m))
    if any(failed):  # every output written; a result that is not acceptable: status 3
        raise UnacceptableResult("; ".join(f for f in failed if f))
    return 0


def add_bench_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir bench`` subcommand."""
    bench = sub.add_parser("bench", help="benchmarks: rollout overhead, batch speed-up, ID vs closed loop", parents=[common])
    bench.add_argument("--json", action="store_true", help="machine-readable output")
    bench.add_argument("--repeats", type=int, default=3, help="repeats per figure (best is kept)")
    bench.set_defaults(func=cmd_bench)


def add_reproduce_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir reproduce`` subcommand."""
    rep = sub.add_parser("reproduce", help="Chapter 6 lab-test reproductions: clamp_full, clamp_id, jumper, all", parents=[common])
    rep.add_argument("name", help="clamp_full, clamp_id, jumper or all")
    rep.add_argument("--actual", metavar="LOG.csv", help="a real lab log to use as the actual curves (default: the lab stand-in)")
    rep.add_argument("--out-root", default="renders", help="outputs go to OUT_ROOT/NAME/ (default renders)")
    rep.set_defaults(func=cmd_reproduce)


def add_demo_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir demo`` subcommand."""
    demo = sub.add_parser("demo", help="the main job: the automatic clamp pass (front and rear) planned, optimised, simulated, rendered, reported",
                          parents=[common])
    demo.add_argument("--out", default="renders/demo", help="output folder (default renders/demo)")
    demo.set_defaults(func=cmd_demo)
