"""One entry point for every log format: detect it, read signals, describe the log."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..exceptions import InputError
from ..signals import SignalSpec
from . import LogFormat, LogSignals, TimeSource, TimeUnit

__all__ = ["MCAP_MAGIC", "ULOG_MAGIC", "detect_format", "log_info", "numeric_fields", "read_signals",
           "with_pairs"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
ULOG_MAGIC = b"ULog\x01\x12\x35"
"""The first seven bytes of a PX4 ULog file (the eighth is the format version)."""


def detect_format(path: Path) -> LogFormat:
    """Tell a log's format from its first bytes (MCAP or ULog magic) or its suffix (``.csv``).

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
    if head.startswith(ULOG_MAGIC):
        return LogFormat.ULOG
    if path.suffix.lower() == ".mcap":
        raise InputError("not an MCAP file (the magic bytes at offset 0 are wrong)", source=str(path))
    if path.suffix.lower() == ".ulg":
        if not head:
            raise InputError("the file is empty (0 bytes)", source=str(path))
        if len(head) < len(ULOG_MAGIC) and ULOG_MAGIC.startswith(head):
            raise InputError(f"the file has only {len(head)} bytes: truncated inside the ULog header",
                             source=str(path))
        raise InputError("not a ULog file (the magic bytes at offset 0 are wrong)", source=str(path))
    if path.suffix.lower() in (".csv", ".txt"):
        return LogFormat.CSV
    raise InputError("unknown log format (expected .mcap, .ulg or .csv)", source=str(path))


def read_signals(path: Path, specs: Sequence[SignalSpec], *, time_column: str | None = None,
                 time_unit: TimeUnit = TimeUnit.S, time_source: TimeSource = TimeSource.LOG) -> LogSignals:
    """Read the signals named by ``specs`` from a log of any known format.

    Parameters
    ----------
    path : Path
        The log.
    specs : sequence of SignalSpec
        The signals to read; selectors are column names (CSV), message paths (MCAP) or
        ``TOPIC[:INSTANCE].FIELD`` (ULog).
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
    if time_source is TimeSource.HEADER:
        how = ("by its time column (--time-column)" if fmt is LogFormat.CSV
               else "by each message's timestamp field")
        raise InputError(f"--time-source header is for MCAP logs (messages with header stamps); a "
                         f"{fmt.value.upper()} log is timed {how}", source=str(path))
    if fmt is LogFormat.ULOG:
        from .ulog_reader import read_ulog_signals

        return read_ulog_signals(Path(path), specs)
    from .csv_reader import read_csv_signals

    return read_csv_signals(Path(path), specs, time_column=time_column, time_unit=time_unit)


def log_info(path: Path, *, time_column: str | None = None, time_unit: TimeUnit = TimeUnit.S) -> dict:
    """Describe a log: its streams, counts, span, rates, the numeric fields usable as selectors, and
    ``pairs``: the likely setpoint/state pairs among them (:func:`with_pairs`).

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

        data = mcap_info(Path(path))
    elif fmt is LogFormat.ULOG:
        from .ulog_reader import ulog_info

        data = ulog_info(Path(path))
    else:
        from .csv_reader import csv_info

        data = csv_info(Path(path), time_column=time_column, time_unit=time_unit)
    return with_pairs(data)


def numeric_fields(data: dict) -> dict[str, list[str]]:
    """The numeric selectors of an info dict, per topic (``""`` for a table's columns).

    Parameters
    ----------
    data : dict
        What a reader's ``*_info`` returns: ``channels`` (each with ``topic`` and ``fields``) and/or
        ``columns`` (each with ``selector`` and ``numeric``).
    """
    topics: dict[str, list[str]] = {}
    for ch in data.get("channels") or []:
        fields = [str(f) for f in ch.get("fields") or []]
        if fields:
            topics.setdefault(str(ch.get("topic", "")), []).extend(fields)
    columns = [str(c.get("selector", c.get("name", ""))) for c in data.get("columns") or []
               if c.get("numeric")]
    if columns:
        topics.setdefault("", []).extend(columns)
    return topics


def with_pairs(data: dict) -> dict:
    """Add ``pairs`` to a reader's info dict: the likely setpoint/state pairs (:mod:`mcs_replay.pairing`).

    Parameters
    ----------
    data : dict
        A reader's info dict (see :func:`numeric_fields`); changed in place.

    Returns
    -------
    dict
        ``data``, with ``pairs``: a list of ``{setpoint, state, name, why}``.
    """
    from ..pairing import find_pairs

    data["pairs"] = [p.as_dict() for p in find_pairs(numeric_fields(data))]
    return data
