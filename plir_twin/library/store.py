"""The manoeuvre library on disk: a versioned directory of stored manoeuvres (issue 29, item 3).

::

    DIR/index.json            {"format": FORMAT, "code_version", "params_hash", "params_changed", "model_hash", "spec", "entries": [...]}
    DIR/entries/<id>.npz      the entry's Command (Command.to_arrays) + the simulated closed-loop path: sim_qpos (K, nq), time_s (K,)
    DIR/entries/<id>.json     its closed-loop and ensemble metrics (docs/manoeuvre-library.md#the-library-directory)
    DIR/figures/*.png         J over each class's dimension grid (plir_twin.library.figures)

Each index entry is ``{"id", "class", "dimensions": {name: value}, "gripper", "command": "entries/<id>.npz", "metrics":
"entries/<id>.json", "status": "ok" | "marked", "marks": [one-line reasons]}``. ``sim_qpos`` holds the full-model joint
positions of every frame of the simulated record as :func:`plir_twin.plan.clearance.record_qpos` gives them for
``ClearanceChecker(boxes, params, gripper).model`` (the boxes add no joints, so any instance's checker takes them): a
query checks the stored simulated path's clearance against a new instance without a rollout.

A library answers only for the parameter set and the model it was built for: :meth:`Library.open` refuses another
(:class:`~plir_twin.exceptions.LibraryError`, exit 2) naming the parameters that differ, since an identified robot
needs its own library. Every file is written atomically (:mod:`plir_twin.io`).
"""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plir_twin.exceptions import LibraryError
from plir_twin.io import write_bytes_atomic, write_json_atomic
from plir_twin.params import Params
from plir_twin.trajectory.command import Command

FORMAT = "plir-library/1"
INDEX = "index.json"
ENTRIES = "entries"
STATUSES = ("ok", "marked")


def _git_commit() -> str | None:
    """The git commit of the package's checkout, None outside one (an installed wheel)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else None


def code_version() -> dict:
    """``{"version": plir_twin.__version__, "commit": the git commit or None}``."""
    from plir_twin import __version__

    return {"version": __version__, "commit": _git_commit()}


def params_hash(params: Params) -> str:
    """sha256 of every parameter's value (all of them, defaults included, at full precision)."""
    values = {k: repr(float(params[k])) for k in sorted(params)}
    return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()


def model_hash(params: Params) -> str:
    """sha256 of the compiled model's XML (MjSpec.to_xml) of both configurations, front then rear."""
    from plir_twin.model.twin import Twin

    h = hashlib.sha256()
    for gripper in ("front", "rear"):
        spec = Twin(params, gripper).spec()
        spec.compile()
        h.update(spec.to_xml().encode())
    return h.hexdigest()


@dataclass
class Entry:
    """One stored manoeuvre: its index fields (``cls`` is the index's "class"), its metrics JSON and the library's
    directory ``path``; :meth:`command` and :meth:`sim_qpos` read its NPZ."""

    id: str
    cls: str
    dimensions: dict[str, float]
    gripper: str
    command_file: str
    metrics_file: str
    status: str
    marks: list[str]
    metrics: dict = field(default_factory=dict)
    path: Path = Path(".")

    @property
    def npz_path(self) -> Path:
        return self.path / self.command_file

    def _arrays(self) -> dict:
        try:
            with np.load(self.npz_path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise LibraryError(f"{self.npz_path}: entry {self.id}'s command cannot be read ({exc})") from None

    def command(self) -> Command:
        """The stored Command, exactly as built (:meth:`Command.from_arrays`)."""
        return Command.from_arrays(self._arrays())

    def sim_qpos(self) -> np.ndarray:
        """(K, nq) the simulated closed-loop path's full-model joint positions (module docstring)."""
        return self._arrays()["sim_qpos"]

    def time_s(self) -> np.ndarray:
        """(K,) the simulated record's times (s), lead-in hold included."""
        return self._arrays()["time_s"]

    def index_json(self) -> dict:
        return {"id": self.id, "class": self.cls, "dimensions": dict(self.dimensions), "gripper": self.gripper,
                "command": self.command_file, "metrics": self.metrics_file, "status": self.status, "marks": list(self.marks)}


def entry_from_index(raw: dict, root: Path, load_metrics: bool = True) -> Entry:
    """An :class:`Entry` from its index JSON (its metrics read from ``root``)."""
    try:
        e = Entry(str(raw["id"]), str(raw["class"]), {k: float(v) for k, v in raw["dimensions"].items()}, str(raw["gripper"]),
                  str(raw["command"]), str(raw["metrics"]), str(raw["status"]), [str(m) for m in raw["marks"]], path=root)
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise LibraryError(f"{root / INDEX}: an entry lacks or mistypes {exc} ({str(raw)[:80]})") from None
    if e.status not in STATUSES:
        raise LibraryError(f"{root / INDEX}: entry {e.id}: status must be one of {', '.join(STATUSES)}, got {e.status!r}")
    if load_metrics:
        try:
            e.metrics = json.loads((root / e.metrics_file).read_text())
        except (OSError, ValueError) as exc:
            raise LibraryError(f"{root / e.metrics_file}: entry {e.id}'s metrics cannot be read ({exc})") from None
    return e


def _read_index(root: Path) -> dict:
    path = root / INDEX
    if not root.is_dir():
        raise LibraryError(f"{root}: no such library directory")
    try:
        index = json.loads(path.read_text())
    except FileNotFoundError:
        raise LibraryError(f"{root}: not a manoeuvre library (no {INDEX})") from None
    except (OSError, ValueError) as exc:
        raise LibraryError(f"{path}: cannot be read as a library index ({exc})") from None
    if not isinstance(index, dict) or index.get("format") != FORMAT:
        got = index.get("format") if isinstance(index, dict) else None
        raise LibraryError(f"{path}: format {got!r} is not a manoeuvre library's ({FORMAT!r})")
    for key in ("params_hash", "params_changed", "model_hash", "spec", "entries"):
        if key not in index:
            raise LibraryError(f"{path}: {key}: missing")
    return index


def params_difference(built: dict, asked: dict) -> list[str]:
    """'name: library V1, asked V2' for every parameter whose changed values differ (a default is written 'default')."""
    out = []
    for name in sorted(set(built) | set(asked)):
        a, b = built.get(name), asked.get(name)
        if a != b:
            out.append(f"{name}: library {'default' if a is None else f'{a:g}'}, asked {'default' if b is None else f'{b:g}'}")
    return out


def check_params(index: dict, params: Params, where: str) -> None:
    """LibraryError unless the index was built for ``params`` and this code's model (names what differs)."""
    diff = params_difference(index["params_changed"], params.changed())
    if diff or index["params_hash"] != params_hash(params):
        what = "; ".join(diff) if diff else "the same changed values over different defaults (another code version)"
        raise LibraryError(f"{where}: built for another parameter set ({what}); params hash {index['params_hash'][:12]}, asked "
                           f"{params_hash(params)[:12]}; model hash {index['model_hash'][:12]}: build a library for this robot "
                           "(plir library build --params ...)")
    mh = model_hash(params)
    if index["model_hash"] != mh:
        raise LibraryError(f"{where}: built for another model (model hash {index['model_hash'][:12]}, this code's {mh[:12]}; library "
                           f"code {index.get('code_version')}): rebuild it with this version")


class Library:
    """An opened library (:meth:`open`): its ``index``, ``spec`` and ``entries``."""

    def __init__(self, root: Path, index: dict, entries: list[Entry]):
        self.path, self.index, self.entries = root, index, entries

    @property
    def spec(self) -> dict:
        return self.index["spec"]

    @classmethod
    def open(cls, path: str | Path, params: Params) -> "Library":
        """The library at ``path`` if it was built for ``params`` and this model (else LibraryError, exit 2)."""
        root = Path(path)
        index = _read_index(root)
        check_params(index, params, str(root))
        return cls(root, index, [entry_from_index(e, root) for e in index["entries"]])

    def entries_of(self, class_key: str, gripper: str) -> list[Entry]:
        return [e for e in self.entries if e.cls == class_key and e.gripper == gripper]

    def __repr__(self) -> str:
        return f"Library({self.path}, {len(self.entries)} entries)"


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def sim_qpos(sim_record, params: Params | None = None) -> np.ndarray:
    """(K, nq) full-model joint positions of every frame of ``sim_record`` (module docstring)."""
    from plir_twin.plan.clearance import ClearanceChecker, record_qpos

    checker = ClearanceChecker([], params if params is not None else Params(), sim_record.gripper)
    return np.asarray(record_qpos(checker.model, sim_record), np.float64)


def command_arrays(command: Command, sim_record, params: Params | None = None) -> dict[str, np.ndarray]:
    """An entry's NPZ arrays: ``command.to_arrays()``, ``sim_qpos`` (K, nq) and ``time_s`` (K,) of ``sim_record``."""
    return {**command.to_arrays(), "sim_qpos": sim_qpos(sim_record, params), "time_s": np.asarray(sim_record.time_s, np.float64)}


def write_entry_arrays(folder, entry_id: str, cls, dims: dict, gripper: str, arrays: dict, metrics: dict, status: str,
                       marks: list[str]) -> Entry:
    """:func:`write_entry` with the NPZ's arrays already made (:func:`command_arrays`, e.g. by a build's worker)."""
    if status not in STATUSES:
        raise LibraryError(f"entry {entry_id}: status must be one of {', '.join(STATUSES)}, got {status!r}")
    root = Path(folder)
    npz, js = f"{ENTRIES}/{entry_id}.npz", f"{ENTRIES}/{entry_id}.json"
    write_bytes_atomic(root / npz, _npz_bytes(arrays))
    write_json_atomic(root / js, metrics)
    key = getattr(cls, "key", cls)
    return Entry(entry_id, str(key), {k: float(v) for k, v in dims.items()}, gripper, npz, js, status, list(marks), dict(metrics), root)


def write_entry(folder, entry_id: str, cls, dims: dict, gripper: str, command: Command, sim_record, metrics: dict, status: str,
                marks: list[str], params: Params | None = None) -> Entry:
    """``folder/entries/<id>.npz`` (the command, the simulated path) and ``<id>.json`` (``metrics``), each atomically;
    returns the entry (its :meth:`Entry.index_json` is its index line). ``cls``: the class or its key."""
    if status not in STATUSES:
        raise LibraryError(f"entry {entry_id}: status must be one of {', '.join(STATUSES)}, got {status!r}")
    return write_entry_arrays(folder, entry_id, cls, dims, gripper, command_arrays(command, sim_record, params), metrics, status, marks)


def index_document(params: Params, spec: dict, entries: list) -> dict:
    """The index.json document (module docstring); ``entries``: Entry objects or their index JSON."""
    return {"format": FORMAT, "code_version": code_version(), "params_hash": params_hash(params), "params_changed": params.changed(),
            "model_hash": model_hash(params), "spec": spec,
            "entries": [e.index_json() if isinstance(e, Entry) else e for e in entries]}


def write_index(folder, params: Params, spec: dict, entries: list, extra: dict | None = None) -> Path:
    """``folder/index.json``, atomically; ``extra``: more keys (a build's ``failed`` and ``skipped``)."""
    return write_json_atomic(Path(folder) / INDEX, {**index_document(params, spec, entries), **(extra or {})})
