"""``python -m plir_twin.model [--write|--check]``: regenerate or check models/ (this command's own output)."""

from __future__ import annotations

import argparse

from plir_twin.model.mjcf import MODELS_DIR, model_files, write_model_files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plir_twin.model", description="Regenerate or check models/.")
    ap.add_argument("--write", action="store_true", help="rewrite the generated files")
    ap.add_argument("--check", action="store_true", help="exit 1 if a generated file is out of date")
    args = ap.parse_args(argv)
    if args.write:
        for path in write_model_files():
            print(f"wrote {path}")
        return 0
    stale = [n for n, t in model_files().items() if not (MODELS_DIR / n).exists() or (MODELS_DIR / n).read_text() != t]
    if stale:
        print("out of date: " + ", ".join(stale) + " (run: python -m plir_twin.model --write)")
        return 1
    print("models/ is up to date")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
