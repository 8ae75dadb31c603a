"""The main job (``plir demo`` / ``make demo``): the Section 6.1 suspension clamp manoeuvre, end to end.

The ``clamp_full`` reproduction (:mod:`plir_twin.reproduce`) into ``renders/demo/``: ITO on the
closed-loop twin, a closed-loop rollout with the lab holds, videos from the side and following the
gripper, a contact sheet at the times of Figures 6.4-6.7, figures with commanded, simulated and
"actual" (lab stand-in) curves, metrics.json and report.md beside the dissertation's numbers.
"""

from __future__ import annotations

import sys
from pathlib import Path


def _progress(label: str):
    tty = sys.stdout.isatty()

    def report(k: int, n: int) -> None:
        if tty:
            print(f"\r  {label}: frame {k}/{n}", end="" if k < n else "\n", flush=True)
        elif k == n:
            print(f"  {label}: {n} frames", flush=True)

    return report


def run(out: Path, params=None, log=print) -> dict:
    from .reproduce import run as reproduce

    return reproduce("clamp_full", Path(out), params, log=log, progress=_progress)
