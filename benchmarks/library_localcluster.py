"""Build a library through a Dask LocalCluster's scheduler address (issue 29's acceptance: the same entries as
``--workers 2``), as a real cluster would be used (docs/manoeuvre-library.md, "On a SLURM cluster"):

    python benchmarks/library_localcluster.py SPEC --out DIR [--workers N] [--resume] [--json]

starts ``distributed.LocalCluster(n_workers=N, threads_per_worker=1, processes=True)`` (N: 2 by default, one per core
of the 2-core machine), runs ``plir library build SPEC --out DIR --scheduler tcp://...`` in a child process while the
cluster is up, and exits with the build's status (0, 2 or 3, as ``plir library build``). Needs the ``[dask]`` extra.
Compare the result with a ``--workers 2`` build by ``python benchmarks/library_compare.py DIR_A DIR_B``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    args = list(argv)
    workers = 2
    if "--workers" in args:
        i = args.index("--workers")
        try:
            workers = int(args[i + 1])
        except (IndexError, ValueError):
            print("library_localcluster: --workers needs a whole number", file=sys.stderr)
            return 2
        del args[i:i + 2]
    if not args or "--out" not in args:
        print("usage: python benchmarks/library_localcluster.py SPEC --out DIR [--workers N] [--resume] [--json]", file=sys.stderr)
        return 2
    try:
        import distributed
    except ImportError:
        print("library_localcluster: needs the [dask] extra (pip install -e '.[dask]')", file=sys.stderr)
        return 2
    plir = Path(sys.executable).with_name("plir")
    cmd = [str(plir)] if plir.is_file() else [sys.executable, "-c", "import sys; from plir_twin.apps.cli import main; sys.exit(main())"]
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        print(f"LocalCluster: {workers} worker processes, scheduler {cluster.scheduler_address}", file=sys.stderr, flush=True)
        return subprocess.run(cmd + ["library", "build", *args, "--scheduler", cluster.scheduler_address]).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
