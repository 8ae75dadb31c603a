"""Atomic file writing: a reader never sees a half-written output."""

from __future__ import annotations

import json
import math
import os
import re
import stat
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


_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symbolic link"))


def _not_a_folder(path: Path) -> Path:
    """The first of ``path``'s parents that exists and is not a folder (what a NotADirectoryError meant)."""
    return next((p for p in reversed(path.parents) if p.exists() and not p.is_dir()), path.parent)


def _lstat(path: Path, verb: str) -> os.stat_result | None:
    """``os.lstat(path)``, None where nothing is there; an OutputError ("``verb`` PATH: ...") where it cannot be looked at."""
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        raise OutputError(f"{verb} {path}: {_not_a_folder(path)} is not a folder") from None
    except OSError as exc:
        raise output_error(path, exc) from exc


def check_replaceable(path: str | Path) -> Path:
    """``path`` as an output that may be written by a rename over it: absent, or a regular file.

    A device node (``/dev/null``), a FIFO, a socket, a folder or a symbolic link at an output path is never replaced
    (a rename would silently swap a machine's ``/dev/null`` for a regular file when run as root): raises
    :class:`~plir_twin.exceptions.OutputError` naming ``path`` and what is there.
    """
    path = Path(path)
    st = _lstat(path, "cannot write")
    if st is None:
        return path
    mode = st.st_mode
    if stat.S_ISREG(mode):
        return path
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise OutputError(f"cannot write {path}: it is {kind}, not a regular file (only a regular file or a new path is replaced)")


def check_writable_folder(folder: str | Path) -> Path:
    """Make ``folder`` (and its parents) and prove a file can be created in it, before any work that writes there:
    raises :class:`~plir_twin.exceptions.OutputError` naming the folder (read-only, not a folder, no permission)."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".plir-write-check.", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        reason = exc.strerror or exc.__class__.__name__
        if isinstance(exc, FileExistsError) or (exc.filename and not Path(exc.filename).is_dir() and Path(exc.filename).exists()):
            reason = f"{exc.filename} is not a folder"
        raise OutputError(f"cannot write into {folder}: {reason}") from None
    return folder


def _writable_place(folder: Path, output: Path) -> None:
    """``folder``, or where it would be made (its nearest existing parent), is a folder this process may create files in;
    else an :class:`~plir_twin.exceptions.OutputError` naming ``output``. Nothing is made."""
    p = folder if str(folder) else Path(".")
    while True:
        try:
            st = os.stat(p)  # a link to a folder is a folder to write into
            break
        except FileNotFoundError:
            if p.parent == p:
                raise OutputError(f"cannot write {output}: no folder {p} to make it in") from None
            p = p.parent
        except NotADirectoryError:
            raise OutputError(f"cannot write {output}: {_not_a_folder(p)} is not a folder") from None
        except OSError as exc:
            raise output_error(output, exc) from exc
    if not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"cannot write {output}: {p} is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {output}: {p} is not writable (permission denied, or a read-only file system)")


def check_output_file(path: str | Path) -> Path:
    """Before the work: ``path`` is an output file that can be written (:func:`check_replaceable`: absent or a regular
    file, never a device, FIFO, socket, folder or link; its folder exists or can be made, and is writable). Writes
    nothing; raises :class:`~plir_twin.exceptions.OutputError` naming ``path``."""
    path = check_replaceable(path)
    _writable_place(path.parent, path)
    return path


def check_output_dir(folder: str | Path, names: tuple[str, ...] = ()) -> Path:
    """Before the work: ``folder`` is an output folder that can be written (absent and makeable, or a writable folder),
    and each of the files ``names`` it will get is absent or a regular file (:func:`check_replaceable`). Writes nothing;
    raises :class:`~plir_twin.exceptions.OutputError` naming the first file it would write (``folder`` without ``names``)."""
    folder = Path(folder)
    first = folder / names[0] if names else folder
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        raise OutputError(f"cannot write {first}: {_not_a_folder(folder)} is not a folder") from None
    except OSError as exc:
        raise output_error(first, exc) from exc
    if st is None:
        _writable_place(folder.parent, first)
        return folder
    if not stat.S_ISDIR(st.st_mode):
        kind = next((name for test, name in _KINDS if test(st.st_mode)), "a file")
        raise OutputError(f"cannot write {first}: {folder} is {kind}, not a folder")
    _writable_place(folder, first)
    for name in names:
        check_replaceable(folder / name)
    return folder


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    Raises :class:`~plir_twin.exceptions.OutputError` naming ``path`` where the operating system refuses
    (a folder that cannot be made, a path that is a directory, a read-only or full disk), and where ``path``
    holds anything but a regular file (:func:`check_replaceable`: checked before and again just before the rename).
    """
    path = Path(path)
    check_replaceable(path)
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
        check_replaceable(path)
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


#: The largest TOML input read (bytes): scenarios, overlays and distributions are a few kB; identified.toml a few more.
MAX_TOML_BYTES = 1 << 20
#: The deepest nesting of arrays, inline tables and dotted keys in a TOML input: the formats need 3 (a list of
#: waypoints in a table); tomllib parses nesting by recursion, so 5000 ``[`` would end in a RecursionError.
MAX_TOML_DEPTH = 32


def _toml_depth(text: str) -> tuple[int, int]:
    """The deepest nesting of ``[``/``{`` in TOML ``text`` outside strings and comments, and the line where it is
    (1-based). Table headers count as one or two; an unbalanced bracket is left to the parser."""
    depth = worst = 0
    worst_line = line = 1
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            j = i + len(quote)
            while j < n and not text.startswith(quote, j):
                if c == '"' and text[j] == "\\":
                    j += 1
                elif text[j] == "\n":
                    if len(quote) == 1:
                        break  # an unterminated string: the parser says so
                    line += 1
                j += 1
            i = j + len(quote) if j < n and text.startswith(quote, j) else j
            continue
        elif c in "[{":
            depth += 1
            if depth > worst:
                worst, worst_line = depth, line
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return worst, worst_line


def read_toml(path: str | Path, kind: str, error: type[Exception]) -> dict:
    """Parse a TOML file, raising ``error`` with one line naming the file (``kind``: "overlay", "scenario").

    Bounded before parsing: a file larger than :data:`MAX_TOML_BYTES`, or nested deeper than
    :data:`MAX_TOML_DEPTH` (arrays, inline tables, dotted keys), is refused naming the file (and the line).
    """
    p = Path(path)
    try:
        size = p.stat().st_size if p.is_file() else 0
    except OSError:
        size = 0  # read_text names the reason
    if size > MAX_TOML_BYTES:
        raise error(f"{p}: {kind} file of {size} bytes, more than the {MAX_TOML_BYTES} bytes a {kind} file may have")
    text = read_text(p, kind, error)
    if len(text) > MAX_TOML_BYTES:
        raise error(f"{p}: {kind} file of more than {MAX_TOML_BYTES} bytes")
    return parse_toml(text, str(p), error)


def parse_toml(text: str, source: str, error: type[Exception]) -> dict:
    """TOML ``text`` parsed with the nesting bound of :func:`read_toml` (``source`` names it in the error)."""
    depth, line = _toml_depth(text)
    dotted = max((len(k.split(".")) for k in _dotted_keys(text)), default=0)
    if depth > MAX_TOML_DEPTH or dotted > MAX_TOML_DEPTH:
        where = f"line {line}: nesting {depth} deep" if depth > MAX_TOML_DEPTH else f"a key of {dotted} dotted parts"
        raise error(f"{source}: {where}, more than the {MAX_TOML_DEPTH} levels a TOML input may have")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: not valid TOML ({exc})") from None
    except RecursionError:  # not reached within MAX_TOML_DEPTH; kept so that no traceback can escape
        raise error(f"{source}: nested too deeply to parse") from None


_BARE_CHAIN = re.compile(r"^\s*\[*\s*([A-Za-z0-9_-]+(?:\s*\.\s*[A-Za-z0-9_-]+)+)\s*(?:\]*\s*$|=)")


def _dotted_keys(text: str):
    """Each line's dotted bare key (``a.b.c = 1``, ``[a.b.c]``): enough to bound the nesting that dotted keys make."""
    for raw in text.splitlines():
        m = _BARE_CHAIN.match(raw)
        if m:
            yield m.group(1).replace(" ", "")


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


def _ours(name: str, patterns: tuple[str, ...]) -> bool:
    import fnmatch

    return any(fnmatch.fnmatchcase(name, pat) for pat in patterns) or (name.startswith(".") and name.endswith((".tmp", ".mp4")))


def check_output_folder(folder: str | Path, patterns: tuple[str, ...]) -> Path:
    """Refuse, before any work, an output folder that a run may not replace as a whole: one that exists and is not a
    folder (or is a symbolic link), or that holds anything but a previous run's outputs (regular files matching
    ``patterns``, e.g. ``("*.png", "metrics.json")``, with the ``metrics.json`` a finished run writes last). So that
    ``--out ~`` never swaps a home folder away. Raises :class:`~plir_twin.exceptions.OutputError` naming the entry."""
    folder = Path(folder)
    st = _lstat(folder, "cannot write into")
    if st is None:
        return folder
    if not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"cannot write into {folder}: it is {next((n for t, n in _KINDS if t(st.st_mode)), 'a file')}, not a folder")
    try:
        entries = list(os.scandir(folder))
    except OSError as exc:
        raise output_error(folder, exc) from exc
    if not entries:
        return folder
    for e in entries:
        if not e.is_file(follow_symlinks=False) or not _ours(e.name, patterns):
            raise OutputError(f"cannot write into {folder}: it holds {e.name}, which is not an output of this run "
                              "(a finished run's folder is replaced as a whole: give a new or empty folder)")
    if not (folder / "metrics.json").is_file():
        raise OutputError(f"cannot write into {folder}: it holds files but no metrics.json, so it is not a finished run's "
                          "output (give a new or empty folder, or remove it)")
    return folder


def _pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine (one we may not signal exists too)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale_staging(folder: Path) -> list[tuple[str, Path]]:
    """The staging folders (``.NAME.partial-PID-XXXX``) and swap folders (``.NAME.old-PID-XXXX``) of ``folder`` left by a
    process that no longer runs (a SIGKILL, a power cut): real folders, not links, owned by this user, whose PID is
    dead. Anything else beside ``folder`` (another name, a live process's, a link, another user's) is not listed."""
    pattern = re.compile(rf"^\.{re.escape(folder.name)}\.(partial|old)-(\d+)-[A-Za-z0-9_]+$")
    try:
        entries = list(os.scandir(folder.parent))
    except OSError:
        return []
    out = []
    for e in entries:
        m = pattern.match(e.name)
        if not m or not e.is_dir(follow_symlinks=False) or int(m.group(2)) == os.getpid() or _pid_alive(int(m.group(2))):
            continue
        try:
            if e.stat(follow_symlinks=False).st_uid != os.getuid():
                continue
        except OSError:
            continue
        out.append((m.group(1), Path(e.path)))
    return out


def remove_stale_staging(folder: str | Path) -> list[Path]:
    """Clean up what a killed :class:`StagedFolder` run left beside ``folder`` (:func:`_stale_staging`); returns what was
    removed. A staging folder is an unfinished run: removed. A swap folder holds the previous run, moved aside by a
    commit that was killed before it finished: put back as ``folder`` if ``folder`` is missing, else removed."""
    import shutil

    folder = Path(folder)
    stale = _stale_staging(folder)
    for kind, path in sorted(stale, key=lambda kp: kp[0] != "old"):  # a swap folder first: it may hold the only run
        if kind == "old" and not os.path.lexists(folder) and (path / "run").is_dir():
            os.replace(path / "run", folder)
        shutil.rmtree(path, ignore_errors=True)
    return [path for _, path in stale]


class StagedFolder:
    """An output folder written as a whole: the run writes into a fresh hidden sibling (``.NAME.partial-PID-XXXX``, made
    at once, so an unwritable place fails before the work), which :meth:`commit` swaps in for ``folder`` when the run is
    complete; :meth:`discard` (an error, an interrupt) removes it and leaves ``folder`` as it was. A folder never
    mixes two runs. Use as a context manager: committed on a clean exit, discarded on any exception. A run killed
    outright (SIGKILL) cannot discard: the next StagedFolder of the same ``folder`` removes what it left
    (:func:`remove_stale_staging`; the paths in :attr:`removed`), and nothing else."""

    def __init__(self, folder: str | Path, patterns: tuple[str, ...]):
        self.folder = check_output_folder(folder, patterns)
        parent = self.folder.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.removed = remove_stale_staging(self.folder)
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.folder.name}.partial-{os.getpid()}-", dir=parent))
            os.chmod(self.path, 0o777 & ~_UMASK)  # mkdtemp makes 0700; the folder gets the usual mode
        except OSError as exc:
            raise OutputError(f"cannot write into {self.folder}: {exc.strerror or exc.__class__.__name__}"
                              + (f": {exc.filename}" if exc.filename else "")) from None

    def final(self, path: str | Path) -> Path:
        """Where ``path`` (a file in the staging folder) lies once committed."""
        p = Path(path)
        try:
            return self.folder / p.relative_to(self.path)
        except ValueError:
            return p

    def commit(self) -> Path:
        import shutil

        old = None
        try:
            if os.path.lexists(self.folder):
                check_output_folder(self.folder, ("*",))  # still a folder (and not a link) at the end
                old = Path(tempfile.mkdtemp(prefix=f".{self.folder.name}.old-{os.getpid()}-", dir=self.folder.parent))
                os.replace(self.folder, old / "run")
            os.replace(self.path, self.folder)
        except OSError as exc:
            self.discard()
            raise output_error(self.folder, exc) from exc
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        return self.folder

    def discard(self) -> None:
        import shutil

        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> "StagedFolder":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
