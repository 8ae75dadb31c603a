"""``plir library build``: the offline build of a manoeuvre library (issue 29; Chapter 3's introduction, Section 4.4).

For every entry (class, grid point of its dimensions, gripper) of the build spec (:func:`read_spec`;
docs/manoeuvre-library.md#the-build-spec), :func:`plir_twin.library.compute.compute_entry` plans the instance (Section
3.2.1), runs guarded ITO then spacetime on the closed loop, plays the result to N perturbed twins and, where
P(limit broken), P(collision) or P(clearance below) exceeds the threshold, runs the robust optimiser (the largest
J^P over the twins, eq. 4.3) and checks its result on held-out twins; an entry still failing is stored ``marked``.

The entries are tasks of plain values on :func:`plir_twin.optimise.executors.map_tasks` (local processes or a Dask
scheduler). The parent writes each result's files atomically, then seals its line into ``checkpoint.jsonl`` (the sweep
machinery's :class:`~plir_twin.optimise.checkpoint.Checkpoint`: fingerprint, checksum per line, and the files' sha256;
``checkpoint.lock`` keeps a second build off the folder). ``--resume`` after a kill reuses every sealed entry whose files
are intact and computes only the rest. Same spec, same entries whatever the workers (wall times aside: :data:`TIMINGS`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
from pathlib import Path

import numpy as np

from plir_twin import budget
from plir_twin.exceptions import LibraryError, PlirError, SweepError
from plir_twin.io import read_toml
from plir_twin.library.classes import ObstacleClass, get, load_classes
from plir_twin.library.store import FORMAT, model_hash, params_hash, write_index
from plir_twin.params import Params
from plir_twin.progress import Log, Progress, silent, task
from plir_twin.resources import data_path

#: ``plir demo``'s spacetime budget (plir_twin.apps.demo.SPACETIME, not imported: the library sits below the apps).
SPACETIME = {"seed": 0, "population": 10, "max_generations": 90, "stall_generations": 8, "restarts": 1, "box_m": 0.1}
ITO_MAX_EVALUATIONS = 400  # plir_twin.optimise.intervals.optimise's default
DEFAULT_DISTRIBUTION = "models/uncertainty.toml"
ROBUST = {"samples": 32, "seed": 0, "holdout_seed": 1, "method": "ito", "quantile": 1.0, "threshold": 0.05, "max_evaluations": 60,
          "start": "default"}  # start: the robust ITO's, "default" (ITO's guess) or "slowed" (compute.slowed_start)
MAX_POINTS_PER_DIMENSION = 20
#: The files a library folder may hold (anything else: refused before any work).
OURS = ("index.json", "entries", "figures", "checkpoint.jsonl", "checkpoint.lock", "checkpoint.rejected.txt")
#: Keys of an entry's metrics that are wall times (different on every run; left out when entries are compared).
TIMINGS = ("build_s", "optimiser.wall_s", "robust.nominal_optimiser.wall_s")

_TOP = {"name", "grippers", "classes", "optimiser", "robust", "distribution", "params"}
_OPT = {"seed", "population", "max_generations", "stall_generations", "restarts", "box_m", "ito_max_evaluations", "starts"}
_ROB = frozenset(ROBUST)


def _int(v, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise LibraryError(f"{where}: expected a whole number from {lo} to {hi}, got {v!r}")
    return v


def _num(v, where: str, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not lo <= v <= hi:
        raise LibraryError(f"{where}: expected a number from {lo:g} to {hi:g}, got {v!r}")
    return float(v)


def _table(data: dict, key: str, known: set, w: str) -> dict:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise LibraryError(f"{w}{key}: must be a table [{key}]")
    for k in t:
        if k not in known:
            raise LibraryError(f"{w}{key}.{k}: unknown key (known: {', '.join(sorted(known))})")
    return t


def _grid(cls: ObstacleClass, raw, w: str) -> dict[str, list[float]]:
    """{dimension: its values}: an integer n (n points over the range; 1: the default) or a list of values."""
    if not isinstance(raw, dict):
        raise LibraryError(f"{w}: must be a table of dimension = points or [values]")
    out = {}
    for k in raw:
        if k not in cls.names:
            raise LibraryError(f"{w}.{k}: not a dimension of {cls.key} (its dimensions: {', '.join(cls.names)})")
    for d in cls.dimensions:
        v = raw.get(d.name, 1)
        where = f"{w}.{d.name}"
        if isinstance(v, list):
            if not 1 <= len(v) <= MAX_POINTS_PER_DIMENSION:
                raise LibraryError(f"{where}: expected 1 to {MAX_POINTS_PER_DIMENSION} values, got {len(v)}")
            vals = [_num(x, f"{where}[{i}]", d.lo, d.hi) for i, x in enumerate(v)]
            if len(set(vals)) != len(vals):
                raise LibraryError(f"{where}: the values must be distinct, got {vals}")
        else:
            n = _int(v, where, 1, MAX_POINTS_PER_DIMENSION)
            vals = [d.default] if n == 1 else [round(float(x), 9) for x in np.linspace(d.lo, d.hi, n)]
        out[d.name] = vals
    return out


def _classes(data: dict, w: str) -> dict:
    raw = data.get("classes")
    if not isinstance(raw, dict) or not raw:
        raise LibraryError(f"{w}classes: missing: a table [classes.<key>] per class to build (known: {', '.join(load_classes())})")
    out = {}
    for key, grid in raw.items():
        try:
            cls = get(key)
        except PlirError as exc:
            raise LibraryError(f"{w}classes.{key}: {exc}") from None
        out[key] = _grid(cls, grid, f"{w}classes.{key}")
    return out


def _optimiser(data: dict, w: str) -> dict:
    t = _table(data, "optimiser", _OPT, w)
    o = {**SPACETIME, "ito_max_evaluations": ITO_MAX_EVALUATIONS}
    for k, (lo, hi) in {"seed": (0, 2**31 - 1), "population": (4, 200), "max_generations": (1, 2000), "stall_generations": (1, 2000),
                        "restarts": (0, 10), "ito_max_evaluations": (1, 10_000)}.items():
        if k in t:
            o[k] = _int(t[k], f"{w}optimiser.{k}", lo, hi)
    if "box_m" in t:
        o["box_m"] = _num(t["box_m"], f"{w}optimiser.box_m", 1e-3, 0.5)
    if "starts" in t:  # kept out of a spec that does not name it: its fingerprint and index are as before
        o["starts"] = _int(t["starts"], f"{w}optimiser.starts", 1, 10)
    return o


def _robust(data: dict, w: str) -> dict:
    t = _table(data, "robust", _ROB, w)
    r = dict(ROBUST)
    for k, (lo, hi) in {"samples": (2, 1000), "seed": (0, 2**31 - 1), "holdout_seed": (0, 2**31 - 1), "max_evaluations": (1, 10_000)}.items():
        if k in t:
            r[k] = _int(t[k], f"{w}robust.{k}", lo, hi)
    for k in ("quantile", "threshold"):
        if k in t:
            r[k] = _num(t[k], f"{w}robust.{k}", 0.0, 1.0)
    if "method" in t and t["method"] not in ("ito", "spacetime"):
        raise LibraryError(f"{w}robust.method: must be \"ito\" or \"spacetime\", got {t['method']!r}")
    r["method"] = t.get("method", r["method"])
    if "start" in t and t["start"] not in ("default", "slowed"):
        raise LibraryError(f"{w}robust.start: must be \"default\" or \"slowed\", got {t['start']!r}")
    r["start"] = t.get("start", r["start"])
    if r["holdout_seed"] == r["seed"]:
        raise LibraryError(f"{w}robust.holdout_seed: must differ from robust.seed ({r['seed']}): the robust result is checked on held-out twins")
    return r


def _path(data: dict, key: str, folder: Path, w: str) -> str | None:
    v = data.get(key)
    if v is None:
        return None
    if not isinstance(v, str) or not v:
        raise LibraryError(f"{w}{key}: expected a file name, got {v!r}")
    p = Path(v) if Path(v).is_absolute() else folder / v
    if not p.is_file():
        raise LibraryError(f"{w}{key}: {v!r}: no such file (relative to the spec's folder {folder})")
    return str(p.resolve())


def parse_spec(data: dict, source: str = "<spec>", folder: Path | None = None) -> dict:
    """A validated build spec (module docstring) as plain values; LibraryError naming the key otherwise."""
    w = f"{source}: "
    for k in data:
        if k not in _TOP:
            raise LibraryError(f"{w}{k}: unknown key (known: {', '.join(sorted(_TOP))})")
    grippers = data.get("grippers", ["front", "rear"])
    if not isinstance(grippers, list) or not grippers or any(g not in ("front", "rear") for g in grippers) or len(set(grippers)) != len(grippers):
        raise LibraryError(f"{w}grippers: expected a list of distinct \"front\", \"rear\", got {grippers!r}")
    name = data.get("name", "")
    if not isinstance(name, str):
        raise LibraryError(f"{w}name: expected a string, got {name!r}")
    folder = folder or Path(".")
    spec = {"name": name, "grippers": grippers, "classes": _classes(data, w), "optimiser": _optimiser(data, w), "robust": _robust(data, w),
            "distribution": _path(data, "distribution", folder, w) or DEFAULT_DISTRIBUTION, "params": _path(data, "params", folder, w)}
    budget.check_count("entries", len(entries_of(spec)), f"{w}classes")  # fewer points per dimension, or --max-entries
    budget.check_count("samples", spec["robust"]["samples"], f"{w}robust.samples")
    return spec


def read_spec(path: str | Path) -> dict:
    """Read and validate a build spec file (relative files in it are relative to its folder)."""
    p = Path(path)
    return parse_spec(read_toml(p, "library build spec", LibraryError), str(p), p.parent)


def entries_of(spec: dict) -> list[dict]:
    """Every entry of the spec, in a fixed order: {"id", "class", "dimensions", "gripper"} (a passable class's grid points,
    row-major over its dimensions, for each gripper the class and the spec both name)."""
    out = []
    for key, grid in spec["classes"].items():
        cls = get(key)
        if not cls.passable:
            continue
        for k, point in enumerate(itertools.product(*grid.values())):
            for g in (g for g in spec["grippers"] if g in cls.grippers):
                out.append({"id": f"{key}-{g}-{k:03d}", "class": key, "dimensions": dict(zip(grid, point)), "gripper": g})
    return out


def skipped_of(spec: dict) -> list[dict]:
    """The spec's classes that are not passable, with the class's reason (the build stores nothing for them)."""
    return [{"class": k, "reason": get(k).reason} for k in spec["classes"] if not get(k).passable]


def spec_params(spec: dict, params: Params | None) -> Params:
    """The parameter set the library is built for: ``params`` (``--params``) with the spec's overlay over it."""
    p = params if params is not None else Params()
    return p.with_overlay(spec["params"]) if spec["params"] else p


def portable(spec: dict) -> dict:
    """The spec as the fingerprint and index.json record it: each file it names (``distribution``, ``params``) by its
    file name and the sha256 of its bytes, not by where it lay, so that builds in two clones record the same spec."""
    out = dict(spec)
    for key in ("distribution", "params"):
        v = spec.get(key)
        if v and not isinstance(v, dict):
            f = Path(v) if Path(v).is_file() else data_path("models", Path(v).name)
            out[key] = {"file": f.name, "sha256": _sha(f)}
    return out


def fingerprint(spec: dict, params: Params) -> str:
    """What a checkpoint belongs to: the format, the spec (:func:`portable`), the parameter set and the model."""
    body = {"format": FORMAT, "spec": portable(spec), "params": params_hash(params), "model": model_hash(params)}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:32]


def _check_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise LibraryError(f"--out {out}: exists and is not a folder")
    if out.is_dir():
        foreign = sorted(e.name for e in out.iterdir() if e.name not in OURS and not (e.name.startswith(".") and e.name.endswith(".tmp")))
        if foreign:
            raise LibraryError(f"--out {out}: holds {foreign[0]}, which is not part of a library: give a new or empty folder")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _EntryGrid:
    """The check of a checkpoint line (as optimise/checkpoint.py's grid): its checksum, the build's fingerprint, an entry
    of this spec, and its two files present with the sha256 the line recorded (else recomputed)."""

    def __init__(self, fp: str, ids: list[str], root: Path):
        self.fp, self.ids, self.root = fp, ids, root

    def check_line(self, line: str):
        from plir_twin.optimise.checkpoint import checksum

        try:
            rec = json.loads(line)
        except ValueError as exc:
            return None, f"not JSON ({exc.__class__.__name__})"
        if not isinstance(rec, dict) or "sum" not in rec or rec.get("sum") != checksum(rec):
            return None, "checksum does not match the line"
        if rec.get("fp") != self.fp:
            return None, "another build's fingerprint"
        x = rec.get("x")
        if not (isinstance(x, list) and len(x) == 1 and isinstance(x[0], int) and 0 <= x[0] < len(self.ids)) or rec.get("id") != self.ids[x[0]]:
            return None, "not an entry of this spec"
        for key in ("npz_sha", "json_sha") if "error" not in rec else ():
            f = self.root / rec["index"]["command" if key == "npz_sha" else "metrics"]
            if not f.is_file() or _sha(f) != rec[key]:
                return None, f"{f.name} missing or changed since it was sealed"
        return rec, None


def _tasks(spec: dict, entries: list[dict], todo: list[int], p: Params) -> list[tuple]:
    changed = p.changed()
    return [(entries[i]["id"], entries[i]["class"], entries[i]["dimensions"], entries[i]["gripper"], changed, spec["optimiser"], spec["robust"],
             spec["distribution"]) for i in todo]


def _seal(ckpt, out: Path, i: int, entry: dict, res: dict) -> dict:
    """Write an entry's files (atomically) and then its checkpoint line; a failed entry gets its line only."""
    from plir_twin.library.store import write_entry_arrays

    if "error" in res:
        return ckpt.add({"x": [i], "id": entry["id"], "error": res["error"], "entry": entry, "build_s": res.get("build_s", 0.0)})
    e = write_entry_arrays(out, entry["id"], entry["class"], entry["dimensions"], entry["gripper"], res["arrays"], res["metrics"], res["status"],
                           res["marks"])
    return ckpt.add({"x": [i], "id": entry["id"], "index": e.index_json(), "npz_sha": _sha(out / e.command_file),
                     "json_sha": _sha(out / e.metrics_file), "build_s": res["metrics"]["build_s"]})


def _run(spec: dict, out: Path, p: Params, entries: list[dict], resume: bool, workers, scheduler, progress) -> tuple[dict, int, dict]:
    """Compute what the checkpoint lacks: (the sealed lines by entry number, how many were reused, the checkpoint's report)."""
    from plir_twin.library.compute import compute_entry
    from plir_twin.optimise.checkpoint import Checkpoint
    from plir_twin.optimise.executors import map_tasks

    fp = fingerprint(spec, p)
    ckpt = Checkpoint(out / "checkpoint.jsonl", fp, resume, _EntryGrid(fp, [e["id"] for e in entries], out), header={"kind": "plir library build"})
    try:
        done = {rec["x"][0]: rec for rec in ckpt.done.values()}
        reused = len(done)
        todo = [i for i in range(len(entries)) if i not in done]
        with task(progress, len(todo), "library entries") as bar:
            results = map_tasks(compute_entry, _tasks(spec, entries, todo, p), workers=workers, scheduler=scheduler,
                                what=f"the entries finished so far are sealed in {out / 'checkpoint.jsonl'}: --resume computes only the rest")
            for j, res in results:
                i = todo[j]
                done[i] = _seal(ckpt, out, i, entries[i], res)
                bar.update(1)
        return done, reused, ckpt.report()
    finally:
        ckpt.close()


def _summary(spec: dict, out: Path, entries: list[dict], done: dict, reused: int, where: str, t0: float) -> dict:
    from plir_twin.library.store import entry_from_index

    stored = [entry_from_index(done[i]["index"], out) for i in range(len(entries)) if "index" in done[i]]
    failed = [{**done[i]["entry"], "error": done[i]["error"], "build_s": done[i].get("build_s", 0.0)} for i in range(len(entries))
              if "error" in done[i]]
    marked = [e for e in stored if e.status == "marked"]
    robust = [e for e in stored if e.metrics.get("robust", {}).get("used")]
    per_class: dict[str, float] = {}
    for cls, t in [(e.cls, e.metrics["build_s"]) for e in stored] + [(f["class"], f["build_s"]) for f in failed]:
        per_class[cls] = per_class.get(cls, 0.0) + t
    reason = ""
    if marked or failed:
        first = marked[0].marks[0] if marked else failed[0]["error"]
        reason = (f"library {out}: {len(marked)} of {len(entries)} entries marked, {len(failed)} failed (first: "
                  f"{marked[0].id if marked else failed[0]['id']}: {first}); everything is written")
    return {"out": str(out), "entries": len(entries), "computed": len(entries) - reused, "reused": reused, "ok": len(stored) - len(marked),
            "marked": len(marked), "failed": failed, "skipped": skipped_of(spec), "robust_used": len(robust),
            "ok_fraction": (len(stored) - len(marked)) / len(entries) if entries else None, "where": where,
            "build_s": {e.id: e.metrics["build_s"] for e in stored}, "class_build_s": per_class, "wall_s": time.perf_counter() - t0,
            "index": [e.index_json() for e in stored], "failed_reason": reason, "_stored": stored}


def build(spec: dict, out, params: Params | None = None, workers: int | None = None, scheduler: str | None = None, resume: bool = False,
          progress: Progress | None = None, log: Log = silent) -> dict:
    """Build the library of ``spec`` (:func:`read_spec`) into ``out`` (module docstring); returns the summary: ``entries``,
    ``computed``, ``reused`` (from the checkpoint), ``ok``, ``marked``, ``failed``, ``skipped``, ``robust_used``, per-entry
    and per-class ``build_s``, ``files``; ``failed_reason`` is non-empty where an entry is marked or failed (the CLI then
    exits 3, after everything is written)."""
    from plir_twin.library.figures import write_figures
    from plir_twin.library.store import INDEX
    from plir_twin.optimise.checkpoint import _Lock
    from plir_twin.optimise.executors import check_scheduler

    t0 = time.perf_counter()
    out = Path(out)
    p = spec_params(spec, params)
    if scheduler is not None:
        check_scheduler(scheduler)
    _check_folder(out)
    entries = entries_of(spec)
    try:
        lock = _Lock(out)
    except SweepError as exc:
        raise LibraryError(str(exc).replace("another landscape run", "another library build")) from None
    try:
        done, reused, report = _run(spec, out, p, entries, resume, workers, scheduler, progress)
        where = f"the Dask scheduler {scheduler}" if scheduler else f"{workers or 'one per core'} local worker(s)"
        result = _summary(spec, out, entries, done, reused, where, t0)
        stored = result.pop("_stored")
        figures = write_figures(out / "figures", spec, stored)
        write_index(out, p, portable(spec), stored, {"failed": result["failed"], "skipped": result["skipped"]})
    finally:
        lock.release()
    if report["rejected"]:
        log(f"{out / 'checkpoint.jsonl'}: {report['rejected']} line(s) rejected and recomputed ({', '.join(report['reasons'])})")
    result.update(files=[str(out / INDEX)] + [str(f) for f in figures], checkpoint=report)
    return result

