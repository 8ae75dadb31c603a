"""Helpers shared by the experiment scripts: output folders, metrics and (from plir_twin.tables) Markdown tables."""

from __future__ import annotations

import argparse
from pathlib import Path

from plir_twin.io import write_json_atomic
from plir_twin.tables import markdown_table as table  # noqa: F401  (the experiments' table helper)

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "experiments" / "scenarios"


def parse_args(name: str, argv=None, quick: str | None = None, seed: str | None = None,
               params: str | None = None) -> tuple[Path, argparse.Namespace]:
    """``--out`` (default renders/NAME, created); when ``quick`` is its help text, ``--quick``; when
    ``seed`` is its help text, ``--seed N`` (an integer, default 0); when ``params`` is its help text,
    ``--params FILE`` (a parameter overlay, default None)."""
    ap = argparse.ArgumentParser(description=f"experiment {name}")
    ap.add_argument("--out", default=str(ROOT / "renders" / name), help="output folder (default renders/NAME)")
    if quick:
        ap.add_argument("--quick", action="store_true", help=quick)
    if seed:
        ap.add_argument("--seed", type=int, default=0, help=seed)
    if params:
        ap.add_argument("--params", default=None, metavar="FILE", help=params)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out, args


def output_dir(name: str, argv=None) -> Path:
    return parse_args(name, argv)[0]


def write_metrics(out: Path, metrics: dict) -> Path:
    return write_json_atomic(out / "metrics.json", metrics)
