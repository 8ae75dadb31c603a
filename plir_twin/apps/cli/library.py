"""``plir library``: the manoeuvre library of the known obstacle classes (issue 29): ``classes``, ``build``.

Each subcommand's parser is added by one registrar of :data:`REGISTRARS` (``plir library query`` plugs in with its
own module's registrar appended there).
"""

from __future__ import annotations

import argparse

from plir_twin.apps.cli.common import bar, dumps, params_of, warn
from plir_twin.apps.cli.library_query import add_query_parser
from plir_twin.apps.cli.options import count, work_parser


def _class_lines(c: dict) -> list[str]:
    mm = lambda v: f"{v * 1000:.0f}"  # noqa: E731
    head = (f"{c['key']}: {c['name']}; " + (f"passed by the {' and '.join(c['grippers'])} gripper, on the {c['side']} side; "
                                            if c["passable"] else "not passable: ")
            + (f"clearance {mm(c['clearance_m'])} mm, inflation {'/'.join(mm(v) for v in c['inflation_m'])} mm" if c["passable"] else c["reason"]))
    lines = [head]
    for d in c["dimensions"]:
        lines.append(f"  {d['name']} {d['lo']:g}-{d['hi']:g} {d['unit']} (default {d['default']:g}): {d['why']}")
    for b in c["boxes_at_default"]:
        lines.append(f"  box '{b['name']}' at the defaults: min ({', '.join(f'{v:g}' for v in b['min'])}), "
                     f"max ({', '.join(f'{v:g}' for v in b['max'])}) m")
    return lines


def cmd_classes(args) -> int:
    from plir_twin.library.classes import load_classes

    doc = {"classes": [c.summary() for c in load_classes().values()]}
    if args.json:
        print(dumps(doc, indent=2))
        return 0
    for c in doc["classes"]:
        print("\n".join(_class_lines(c)))
    return 0


def _build_lines(result: dict) -> list[str]:
    lines = [f"{result['out']}: {result['entries']} entries ({result['computed']} computed, {result['reused']} from the checkpoint), "
             f"{result['ok']} ok, {result['marked']} marked, {result['robust_used']} needed the robust step; {result['wall_s']:.1f} s on "
             f"{result['where']}"]
    for s in result["skipped"]:
        lines.append(f"  skipped {s['class']}: {s['reason']}")
    for s in result["failed"]:
        lines.append(f"  {s['id']}: failed ({s['build_s']:.1f} s): {s['error']}")
    for e in result["index"]:
        marks = f": {'; '.join(e['marks'])}" if e["marks"] else ""
        lines.append(f"  {e['id']}: {e['status']} ({result['build_s'][e['id']]:.1f} s){marks}")
    if result["class_build_s"]:
        lines.append("  build time per class: " + ", ".join(f"{k} {v:.1f} s" for k, v in result["class_build_s"].items()))
    for f in result["files"]:
        lines.append(f"  {f}")
    return lines


def cmd_build(args) -> int:
    from plir_twin.exceptions import UnacceptableResult
    from plir_twin.library.build import build, read_spec

    spec = read_spec(args.spec)
    result = build(spec, args.out, params_of(args), workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                   progress=bar(quiet=args.json), log=warn)
    if args.json:
        print(dumps(result, indent=2))
    else:
        print("\n".join(_build_lines(result)))
    if result["failed_reason"]:
        raise UnacceptableResult(result["failed_reason"])
    return 0


def add_classes_parser(sub, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("classes", help="the known obstacle classes: dimensions, ranges, boxes, who passes them", parents=[common])
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_classes)


def add_build_parser(sub, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser("build", help="build a library: plan, optimise and check every grid point of the spec's classes, checkpointed",
                       parents=[common, work_parser("entries", "samples")])
    p.add_argument("spec", help="build spec (TOML; docs/manoeuvre-library.md#the-build-spec)")
    p.add_argument("--out", required=True, metavar="DIR", help="the library directory (index.json, entries/, figures/, checkpoint.jsonl)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=count, metavar="N", help="local worker processes (default: one per core; the entries are the same with any number)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a Dask distributed scheduler, e.g. tcp://10.0.0.5:8786, instead of local processes")
    p.add_argument("--resume", action="store_true", help="continue an interrupted build from DIR's checkpoint (only what is missing is computed)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_build)


#: ``plir library``'s subcommands, in --help order: each registrar adds its parser to the subparsers it is given.
REGISTRARS = [add_classes_parser, add_build_parser, add_query_parser]


def add_library_parser(sub, common: argparse.ArgumentParser) -> None:
    """The ``plir library`` command and its subcommands (:data:`REGISTRARS`)."""
    from plir_twin.apps.cli.options import Parser

    lib = sub.add_parser("library", help="the manoeuvre library of the known obstacle classes: classes, build", parents=[common])
    inner = lib.add_subparsers(dest="library_command", metavar="SUBCOMMAND", parser_class=Parser)
    for add in REGISTRARS:
        add(inner, common)
