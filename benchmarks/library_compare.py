"""Are two builds of one library spec the same library? (issue 29's acceptance: ``--workers 2`` against a LocalCluster
scheduler, or a killed and resumed build against an uninterrupted one.)

    python benchmarks/library_compare.py DIR_A DIR_B [--json]

Compares what the build writes per entry, as tests/test_library_build.py does for the tiny spec: the index entry (id,
class, dimensions, gripper, files, status, marks), the metrics JSON less its wall times
(``plir_twin.library.build.TIMINGS``), and every array of the NPZ, bit for bit; and the two indexes' spec, parameter
set and model hashes. Both libraries must open for the default parameter set (plir_twin.library.store.Library.open).
Prints one line per entry that differs (its first differing key or array) and a count; exit 0 when every entry is the
same, 3 when any differs or one library lacks an entry, 2 when a folder is not a library (one line).
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _without(metrics: dict, dotted: str) -> None:
    *path, last = dotted.split(".")
    node = metrics
    for k in path:
        node = node.get(k) if isinstance(node, dict) else None
        if node is None:
            return
    if isinstance(node, dict):
        node.pop(last, None)


def _first_difference(a, b, where: str = "") -> str | None:
    """The dotted key of the first difference between two JSON values (None when equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return f"{where}{k} (in one only)"
            d = _first_difference(a[k], b[k], f"{where}{k}.")
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{where.rstrip('.')} (length {len(a)} against {len(b)})"
        for i, (x, y) in enumerate(zip(a, b)):
            d = _first_difference(x, y, f"{where}{i}.")
            if d:
                return d
        return None
    return None if a == b else f"{where.rstrip('.')} ({a!r} against {b!r})"


def compare(dir_a: str, dir_b: str) -> dict:
    from plir_twin.library.build import TIMINGS
    from plir_twin.library.store import Library
    from plir_twin.params import Params

    libs = [Library.open(d, Params()) for d in (dir_a, dir_b)]
    head = {k: [lib.index[k] for lib in libs] for k in ("spec", "params_hash", "model_hash")}
    out = {"a": dir_a, "b": dir_b, "header_differs": [k for k, v in head.items() if v[0] != v[1]],
           "code_version": [lib.index.get("code_version") for lib in libs], "same": [], "different": {}, "only_in_one": []}
    by_id = [{e.id: e for e in lib.entries} for lib in libs]
    for i in sorted(set(by_id[0]) | set(by_id[1])):
        if i not in by_id[0] or i not in by_id[1]:
            out["only_in_one"].append(i)
            continue
        ea, eb = by_id[0][i], by_id[1][i]
        diff = _first_difference(ea.index_json(), eb.index_json(), "index.")
        if diff is None:
            ma, mb = json.loads(json.dumps(ea.metrics)), json.loads(json.dumps(eb.metrics))
            for t in TIMINGS:
                _without(ma, t)
                _without(mb, t)
            diff = _first_difference(ma, mb, "metrics.")
        if diff is None:
            with np.load(ea.npz_path) as za, np.load(eb.npz_path) as zb:
                if sorted(za.files) != sorted(zb.files):
                    diff = f"npz arrays {sorted(za.files)} against {sorted(zb.files)}"
                else:
                    diff = next((f"npz {k}" for k in sorted(za.files) if not np.array_equal(za[k], zb[k])), None)
        if diff is None:
            out["same"].append(i)
        else:
            out["different"][i] = diff
    out["identical"] = not (out["different"] or out["only_in_one"] or out["header_differs"])
    return out


def main(argv: list[str]) -> int:
    from plir_twin.exceptions import LibraryError

    args = [a for a in argv if a != "--json"]
    if len(args) != 2:
        print("usage: python benchmarks/library_compare.py DIR_A DIR_B [--json]", file=sys.stderr)
        return 2
    try:
        res = compare(*args)
    except LibraryError as exc:
        print(f"library_compare: {exc}", file=sys.stderr)
        return 2
    if "--json" in argv:
        print(json.dumps(res, indent=1))
    else:
        for i, d in res["different"].items():
            print(f"{i}: differs at {d}")
        for i in res["only_in_one"]:
            print(f"{i}: in one library only")
        for k in res["header_differs"]:
            print(f"index {k} differs")
        print(f"{len(res['same'])} entries the same, {len(res['different'])} different, {len(res['only_in_one'])} in one only"
              f" ({'identical' if res['identical'] else 'not identical'})")
    return 0 if res["identical"] else 3


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
