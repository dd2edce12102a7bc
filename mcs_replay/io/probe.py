"""A log's duration and data rate, cheaply, before it is read: for the preflight of a job's size.

* CSV: the first and the last row's time (the file's first and last 64 KiB) and the row count
  estimated from the mean length of the first rows;
* MCAP: the summary's statistics (start, end, messages per channel), read from the end of the file;
* ULog, ulog2csv folders, ROS bags and MCAPs without a summary: unknown before reading (None); the
  jobs estimate from the signals read instead (:func:`probe_signals`), still before any generator or
  plant work.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from . import LogSignals, ReadOptions

__all__ = ["LogProbe", "probe_log", "probe_signals"]

_TIME_NAMES = ("t", "time", "timestamp")  # csv_reader.TIME_COLUMNS, without importing pandas
_UNIT_NS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
_CHUNK = 1 << 16


@dataclass(frozen=True)
class LogProbe:
    """What is known of a log's timing before (or without) reading its signals."""

    duration_s: float
    """From the first to the last record, s."""
    data_rate_hz: float | None
    """The highest rate of the data (a CSV's rows, an MCAP channel's messages) per s; None: unknown."""
    how: str
    """Where the figures come from (``the CSV's first and last rows``)."""


def probe_log(path: Path, read: ReadOptions) -> LogProbe | None:
    """The duration and data rate of a CSV or an MCAP with a summary, without reading the data.

    Parameters
    ----------
    path : Path
        The log.
    read : ReadOptions
        How it is read (a CSV's time column and unit).

    Returns
    -------
    LogProbe or None
        None when the format has no cheap way (ULog, bags, an MCAP without statistics) or the file is
        not as expected: the reader will say what is wrong.
    """
    path = Path(path)
    try:
        if path.is_dir():
            return None
        with path.open("rb") as f:
            magic = f.read(8)
        if magic.startswith(b"\x89MCAP"):
            return _probe_mcap(path)
        if path.suffix.lower() == ".csv":
            return _probe_csv(path, read)
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None
    except Exception:  # a damaged summary: the reader says what is wrong
        return None
    return None


def _probe_mcap(path: Path) -> LogProbe | None:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        return None
    st = summary.statistics
    span = (st.message_end_time - st.message_start_time) / 1e9
    if span <= 0:
        return None
    rate = max(st.channel_message_counts.values(), default=0) / span
    return LogProbe(span, rate or None, "the MCAP's summary")


def _probe_csv(path: Path, read: ReadOptions) -> LogProbe | None:
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(_CHUNK)
        f.seek(max(0, size - _CHUNK))
        tail = f.read(_CHUNK)
    lines = [ln for ln in head.decode("utf-8-sig").splitlines() if ln.strip() and not ln.startswith("#")]
    if len(head) == _CHUNK:
        lines = lines[:-1]
    if len(lines) < 3:
        return None
    sep = max((",", "\t", ";"), key=lambda d: len(next(csv.reader([lines[0]], delimiter=d))))
    header = [c.strip() for c in next(csv.reader([lines[0]], delimiter=sep))]
    want = read.time_column
    if want is not None:
        col = header.index(want) if want in header else None
    else:
        col = next((i for i, c in enumerate(header) if c.lower() in _TIME_NAMES), None)
    if col is None:
        return None
    last = next(ln for ln in reversed(tail.decode("utf-8", errors="replace").splitlines()) if ln.strip())

    def time_of(line: str) -> float:
        cell = next(csv.reader([line], delimiter=sep))[col].strip()
        return float(cell.replace(",", ".") if sep == ";" else cell)

    unit = _UNIT_NS[str(getattr(read.time_unit, "value", read.time_unit))]
    t0, t1 = time_of(lines[1]), time_of(last)
    span = (t1 - t0) * unit / 1e9
    if not span > 0:
        return None
    body = len(head) - len(lines[0]) - 1 if len(head) < size else size - len(lines[0]) - 1
    per_row = max(1.0, body / max(1, len(lines) - 1))
    rows = len(lines) - 1 if len(head) == size else (size - len(lines[0]) - 1) / per_row
    return LogProbe(span, max(rows - 1, 1) / span, "the CSV's first and last rows")


def probe_signals(log: LogSignals, n_setpoints: int | None = None) -> LogProbe | None:
    """The duration and data rate of a log from the signals read (for the formats :func:`probe_log`
    cannot tell without reading).

    Parameters
    ----------
    log : LogSignals
        What was read.
    n_setpoints : int, optional
        The first this many signals are the setpoints (the rate is theirs); None: every signal.

    Returns
    -------
    LogProbe or None
        None for a log of one instant.
    """
    span = (log.end_ns - log.start_ns) / 1e9
    if not span > 0:
        return None
    sigs = log.signals[:n_setpoints] if n_setpoints is not None else log.signals
    counts = [len(s.t_ns) for s in sigs]
    rate = max(counts) / span if counts and max(counts) > 1 else None
    return LogProbe(span, rate, "the signals read")
