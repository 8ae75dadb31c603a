"""The ``plir`` parser (one subcommand per command module of this package) and the entry point :func:`main`.

Every :class:`~plir_twin.exceptions.PlirError` and every usage error becomes exit status 2
and one line on stderr (``plir: error: ...``), never a traceback; an
:class:`~plir_twin.exceptions.UnacceptableResult` exits 3 with its reason in one line.
"""

from __future__ import annotations

import argparse
import os
import sys

from plir_twin.apps.cli import avoid, ensemble, identify, ik, jobs, landscape, library, model, optimise, playback, simulate, solve
from plir_twin.apps.cli.descriptions import DESCRIPTIONS
from plir_twin.apps.cli.options import Parser
from plir_twin.exceptions import PlirError, UnacceptableResult, UsageError

#: The subcommands in the order ``plir --help`` lists them: (module, its parser adders).
COMMANDS = (
    (model, model.add_model_parser), (ik, ik.add_ik_parser), (solve, solve.add_solve_parser), (simulate, simulate.add_simulate_parser),
    (optimise, optimise.add_optimise_parser), (ensemble, ensemble.add_ensemble_parser), (landscape, landscape.add_landscape_parser),
    (avoid, avoid.add_avoid_parser), (jobs, jobs.add_bench_parser), (jobs, jobs.add_reproduce_parser), (playback, playback.add_render_parser),
    (playback, playback.add_view_parser), (identify, identify.add_identify_parser), (library, library.add_library_parser),
    (jobs, jobs.add_demo_parser),
)

_RECORD_FILES = ("record.npz", "summary.json", "command.csv")  # TrajectoryRecord.write_outputs
#: Every output path a command takes, checked before its work (issue 31, Goal 1): command -> {option attribute: the
#: files written into that folder, or None where the option names the file itself}. demo, reproduce and identify check
#: their folders at once themselves (io.StagedFolder, io.check_writable_folder).
OUTPUTS = {
    "cmd_solve": {"out": _RECORD_FILES}, "cmd_simulate": {"out": _RECORD_FILES, "log": None}, "cmd_optimise": {"out": _RECORD_FILES},
    "cmd_ensemble": {"out": ("ensemble.json", "samples.csv", "report.md", "currents_fan.png", "gripper_paths.png", "charge_histogram.png")},
    "cmd_landscape": {"out": ("landscape.json", "checkpoint.jsonl", "landscape.png")}, "cmd_render": {"out": None},
    "cmd_model_export": {"out": ("overlay.toml", "README.md", "CHANGELOG.md", "LICENSE")},
}


def check_outputs(args) -> None:
    """Refuse, before any work, an output path of ``args``'s command that could not be written (:data:`OUTPUTS`)."""
    from plir_twin.io import check_output_dir, check_output_file

    for attr, names in OUTPUTS.get(getattr(args.func, "__name__", ""), {}).items():
        path = getattr(args, attr, None)
        if path:
            check_output_file(path) if names is None else check_output_dir(path, names)


def build_parser() -> argparse.ArgumentParser:
    """The ``plir`` parser with every subcommand; each subparser's ``func`` default is the command to run."""
    top = argparse.ArgumentParser(add_help=False)
    top.add_argument("--params", metavar="FILE", help="parameter overlay file (TOML) applied to the model")
    # Subcommands accept --params too; SUPPRESS keeps a value given before the subcommand.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--params", metavar="FILE", default=argparse.SUPPRESS, help="parameter overlay file (TOML) applied to the model")
    ap = Parser(prog="plir", description="MuJoCo digital twin of the power line inspection robot (Rowell 2012).", parents=[top])
    ap.add_argument("--version", action="version", version="plir-twin 0.1.0")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for _module, add in COMMANDS:
        add(sub, common)
    for name, parser in subcommands(ap):
        parser.description = DESCRIPTIONS[name]
    return ap


def subcommands(parser: argparse.ArgumentParser, prefix: str = "") -> list[tuple[str, argparse.ArgumentParser]]:
    """Every runnable subcommand under ``parser`` as (name, its parser), in ``--help`` order: ``model info``, ``ik``, ..."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                inner = subcommands(sub, f"{prefix}{name} ")
                out.extend(inner if inner else [(f"{prefix}{name}", sub)])
    return out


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
            if getattr(args, "command", None) == "library":
                raise UsageError("missing subcommand: 'plir library classes', 'plir library build' or 'plir library query'")
            parser.print_help()
            return 2
        from plir_twin import budget

        with budget.raised(trajectory_s=getattr(args, "max_duration", None), steps=getattr(args, "max_steps", None),
                           frames=getattr(args, "max_frames", None),
                           **{name: getattr(args, f"max_{name}", None) for name in ("render_frames", "evaluations", "starts", "samples", "entries")}):
            check_outputs(args)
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
