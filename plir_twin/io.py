"""Atomic file writing: a reader never sees a half-written output."""

from __future__ import annotations

import json
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any


_UMASK = os.umask(0)
os.umask(_UMASK)
OUTPUT_MODE = 0o666 & ~_UMASK  # what open() would have given: the mode of every output file


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), OUTPUT_MODE)  # mkstemp makes 0600; outputs get the usual mode
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def read_text(path: str | Path, kind: str, error: type[Exception]) -> str:
    """A UTF-8 text file, raising ``error`` with one line naming the file (``kind``: "overlay", "lab log")."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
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
