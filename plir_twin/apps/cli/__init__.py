"""The ``plir`` command line: one module per command or command group.

``parser`` builds the parser and holds :func:`main` (the ``plir`` entry point); ``options`` the argument types and
shared options; ``common`` what every command uses (JSON output, parameters, records, avoidance, clearance); then
``model``, ``ik``, ``solve``, ``simulate``, ``optimise``, ``ensemble``, ``landscape``, ``avoid``, ``identify``,
``jobs`` (bench, demo, reproduce) and ``playback`` (render, view); ``docs`` renders docs/commands.md from the parser.
Nothing here imports numpy or MuJoCo until a command runs.
"""

from plir_twin.apps.cli.identify import IDENTIFY_DEFAULT_SOLVER, IDENTIFY_SOLVERS
from plir_twin.apps.cli.landscape import MAX_GRID_POINTS
from plir_twin.apps.cli.parser import EXIT_CLOSED_PIPE, build_parser, main
from plir_twin.exceptions import UsageError

__all__ = ["main", "build_parser", "EXIT_CLOSED_PIPE", "MAX_GRID_POINTS", "IDENTIFY_SOLVERS", "IDENTIFY_DEFAULT_SOLVER", "UsageError"]
