"""Atomic file writing: a reader never sees a half-written output."""

from __future__ import annotations

import json
import math
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from plir_twin.exceptions import OutputError

_UMASK = os.umask(0)
os.umask(_UMASK)
OUTPUT_MODE = 0o666 & ~_UMASK  # what open() would have given: the mode of every output file


def output_error(path: str | Path, exc: OSError) -> OutputError:
    """The :class:`~plir_twin.exceptions.OutputError` for an ``OSError`` met while writing ``path``: one
    line naming the output and the reason (and the folder that failed, when that is not the output)."""
    path = Path(path)
    reason = exc.strerror or str(exc) or exc.__class__.__name__
    if exc.filename and Path(exc.filename) in path.parents:
        reason = f"{exc.filename} is not a folder" if isinstance(exc, FileExistsError) else f"{reason}: {exc.filename}"
    return OutputError(f"cannot write {path}: {reason}")


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Raises :class:`~plir_twin.exceptions.OutputError` naming ``path`` where the operating system refuses
    (a folder that cannot be made, a path that is a directory, a read-only or full disk).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise output_error(path, exc) from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), OUTPUT_MODE)  # mkstemp makes 0600; outputs get the usual mode
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise output_error(path, exc) from exc
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    """``obj`` as indented JSON; a non-finite number in it is refused (:func:`dumps_finite`), naming ``path``."""
    return write_text_atomic(path, dumps_finite(obj, str(path), indent=2) + "\n")


def non_finite(obj: Any, where: str = "") -> tuple[str, float] | None:
    """The first non-finite float in a JSON-like document, as (its key path, e.g. ``starts[0].cost``, value); None if none."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (where or "(the document)", obj)
    if isinstance(obj, dict):
        for k, v in obj.items():
            hit = non_finite(v, f"{where}.{k}" if where else str(k))
            if hit:
                return hit
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            hit = non_finite(v, f"{where}[{i}]")
            if hit:
                return hit
    return None


def dumps_finite(obj: Any, output: str, **kwargs) -> str:
    """``json.dumps(obj, allow_nan=False, **kwargs)``: JSON has no NaN or infinity, so a document holding one is
    refused with :class:`~plir_twin.exceptions.OutputError` naming ``output`` and the key of the value, rather than
    written as the non-standard ``NaN``/``Infinity`` that other JSON readers reject."""
    try:
        return json.dumps(obj, allow_nan=False, **kwargs)
    except ValueError:
        hit = non_finite(obj)
        if hit is None:
            raise
        key, value = hit
        raise OutputError(f"cannot write {output}: '{key}' is {value} (JSON holds finite numbers only)") from None


def read_text(path: str | Path, kind: str, error: type[Exception]) -> str:
    """A UTF-8 text file (a leading byte-order mark, as some Windows editors write, is dropped), raising
    ``error`` with one line naming the file (``kind``: "overlay", "lab log")."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise error(f"{p}: {kind} file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{p}: cannot read {kind} file ({exc.__class__.__name__}: {exc})") from None


def read_toml(path: str | Path, kind: str, error: type[Exception]) -> dict:
    """Parse a TOML file, raising ``error`` with one line naming the file (``kind``: "overlay", "scenario")."""
    text = read_text(path, kind, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{Path(path)}: not valid TOML ({exc})") from None


def memo(cache: dict, key, factory, limit: int = 32):
    """``cache[key]``, made by ``factory()`` on a miss; the cache is emptied when it holds ``limit`` entries."""
    hit = cache.get(key)
    if hit is None:
        if len(cache) >= limit:
            cache.clear()
        hit = cache[key] = factory()
    return hit


def finite_number(value, where: str, error: type[Exception]) -> float:
    """A number read from a TOML file as a finite float, else ``error`` naming ``where`` (the key): booleans,
    strings and the like are not numbers, and an integer too large for a float is not finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise error(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise error(f"{where}: must be finite, got an integer of {len(str(value))} digits") from None
    if not math.isfinite(v):
        raise error(f"{where}: must be finite, got {v}")
    return v
