"""Write a table of result rows -- one mapping per row, e.g. the metric tables of ``replay`` and ``sweep``.

A ``.parquet`` path gives Parquet (pyarrow), any other CSV; either appears whole
or not at all (:func:`~mcs_replay.io.atomic.atomic_output`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["row_columns", "write_table"]


def row_columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Every key of the rows, in the order they first appear (what :func:`write_table` writes by default).

    Parameters
    ----------
    rows : sequence of mapping
        The rows.
    """
    return list(dict.fromkeys(k for r in rows for k in r))


def write_table(path: Path, rows: Sequence[Mapping[str, Any]], *,
                columns: Sequence[str] | None = None, comments: Sequence[str] = ()) -> None:
    """Write rows as a table: CSV (NaN and missing cells empty) or, for a ``.parquet`` path, Parquet.

    Parameters
    ----------
    path : Path
        The file to write (replaced whole, atomically).
    rows : sequence of mapping
        One per row: column name -> a number, text or bool.
    columns : sequence of str, optional
        The columns, in order (each a key of some row); default :func:`row_columns`.
    comments : sequence of str
        CSV: lines before the header, each starting with ``#`` (the recovery record of a log read with
        ``--recover``); Parquet: the same lines in the file's key-value metadata ``mcs_replay.comments``.

    Raises
    ------
    OutputError
        If the file cannot be written.
    """
    import pandas as pd

    from .atomic import atomic_output

    frame = pd.DataFrame(list(rows))
    if columns is not None:
        frame = frame[list(columns)]
    with atomic_output(path) as tmp:
        if Path(path).suffix.lower() == ".parquet":
            if comments:
                frame.attrs["mcs_replay.comments"] = list(comments)
            frame.to_parquet(tmp, index=False)
        else:
            from .csv_writer import _write_frame

            _write_frame(tmp, frame, comments)
