"""How far the reading of a log is, for the progress the CLI shows: the readers register the files they read.

A job that wants to show how far a stage is opens :func:`watch_reading`; inside it, a reader that streams a
file through an open file object (:func:`~mcs_replay.io.mcap_records.iter_mcap`: every MCAP read, and the
input's pass-through when the augmented MCAP is written) calls :func:`watch_file` once with it. The
progress display asks :meth:`ReadWatch.fraction` from its own thread, a few times a second: the position of
the newest file registered over its size. Nothing is counted on the reading path itself (a ``tell()`` when
asked), and with no watch open :func:`watch_file` does nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from contextvars import ContextVar
from typing import Any

__all__ = ["ReadWatch", "watch_file", "watch_reading"]


class ReadWatch:
    """The files a stage reads, and how far it is in the newest of them."""

    def __init__(self) -> None:
        self._file: Any = None
        self._size = 0

    def add(self, f: Any, size: int) -> None:
        """Follow ``f`` from now on (a file object with ``tell()``, ``size`` bytes long).

        Parameters
        ----------
        f : file object
            Open for reading.
        size : int
            Its size, bytes.
        """
        self._file, self._size = f, int(size)

    def fraction(self) -> float | None:
        """How far the newest file is read, 0 to 1; None while no file is registered (or it is empty).

        Returns
        -------
        float or None
            ``tell() / size``; 1.0 once the file is closed.
        """
        f, size = self._file, self._size
        if f is None or size <= 0:
            return None
        try:
            return min(1.0, max(0.0, f.tell() / size))
        except (ValueError, OSError):  # closed: read to its end (or given up; the stage ends anyway)
            return 1.0


_WATCH: ContextVar[ReadWatch | None] = ContextVar("mcs_replay_read_watch", default=None)


@contextlib.contextmanager
def watch_reading() -> Iterator[ReadWatch]:
    """Collect the files the readers open inside the ``with`` (this thread's context).

    Yields
    ------
    ReadWatch
        Ask it :meth:`~ReadWatch.fraction` from any thread.
    """
    watch = ReadWatch()
    token = _WATCH.set(watch)
    try:
        yield watch
    finally:
        _WATCH.reset(token)


def watch_file(f: Any, size: int) -> None:
    """Register a file a reader is about to stream (nothing without :func:`watch_reading`).

    Parameters
    ----------
    f : file object
        Open for reading, its position advancing as it is read.
    size : int
        Its size, bytes.
    """
    watch = _WATCH.get()
    if watch is not None:
        watch.add(f, size)
