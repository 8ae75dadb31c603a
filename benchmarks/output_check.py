"""No-output-change check: run the package's main jobs and compare their numbers with a baseline.

    python benchmarks/output_check.py capture DIR      # run the jobs, keep their outputs in DIR
    python benchmarks/output_check.py compare A B      # compare two captures; exit 1 on a difference

The jobs: ``plir demo``'s metrics.json, ``plir reproduce all``'s metrics.json per test,
``experiments/chapter4.py --quick``'s metrics.json and ``experiments/identify_lab.py --quick``'s
identified.toml. Values whose key names a wall time (``wall_s``, ``*_wall_s``, ``plan_s``, ``*_per_s``, ...) are
ignored, and so are comment lines of the TOML (they carry the date and wall time); everything else
must be equal. A restructuring that changes no output passes; a physics change fails it and says where.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# keys whose values are wall-clock times (or I_C x one: the library recall's computing charge)
WALL = re.compile(r"(wall|seconds|elapsed|^plan_s$|per_s$|rollouts_per|^optimisation_s$|^query_s$|^computing_s$|^computing_charge_C$)", re.I)
#: values computed from a wall time: chapter4's online test charges I_C for the optimiser's own run time (Section 4.3.3)
WALL_DERIVED = ("chapter4/metrics.json.online.cost_C", "chapter4/metrics.json.online.worth_it")
JOBS = {
    "demo": (["plir", "demo", "--out", "{out}/demo"], ["demo/metrics.json"]),
    "reproduce": (["plir", "reproduce", "all", "--out-root", "{out}/reproduce"],
                  ["reproduce/clamp_full/metrics.json", "reproduce/clamp_id/metrics.json", "reproduce/jumper/metrics.json"]),
    "chapter4": (["python", "experiments/chapter4.py", "--quick", "--out", "{out}/chapter4"], ["chapter4/metrics.json"]),
    "identify": (["python", "experiments/identify_lab.py", "--quick", "--out", "{out}/identify"], ["identify/identified.toml"]),
}


def capture(out: Path, jobs=None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    bindir = Path(sys.executable).parent
    for name in jobs or JOBS:
        cmd, _ = JOBS[name]
        cmd = [str(bindir / c) if i == 0 else c.format(out=out) for i, c in enumerate(cmd)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
                              capture_output=True, text=True)
        print(f"{name}: exit {proc.returncode} in {time.perf_counter() - t0:.0f} s", flush=True)
        if proc.returncode not in (0, 3):
            sys.stderr.write(proc.stderr[-4000:])
            raise SystemExit(f"{name} failed")


def _strip(obj, path=""):
    """The object without wall-time entries (and without absolute output paths)."""
    if isinstance(obj, dict):
        return {k: _strip(v, f"{path}.{k}") for k, v in obj.items() if not WALL.search(k)}
    if isinstance(obj, list):
        return [_strip(v, f"{path}[{i}]") for i, v in enumerate(obj)]
    return obj


def _diff(a, b, path="", found=None):
    """Differences as (path, before, after, relative size or None for a non-numeric one)."""
    found = [] if found is None else found
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                found.append((f"{path}.{k}", a.get(k), b.get(k), None))
            else:
                _diff(a[k], b[k], f"{path}.{k}", found)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{path}[{i}]", found)
    elif a != b:
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b))
        rel = abs(a - b) / max(abs(a), abs(b), 1e-300) if numeric else None
        found.append((path, a, b, rel))
    return found


ROUNDING = 1e-9  # relative: a difference this small is floating-point rounding, not a change of result


def _load(path: Path):
    if path.suffix == ".json":
        return _strip(json.loads(path.read_text()))
    return [ln for ln in path.read_text().splitlines() if not ln.lstrip().startswith("#")]


def compare(a: Path, b: Path) -> int:
    """Print, per output file, whether it is equal, differs only by rounding (every difference numeric and
    below ROUNDING relative), or differs; exit status 1 if any file differs by more than rounding."""
    bad = 0
    for name, (_, files) in JOBS.items():
        for rel in files:
            pa, pb = a / rel, b / rel
            if not pa.exists() or not pb.exists():
                print(f"{rel}: missing in {'before' if not pa.exists() else 'after'}")
                bad += 1
                continue
            diffs = [d for d in _diff(_load(pa), _load(pb), rel) if d[0] not in WALL_DERIVED]
            worst = max((d[3] for d in diffs if d[3] is not None), default=0.0)
            real = [d for d in diffs if d[3] is None or d[3] > ROUNDING]
            if not diffs:
                print(f"{rel}: equal (wall times aside)")
            elif not real:
                print(f"{rel}: {len(diffs)} values differ by rounding only (largest relative difference {worst:.1e})")
            else:
                print(f"{rel}: {len(real)} of {len(diffs)} differences exceed rounding (largest relative {worst:.1e})")
                for path, x, y, r in real[:20]:
                    print(f"    {path}: {x!r} -> {y!r}" + (f" (relative {r:.1e})" if r is not None else ""))
            bad += bool(real)
    return 1 if bad else 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) >= 2 and argv[0] == "capture":
        capture(Path(argv[1]).resolve(), argv[2:] or None)
        return 0
    if len(argv) == 3 and argv[0] == "compare":
        return compare(Path(argv[1]), Path(argv[2]))
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
