"""docs/commands.md, the command reference, rendered from the argparse parsers (so it cannot drift from them).

``python -m plir_twin.apps.cli.docs`` (or ``make docs-commands``) writes it; ``--check`` exits 1 when the file on
disk differs from what the parsers give (tests/test_cli_docs.py runs that comparison).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plir_twin.apps.cli.parser import build_parser, subcommands

#: Where the reference lives, relative to the repository root.
DOCS_PATH = Path("docs") / "commands.md"
#: The width the usage lines are wrapped to, fixed so that the file does not depend on the terminal.
USAGE_WIDTH = 100

INTRO = """\
# Command reference

<!-- Generated from the argparse parsers by `python -m plir_twin.apps.cli.docs` (make docs-commands): do not edit by
hand; tests/test_cli_docs.py fails when this file is out of date. -->

Every command runs from `.venv/bin/plir` (or `python -m plir_twin`). `--params FILE` applies a parameter overlay (TOML)
to any command, before or after the command's name.

Exit statuses, the same for every command:

- **0**: done.
- **2**: bad input, or an output that cannot be written: one line on stderr (`plir: error: ...`) saying what is wrong
  and where (key, line, waypoint), no traceback, no half-written file (every error is a `plir_twin.PlirError`). That
  includes values outside a parameter's physical bounds (listed in `models/README.md`) or a scenario's
  (`plir_twin/scenario.py`), work beyond a limit, and a simulation that goes unstable (the message gives the time window
  and the joint). Work is bounded before it starts (`plir_twin.budget`): a trajectory longer than 120 s
  (`--max-duration S`), a closed-loop rollout of more than 10^6 physics steps (`--max-steps N`) or 10^5 controller frames
  (`--max-frames N`), holds included, is refused with the number it would have needed.
- **3**: a result was produced but is not acceptable (no admissible path, a manoeuvre that needs operator assistance, an
  optimisation that is not successful): its reason in one line on stderr, and in the JSON where there is one.
- **141**: the reader of the output went away (`plir ... | head`); nothing on stderr.
- **130**: interrupted.

A JSON output never holds `NaN` or `Infinity` (such a value is refused, naming its key). Long commands (`landscape`,
`render`, `demo`, `reproduce`, `identify`, `optimise --method spacetime`, `ensemble`) draw a progress bar with an ETA on
stderr when it is a terminal, nothing otherwise. Every text output shows what its JSON knows about the result: the
clearance (commanded and simulated, with what was required and whether it was kept), every limit ratio, collisions, and
`success` with its reason.
"""


def _formatter(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=USAGE_WIDTH)


def _cell(text: str) -> str:
    """Text for one Markdown table cell: no line breaks, '|' escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _argument(action: argparse.Action) -> str:
    """How an argument is written: ``--model {id,full}``, ``--out DIR``, ``scenario``."""
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    flag = ", ".join(action.option_strings)
    if action.nargs == 0:
        return f"`{flag}`"
    if action.choices is not None:
        return f"`{flag} {{{','.join(map(str, action.choices))}}}`"
    return f"`{flag} {action.metavar or action.dest.upper()}`"


def _default(action: argparse.Action) -> str:
    if action.nargs == 0 or action.default in (None, argparse.SUPPRESS) or not action.option_strings:
        return ""
    return f"`{action.default}`"


def _arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    """One table per argument group that has visible arguments (``-h`` left out)."""
    lines = []
    for group in parser._action_groups:
        rows = [a for a in group._group_actions if a.help != argparse.SUPPRESS and not isinstance(a, argparse._HelpAction)]
        if not rows:
            continue
        lines += ["", f"*{group.title}*", "", "| argument | default | what it is |", "|---|---|---|"]
        lines += [f"| {_argument(a)} | {_default(a)} | {_cell(a.help or '')} |" for a in rows]
    return lines


def _summary(top: argparse.ArgumentParser, name: str) -> str:
    """The one-line help a command has in ``plir --help`` (or in ``plir model --help`` for ``model info``)."""
    parser = top
    for word in name.split():
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        helps = {c.dest: c.help for c in sub._choices_actions}
        line, parser = helps.get(word, ""), sub.choices[word]
    return line


def render() -> str:
    """The whole of docs/commands.md, from :func:`~plir_twin.apps.cli.parser.build_parser`."""
    top = build_parser()
    commands = subcommands(top)
    lines = [INTRO, "| command | what it does |", "|---|---|"]
    lines += [f"| [`plir {name}`](#plir-{name.replace(' ', '-')}) | {_cell(_summary(top, name))} |" for name, _ in commands]
    for name, parser in commands:
        parser.formatter_class = _formatter
        usage = parser.format_usage().strip().removeprefix("usage: ")
        lines += ["", f"## plir {name}", "", parser.description or "", "", "```", usage, "```"]
        lines += _arguments_table(parser)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write docs/commands.md under the current directory (``--check``: exit 1, and say so, when it is out of date)."""
    args = argparse.ArgumentParser(prog="python -m plir_twin.apps.cli.docs", description=__doc__.splitlines()[0])
    args.add_argument("--check", action="store_true", help="compare instead of writing: exit 1 when the file is out of date")
    args.add_argument("--out", default=str(DOCS_PATH), help=f"the file (default {DOCS_PATH})")
    opts = args.parse_args(argv)
    text, path = render(), Path(opts.out)
    if opts.check:
        current = path.read_text() if path.exists() else None
        if current != text:
            print(f"{path} is out of date: run 'make docs-commands'", file=sys.stderr)
            return 1
        return 0
    from plir_twin.io import write_text_atomic

    write_text_atomic(path, text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
