"""The command line's :class:`~plir_twin.progress.Progress`: a tqdm bar on stderr.

Each task started on it is one bar with its count, rate and ETA, and the postfix of the last
update (e.g. the best cost so far). Nothing is drawn when stderr is not a terminal (a pipe, a log
file, a test) or when the command asked to be quiet, so redirected output stays clean.
"""

from __future__ import annotations

import sys
from typing import TextIO


class Bar:
    """A :class:`~plir_twin.progress.Progress` drawn with tqdm on ``stream`` (default stderr)."""

    def __init__(self, stream: TextIO | None = None, quiet: bool = False):
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet or not _isatty(self.stream)
        self._bar = None

    def start(self, total: int | None, desc: str = "") -> None:
        self.close()
        if self.quiet:
            return
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=f"  {desc}" if desc else None, file=self.stream, dynamic_ncols=True, leave=True)

    def update(self, n: int = 1, **postfix) -> None:
        if self._bar is None:
            return
        if postfix:
            self._bar.set_postfix(postfix, refresh=False)
        self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False
