"""One entry point for every log format: detect it, read signals, describe the log."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..exceptions import InputError
from ..signals import SignalSpec
from . import LogFormat, LogSignals, TimeSource, TimeUnit

__all__ = ["MCAP_MAGIC", "detect_format", "log_info", "read_signals"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


def detect_format(path: Path) -> LogFormat:
    """Tell a log's format from its first bytes (MCAP magic) or its suffix (``.csv``).

    Parameters
    ----------
    path : Path
        The log.

    Raises
    ------
    InputError
        If the file does not exist, is not readable or has no known format.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", source=str(path))
    if path.is_dir():
        raise InputError("is a directory, not a log file", source=str(path))
    try:
        with path.open("rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=str(path)) from None
    if head.startswith(b"\x89MCAP"):
        return LogFormat.MCAP
    if path.suffix.lower() == ".mcap":
        raise InputError("not an MCAP file (the magic bytes at offset 0 are wrong)", source=str(path))
    if path.suffix.lower() in (".csv", ".txt"):
        return LogFormat.CSV
    raise InputError("unknown log format (expected .mcap or .csv)", source=str(path))


def read_signals(path: Path, specs: Sequence[SignalSpec], *, time_column: str | None = None,
                 time_unit: TimeUnit = TimeUnit.S, time_source: TimeSource = TimeSource.LOG) -> LogSignals:
    """Read the signals named by ``specs`` from a log of any known format.

    Parameters
    ----------
    path : Path
        The log.
    specs : sequence of SignalSpec
        The signals to read; selectors are column names (CSV) or message paths (MCAP).
    time_column : str, optional
        CSV only: the time column.
    time_unit : TimeUnit
        CSV only: the time column's unit.
    time_source : TimeSource
        MCAP only: each sample at its message's log_time (``LOG``) or at the message's
        own header stamp (``HEADER``).

    Raises
    ------
    InputError
        If the log cannot be read, or ``HEADER`` is asked of a CSV log (it has one time column).
    """
    fmt = detect_format(path)
    time_source = TimeSource(time_source)
    if fmt is LogFormat.MCAP:
        from .mcap_reader import read_mcap_signals

        return read_mcap_signals(Path(path), specs, time_source=time_source)
    if time_source is TimeSource.HEADER and fmt is LogFormat.CSV:
        raise InputError("--time-source header is for MCAP logs (messages with header stamps); a CSV log "
                         "is timed by its time column (--time-column)", source=str(path))
    from .csv_reader import read_csv_signals

    return read_csv_signals(Path(path), specs, time_column=time_column, time_unit=time_unit)


def log_info(path: Path, *, time_column: str | None = None, time_unit: TimeUnit = TimeUnit.S) -> dict:
    """Describe a log: its streams, counts, span, rates and the numeric fields usable as selectors.

    Parameters
    ----------
    path : Path
        The log.
    time_column : str, optional
        CSV only: the time column.
    time_unit : TimeUnit
        CSV only: the time column's unit.
    """
    fmt = detect_format(path)
    if fmt is LogFormat.MCAP:
        from .mcap_reader import mcap_info

        return mcap_info(Path(path))
    from .csv_reader import csv_info

    return csv_info(Path(path), time_column=time_column, time_unit=time_unit)
