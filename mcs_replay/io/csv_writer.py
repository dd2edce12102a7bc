"""Write a pipeline result as CSV: one row per tick.

Every row names its tick three ways: ``t``, first (s on the log's own clock, as
the input stamped it: Unix time for most MCAPs and ULogs), and, last, ``t_s``
(s since the log's start, the clock ``--start``/``--end`` count on) and
``log_time_ns`` (the log's own clock in integer ns, exact). ``t_s`` and
``log_time_ns`` come last so that the columns before them are as they were.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import OutputError

if TYPE_CHECKING:
    from ..pipeline import PipelineResult

__all__ = ["TIME_COLUMNS", "csv_columns", "ns_to_seconds_text", "write_csv"]

TIME_COLUMNS = ("t", "t_s", "log_time_ns")
"""The time columns (``t`` first, the others last): s on the log's clock, s since the log's start, ns on
the log's clock."""


def ns_to_seconds_text(t_ns: np.ndarray) -> list[str]:
    """Format int64 nanoseconds as exact decimal seconds (``1700000000.005``, ``-0.5``).

    Parameters
    ----------
    t_ns : numpy.ndarray
        Shape (n,), int64, ns.
    """
    t = np.asarray(t_ns).astype(np.int64)
    sec, frac = np.divmod(np.abs(t), 1_000_000_000)
    out = []
    for neg, s, f in zip((t < 0).tolist(), sec.tolist(), frac.tolist(), strict=True):
        text = f"{s}.{f:09d}".rstrip("0").rstrip(".") if f else str(s)
        out.append(f"-{text}" if neg else text)
    return out


def csv_columns(result: PipelineResult) -> list[str]:
    """The column names :func:`write_csv` writes, in order.

    Parameters
    ----------
    result : PipelineResult
        The pipeline's output.
    """
    cols = ["t"]
    for s in result.signals:
        cols.append(s.name)
        if s.measured is not None:
            cols.append(f"{s.name}/measured")
        for run in s.runs:
            cols += [f"{s.name}/{run.label}/{k}" for k in ("q", "qd", "qdd")]
    return [*cols, "t_s", "log_time_ns"]


def write_csv(out_path: Path, result: PipelineResult, *, comments: Sequence[str] = ()) -> None:
    """Write one row per tick: ``t``, each setpoint, its measured state, each filter's q, qd, qdd, ``t_s``
    and ``log_time_ns``.

    The times (:data:`TIME_COLUMNS`): ``t`` in seconds on the input's clock and
    ``t_s`` in seconds since the log's start (``result.grid.origin_ns``: the
    origin of ``--start``/``--end``), both written exactly from the integer
    nanoseconds, and ``log_time_ns``, the input's clock in int64 ns. Other
    values are written with the shortest text that reads back to the same
    float64. A measured state before its first sample is empty.

    Parameters
    ----------
    out_path : Path
        The file to write.
    result : PipelineResult
        The pipeline's output.
    comments : sequence of str
        Lines written before the header, each starting with ``#`` (the recovery record of a log read
        with ``--recover``: :func:`mcs_replay.io.recovery.comment_lines`).

    Raises
    ------
    OutputError
        If a signal is named as a time column, or a comment line does not start with ``#``.
    """
    t_ns = np.asarray(result.grid.t_ns, dtype=np.int64)
    for s in result.signals:
        if s.name in TIME_COLUMNS:
            raise OutputError(f"a signal named {s.name!r} clashes with the CSV's time column of that name "
                              "(name it with -s NAME=...)", source=str(out_path))
    data: dict[str, object] = {"t": ns_to_seconds_text(t_ns)}
    for s in result.signals:
        data[s.name] = s.x
        if s.measured is not None:
            data[f"{s.name}/measured"] = s.measured
        for run in s.runs:
            for key, arr in zip(("q", "qd", "qdd"), run.output, strict=True):
                data[f"{s.name}/{run.label}/{key}"] = arr
    data["t_s"] = ns_to_seconds_text(t_ns - np.int64(result.grid.origin_ns))
    data["log_time_ns"] = t_ns
    _write_table(out_path, data, comments)


def _cells(values: object) -> list[str]:
    """A column's cells as ``pandas.DataFrame.to_csv`` writes them: floats by numpy's shortest round-trip
    text, NaN empty (``tests/test_csv_io.py`` holds the bytes equal to pandas')."""
    if isinstance(values, list):
        return values
    arr = np.asarray(values)
    text = arr.astype(str)
    if arr.dtype.kind == "f":
        text[np.isnan(arr)] = ""
    return text.tolist()


def _write_table(out_path: Path, data: dict[str, object], comments: Sequence[str]) -> None:
    """The columns ``data`` as CSV (a header, then one row per tick; quoted where needed, ``\\n`` line
    ends), after the comment lines."""
    _check_comments(out_path, comments)
    columns = [_cells(v) for v in data.values()]
    with Path(out_path).open("w", newline="", encoding="utf-8") as f:
        f.write("".join(line + "\n" for line in comments))
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(list(data))
        writer.writerows(zip(*columns, strict=True))


def _check_comments(out_path: Path, comments: Sequence[str]) -> None:
    for line in comments:
        if not line.startswith("#") or "\n" in line:
            raise OutputError(f"not a comment line: {line!r}", source=str(out_path))


def _write_frame(out_path: Path, frame: Any, comments: Sequence[str]) -> None:
    """A pandas DataFrame as CSV, after the comment lines (the tables of :mod:`~.table_writer`)."""
    _check_comments(out_path, comments)
    if not comments:
        frame.to_csv(out_path, index=False, na_rep="")
        return
    with Path(out_path).open("w", newline="") as f:
        f.write("".join(line + "\n" for line in comments))
        frame.to_csv(f, index=False, na_rep="")
