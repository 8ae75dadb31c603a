"""Progress and log messages from library code, which never prints.

A long-running library function takes an optional ``progress`` argument, a :class:`Progress`, and
reports through it: :meth:`~Progress.start` with the number of steps and a short description,
:meth:`~Progress.update` as steps finish (keywords are a postfix to show beside the count, e.g. the
best cost so far), :meth:`~Progress.close` when it is done. ``None`` means :data:`NULL`, which shows
nothing. One :class:`Progress` may be started again after it is closed (one task after another).
The ``plir`` command draws it as a bar on stderr (:mod:`plir_twin.apps.progress_bar`).

Step messages (one line each, e.g. ``"[2/5] front gripper: ITO"``) go to a ``log`` argument, a
callable taking one string; :func:`silent` (the default) drops them, the command line passes
``print``.

    with task(progress, len(points), "points") as bar:
        for p in points:
            ...
            bar.update(best=cost)
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator, Protocol, runtime_checkable

Log = Callable[[str], None]


@runtime_checkable
class Progress(Protocol):
    """What a library function reports its progress to."""

    def start(self, total: int | None, desc: str = "") -> None:
        """A task of ``total`` steps (None: unknown) begins; ``desc`` says what is counted."""

    def update(self, n: int = 1, **postfix) -> None:
        """``n`` more steps are done; ``postfix``: values to show beside the count (e.g. ``best=0.41``)."""

    def close(self) -> None:
        """The task is over (also after an error)."""


class NullProgress:
    """The silent :class:`Progress`: every call does nothing."""

    def start(self, total: int | None, desc: str = "") -> None:
        pass

    def update(self, n: int = 1, **postfix) -> None:
        pass

    def close(self) -> None:
        pass


#: The default progress: shows nothing.
NULL = NullProgress()


def silent(message: str) -> None:
    """The default ``log``: drops the message."""


def resolve(progress: Progress | None) -> Progress:
    """``progress``, or :data:`NULL` for None."""
    return NULL if progress is None else progress


@contextmanager
def task(progress: Progress | None, total: int | None, desc: str = "") -> Iterator[Progress]:
    """Start a task on ``progress`` (None: :data:`NULL`), yield it, and close it however the block ends."""
    p = resolve(progress)
    p.start(total, desc)
    try:
        yield p
    finally:
        p.close()
