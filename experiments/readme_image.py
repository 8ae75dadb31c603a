"""Regenerate the README's opening image, renders/readme/clamp.png, from the demo's front manoeuvre (issue 30).

The demo's front manoeuvre (plir demo: the planner round the clamp, ITO then spacetime on the closed-loop twin) is run
again exactly as the demo runs it and its contact sheet drawn at the README's size, with ``clamp.json`` beside it (the
sheet's instants and the closest approach). tests/test_render.py checks the README's caption against that file
and its demo test checks the file against a fresh demo's metrics.json. Simulated, not hardware.

    .venv/bin/python experiments/readme_image.py [--out renders/readme/clamp.png]
"""

import argparse
import sys
from pathlib import Path

from plir_twin.viz.render import select_backend

select_backend()  # before anything imports mujoco

from plir_twin.apps.demo import README_IMAGE, readme_image  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=README_IMAGE, help="the PNG (its .json sidecar goes beside it)")
    args = ap.parse_args(argv)
    doc = readme_image(args.out, log=print)
    times = ", ".join(f"{f['time_s']:.2f}" for f in doc["contact_sheet"])
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}: t = {times} s, closest approach {doc['closest_approach_cm']:.1f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
