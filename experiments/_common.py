"""Helpers shared by the experiment scripts: output folders and Markdown tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from plir_twin.io import write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "experiments" / "scenarios"


def parse_args(name: str, argv=None, quick: str | None = None, seed: str | None = None) -> tuple[Path, argparse.Namespace]:
    """``--out`` (default renders/NAME, created); when ``quick`` is its help text, ``--quick``; when
    ``seed`` is its help text, ``--seed N`` (an integer, default 0)."""
    ap = argparse.ArgumentParser(description=f"experiment {name}")
    ap.add_argument("--out", default=str(ROOT / "renders" / name), help="output folder (default renders/NAME)")
    if quick:
        ap.add_argument("--quick", action="store_true", help=quick)
    if seed:
        ap.add_argument("--seed", type=int, default=0, help=seed)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out, args


def output_dir(name: str, argv=None) -> Path:
    return parse_args(name, argv)[0]


def write_metrics(out: Path, metrics: dict) -> Path:
    return write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")


def table(header: list[str], rows: list[list]) -> str:
    def cell(v):
        return f"{v:.3f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
