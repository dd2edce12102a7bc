"""Read signals from a CSV log: a time column and signals by column name.

The dialect is found from the header and the first data row: the delimiter is a comma, a tab or a
semicolon -- the one that splits the header and the first row into the same number of fields (a
comma first) -- and with semicolons a number written ``0,5`` (a decimal comma) is read as 0.5. The
header's names must be unique, and a row may not have more fields than the header: both are errors
naming the line, never a silent rename (``x.1``) or a silent drop. A time column in seconds whose
rate is far outside 0.1 Hz - 100 kHz (a PX4 ``timestamp`` in µs, as ulog2csv writes it, read as s)
is refused with the ``--time-unit`` that fits (:func:`time_unit_hint`).
"""

from __future__ import annotations

import csv
import difflib
import re
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..exceptions import InputError, McsReplayError, McsReplayWarning, SelectorError
from ..orientation import apply_transform, invalid_quaternions
from ..signals import Signal, SignalSpec
from . import DEFAULT_READ, LogFormat, LogSignals, ReadOptions, TimeUnit

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["FAR_OUTSIDE", "PLAUSIBLE_RATE_HZ", "TIME_COLUMNS", "csv_info", "read_csv_signals",
           "time_unit_hint"]

TIME_COLUMNS = ("t", "time", "timestamp")
"""Column names taken as the time column when ``time_column`` is not given."""


@dataclass(frozen=True)
class _Dialect:
    """How a CSV file is written: its delimiter and decimal mark."""

    sep: str = ","
    decimal: str = "."
    skip: int = 0
    """Comment lines (``#``) before the header, skipped: mcs-replay's own outputs of a recovered log
    (:mod:`mcs_replay.io.recovery`)."""


_DELIMITERS = (",", "\t", ";")
_DECIMAL_COMMA_RE = re.compile(r"^\s*[+-]?\d+,\d+([eE][+-]?\d+)?\s*$")


def _sniff(path: Path) -> tuple[_Dialect, list[str], list[str] | None]:
    """The dialect, the header's fields and the first data row's fields, from the file's first 64 KiB."""
    try:
        with path.open("rb") as f:
            head = f.read(1 << 16)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=str(path)) from None
    text = head.decode("utf-8-sig", errors="replace")
    all_lines = text.splitlines()
    skip = 0
    while skip < len(all_lines) and all_lines[skip].startswith("#"):
        skip += 1
    lines = [ln for ln in all_lines[skip:] if ln.strip()]
    if len(head) == 1 << 16 and len(lines) > 2:
        lines = lines[:-1]  # the last line may be cut
    if not lines:
        return _Dialect(), [], None

    def split(line: str, sep: str) -> list[str]:
        return next(csv.reader([line], delimiter=sep), [])

    dialect = _Dialect()
    for sep in _DELIMITERS:
        n = len(split(lines[0], sep))
        if n > 1 and (len(lines) < 2 or len(split(lines[1], sep)) == n):
            dialect = _Dialect(sep)
            break
    else:  # no delimiter splits the header and the first row alike: the one that splits the header most
        best = max(_DELIMITERS, key=lambda d: len(split(lines[0], d)))
        if len(split(lines[0], best)) > 1:
            dialect = _Dialect(best)
    header = split(lines[0], dialect.sep)
    row = split(lines[1], dialect.sep) if len(lines) > 1 else None
    if dialect.sep == ";" and row and any(_DECIMAL_COMMA_RE.match(c) for c in row):
        dialect = _Dialect(";", ",")
    if skip:
        dialect = _Dialect(dialect.sep, dialect.decimal, skip)
    return dialect, header, row


def _header(path: Path) -> tuple[list[str], _Dialect]:
    """The column names and the dialect; duplicate names and a first row longer than the header are errors."""
    import pandas as pd

    dialect, raw, row = _sniff(path)
    try:
        cols = list(pd.read_csv(path, nrows=0, sep=dialect.sep, skiprows=dialect.skip).columns)
    except pd.errors.EmptyDataError:
        raise InputError("the file is empty (no header row)", source=str(path)) from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"not a readable CSV file: {e}", source=str(path)) from None
    names = [c.strip() for c in raw]
    seen: dict[str, int] = {}
    for i, c in enumerate(names):
        if c in seen and c:
            raise InputError(f"column {c!r} appears twice in the header (fields {seen[c] + 1}, {i + 1}): "
                             "name each column once", source=str(path), where="line 1")
        seen[c] = i
    if row is not None and len(row) > len(raw) and any(c.strip() for c in row[len(raw):]):
        raise InputError(_extra_fields(len(row), len(raw), dialect), source=str(path), where="line 2")
    return [str(c) for c in cols], dialect


def _extra_fields(n_row: int, n_header: int, dialect: _Dialect) -> str:
    name = {",": "comma", "\t": "tab", ";": "semicolon"}.get(dialect.sep, repr(dialect.sep))
    return (f"the row has {n_row} fields, the header {n_header} ({name}-separated): a field too many "
            "(a stray delimiter, or a column with no name)")


_PARSER_LINE_RE = re.compile(r"Expected (\d+) fields in line (\d+), saw (\d+)")


def _read_frame(path: Path, dialect: _Dialect) -> pd.DataFrame:
    """The whole table, every row checked: a row with more fields than the header is an error naming its
    line, unless the extra fields are all empty (a delimiter at the end of every row)."""
    import pandas as pd

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", pd.errors.ParserWarning)
            return pd.read_csv(path, sep=dialect.sep, decimal=dialect.decimal, index_col=False,
                               skiprows=dialect.skip, low_memory=False)
    except pd.errors.ParserWarning:  # the first row is longer than the header, its extra fields empty
        _, raw, row = _sniff(path)
        return _trailing_empty_fields(path, dialect, len(row or []) - len(raw))
    except pd.errors.ParserError as e:
        m = _PARSER_LINE_RE.search(str(e))
        if m:  # a longer row: refused unless every extra field of every row is empty
            return _trailing_empty_fields(path, dialect, int(m.group(3)) - int(m.group(1)))
        _raise_parser_error(path, dialect, e)
    except (UnicodeDecodeError, ValueError) as e:
        raise InputError(f"cannot parse the CSV: {e}", source=str(path)) from None
    raise AssertionError("unreachable")  # pragma: no cover


def _raise_parser_error(path: Path, dialect: _Dialect, e: Exception) -> None:
    m = _PARSER_LINE_RE.search(str(e))
    if m:
        raise InputError(_extra_fields(int(m.group(3)), int(m.group(1)), dialect), source=str(path),
                         where=f"line {m.group(2)}") from None
    raise InputError(f"cannot parse the CSV: {e}", source=str(path)) from None


def _trailing_empty_fields(path: Path, dialect: _Dialect, n_extra: int) -> pd.DataFrame:
    """Rows longer than the header by up to ``n_extra`` fields: read with those fields named, and refuse a
    row whose extra fields are not all empty (naming its line)."""
    import pandas as pd

    cols = [str(c) for c in pd.read_csv(path, nrows=0, sep=dialect.sep, skiprows=dialect.skip).columns]
    extra = [f"\x00extra{k}" for k in range(max(1, n_extra))]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pd.errors.ParserWarning)
            frame = pd.read_csv(path, sep=dialect.sep, decimal=dialect.decimal, index_col=False, header=None,
                                skiprows=1 + dialect.skip, names=[*cols, *extra], low_memory=False)
    except pd.errors.ParserError as e:
        m = _PARSER_LINE_RE.search(str(e))
        if m and int(m.group(3)) - len(cols) > n_extra:  # a row longer still
            return _trailing_empty_fields(path, dialect, int(m.group(3)) - len(cols))
        _raise_parser_error(path, dialect, e)
        raise  # pragma: no cover
    except (UnicodeDecodeError, ValueError) as e:
        raise InputError(f"cannot parse the CSV: {e}", source=str(path)) from None
    filled = frame[extra].notna().any(axis=1).to_numpy()
    if filled.any():
        i = int(np.flatnonzero(filled)[0])
        raise InputError(f"the row has more fields than the header ({len(cols)}): a field too many (a stray "
                         "delimiter, or a column with no name)", source=str(path), where=f"line {i + 2}")
    return frame.drop(columns=extra)


def _did_you_mean(name: str, cols: Sequence[str]) -> str:
    close = difflib.get_close_matches(name, list(cols), n=1, cutoff=0.6)
    if not close:
        low = {c.lower().strip(): c for c in cols}
        close = [low[name.lower().strip()]] if name.lower().strip() in low else []
    return f"did you mean {close[0]!r}? " if close else ""


_TIME_NAME_RE = re.compile(r"(^|[\s_./\-])(t|time|timestamp|stamp|secs?|seconds?|nanosec|sec)($|[\s_./\-\[])"
                           r"|\[(s|ms|us|µs|ns)\]\s*$", re.IGNORECASE)


def _time_candidates(frame: pd.DataFrame, cols: Sequence[str]) -> list[str]:
    """Columns that could be the time: a time word or unit in the name, numeric, increasing, not constant."""
    import pandas as pd

    out = []
    for c in cols:
        if not _TIME_NAME_RE.search(str(c)) or c not in frame:
            continue
        v = pd.to_numeric(frame[c], errors="coerce").to_numpy(dtype=np.float64)
        if v.size > 1 and np.isfinite(v).all() and (np.diff(v) >= 0).all() and v[-1] > v[0]:
            out.append(str(c))
    return out


def _time_column(path: Path, cols: list[str], time_column: str | None,
                 frame: pd.DataFrame | None = None, dialect: _Dialect = _Dialect()) -> str:
    if time_column is not None:
        if time_column not in cols:
            raise SelectorError(f"no time column {time_column!r} ({_did_you_mean(time_column, cols)}columns: "
                                f"{', '.join(cols)})", source=str(path), where="--time-column")
        return time_column
    for c in cols:
        if c.strip().lower() in TIME_COLUMNS:
            return c
    if frame is None:
        frame = _read_frame(path, dialect)
    cands = _time_candidates(frame, cols)
    hint = (f"; the time may be {' or '.join(repr(c) for c in cands[:3])}: give --time-column "
            f"{_shell_word(cands[0])}" if cands else "; name one with --time-column")
    raise InputError(f"no time column named {', '.join(TIME_COLUMNS)}{hint} (columns: {', '.join(cols)})",
                     source=str(path))


def _shell_word(text: str) -> str:
    return text if re.fullmatch(r"[A-Za-z0-9_.:/-]+", text) else "'" + text.replace("'", "'\\''") + "'"


PLAUSIBLE_RATE_HZ = (0.1, 100_000.0)
"""The rates a control log's time column is taken to have, Hz; far outside (more than
:data:`FAR_OUTSIDE` times beyond), the time unit is wrong."""
FAR_OUTSIDE = 10.0
"""How far beyond :data:`PLAUSIBLE_RATE_HZ` a rate must be to be refused: a setpoint schedule with a
change every 20 s (0.05 Hz) is read; a PX4 µs timestamp read as s (1e-05 Hz at 100 Hz) is not."""


def time_unit_hint(rate_hz: float | None, unit: TimeUnit, *, column: str = "",
                   values: np.ndarray | None = None) -> str | None:
    """Which ``--time-unit`` fits a time column whose rate in ``unit`` is implausible, or None if it is not.

    A rate far outside :data:`PLAUSIBLE_RATE_HZ` (below 0.01 Hz or above 1 MHz: :data:`FAR_OUTSIDE`)
    that another unit brings inside means the unit is wrong
    (when no unit does, None: the times are odd, not in a wrong unit). The unit that fits is the one
    whose rate is nearest 100 Hz (on a log scale) among those inside; a PX4 ``timestamp`` column
    (ulog2csv writes whole µs since boot) is taken as µs when µs fits.

    Parameters
    ----------
    rate_hz : float or None
        The median-interval rate of the column read in ``unit``, Hz.
    unit : TimeUnit
        The unit it was read in.
    column : str
        The column's name.
    values : numpy.ndarray, optional
        Shape (n,): its values as written, to tell a PX4 integer µs ``timestamp``.

    Returns
    -------
    str or None
        A sentence naming the rate and the unit that fits (``--time-unit us``), or None.
    """
    import math

    lo, hi = PLAUSIBLE_RATE_HZ
    if rate_hz is None or not math.isfinite(rate_hz) or lo / FAR_OUTSIDE <= rate_hz <= hi * FAR_OUTSIDE:
        return None
    fits = {}
    for u in TimeUnit:
        r = rate_hz * unit.ns / u.ns  # the same numbers read in u: intervals u.ns / unit.ns as long
        if lo <= r <= hi:
            fits[u] = r
    px4 = column.strip().lower() == "timestamp" and values is not None and values.size > 0 \
        and bool(np.all(np.asarray(values) == np.round(np.asarray(values, dtype=np.float64))))
    text = (f"the time column {column!r} read in {unit.value} (--time-unit {unit.value}) gives "
            f"{rate_hz:.3g} Hz, far outside {lo:g} Hz to {hi / 1000:g} kHz: the unit is wrong")
    if not fits:  # no unit makes it a control log's: not a unit mistake (a grid of too many ticks is refused)
        return None
    best = TimeUnit.US if px4 and TimeUnit.US in fits \
        else min(fits, key=lambda u: abs(math.log10(fits[u] / 100.0)))
    why = " (a PX4 timestamp in µs, as ulog2csv writes it)" if px4 and best is TimeUnit.US else ""
    return text + f"; --time-unit {best.value} gives {fits[best]:.4g} Hz{why}"


_NON_FINITE_WORDS = {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity",
                     "na", "n/a", "null", "none", "#n/a", "<na>"}


def _raw_column(path: Path, col: str, dialect: _Dialect = _Dialect()) -> pd.Series:
    """A column's cells as written in the file (pandas turns ``nan``, ``NA``, ... into NaN)."""
    import pandas as pd

    try:
        return pd.read_csv(path, usecols=[col], dtype=str, keep_default_na=False, low_memory=False,
                           sep=dialect.sep, index_col=False, skiprows=dialect.skip)[col]
    except (pd.errors.ParserError, ValueError, KeyError, UnicodeDecodeError):  # pragma: no cover
        return pd.Series([], dtype=str)


def _numeric(path: Path, frame: pd.DataFrame, col: str, *, t_ns: np.ndarray | None = None,
             skip_bad: bool = False, dialect: _Dialect = _Dialect()) -> np.ndarray:
    """A column as float64; a cell that is not a finite number is an error (naming row and time).

    With ``skip_bad`` empty and non-finite cells (``nan``, ``inf``, ``NA``, ...) are NaN in the
    result instead; text that is no number at all is still an error.
    """
    import pandas as pd

    raw = frame[col]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        idx = np.flatnonzero(bad)
        texts = _raw_column(path, col, dialect)
        cells = [str(texts.iloc[i]) if i < len(texts) else "?" for i in idx.tolist()] if len(texts) \
            else ["?"] * idx.size
        words = pd.Series(cells, dtype=str).str.strip().str.lower()
        missing = (words.isin(_NON_FINITE_WORDS) | (words == "")).to_numpy()
        stop = idx if not skip_bad else idx[~missing]
        if stop.size:
            j = int(np.searchsorted(idx, stop[0]))
            i, text = int(stop[0]), cells[j]
            what = "is empty" if not text.strip() else f"is not a finite number: {text!r}"
            when = "" if t_ns is None else f" (t = {(int(t_ns[i]) - int(t_ns[0])) / 1e9:.6g} s)"
            hint = "; --skip-bad drops such samples" if missing[j] and not skip_bad else ""
            raise InputError(f"column {col!r} {what}{when}{hint}", source=str(path), where=f"row {i + 2}")
        values = np.where(bad, np.nan, values)
    return values


def _times_ns(path: Path, frame: pd.DataFrame, col: str, unit: TimeUnit,
              dialect: _Dialect = _Dialect()) -> np.ndarray:
    import pandas as pd

    raw = frame[col]
    limit = np.iinfo(np.int64).max // unit.ns  # int64 nanoseconds: about +-292 years
    if pd.api.types.is_integer_dtype(raw.dtype):
        whole = raw.to_numpy(dtype=np.int64)
        out = np.flatnonzero((whole > limit) | (whole < -limit))
    else:
        secs = _numeric(path, frame, col, dialect=dialect)
        out = np.flatnonzero(~(np.abs(secs) < limit))
    if out.size:  # checked before scaling: int64 would wrap around silently
        i = int(out[0])
        raise InputError(f"time {raw.iloc[i]} in column {col!r} is out of range: times in nanoseconds "
                         "must fit in int64 (about +-292 years)", source=str(path), where=f"row {i + 2}")
    t = whole * np.int64(unit.ns) if pd.api.types.is_integer_dtype(raw.dtype) else \
        np.round(secs * unit.ns).astype(np.int64)
    back = np.flatnonzero(t[1:] < t[:-1])
    if back.size:
        i = int(back[0]) + 1
        raise InputError(f"timestamps go backwards: {raw.iloc[i]} after {raw.iloc[i - 1]} "
                         f"in column {col!r}", source=str(path), where=f"row {i + 2}")
    return t


def _columns_of(path: Path, spec: SignalSpec, cols: list[str]) -> list[str]:
    """The columns one spec reads: its selector, or the four of ``roll(QW,QX,QY,QZ)``."""
    where = f"signal {spec.text or spec.name!r}"
    if spec.transform is not None and spec.transform.takes_quaternion and spec.selector not in cols:
        names = [c.strip() for c in spec.selector.split(",")]
        if len(names) != 4:
            raise SelectorError(f"{spec.transform.value}() of a CSV takes four quaternion columns "
                                f"QW,QX,QY,QZ, got {len(names)}", source=str(path), where=where)
    else:
        if spec.transform is not None and spec.transform.takes_quaternion:
            raise SelectorError(f"{spec.transform.value}() of a CSV takes four quaternion columns "
                                "QW,QX,QY,QZ, not one", source=str(path), where=where)
        names = [spec.selector]
    for c in names:
        if c not in cols:
            raise SelectorError(f"no column {c!r} ({_did_you_mean(c, cols)}columns: {', '.join(cols)})",
                                source=str(path), where=where)
    return names


def read_csv_signals(path: Path, specs: Sequence[SignalSpec],
                     options: ReadOptions = DEFAULT_READ) -> LogSignals:
    """Read the columns named by ``specs`` from a CSV file.

    Parameters
    ----------
    path : Path
        The CSV file, with a header row.
    specs : sequence of SignalSpec
        One per signal; the selector is a column name (spaces and brackets allowed);
        ``roll(QW,QX,QY,QZ)`` (and ``pitch``, ``yaw``) names four quaternion columns, w first.
    options : ReadOptions
        ``time_column`` and ``time_unit``; ``skip_bad`` drops a signal's rows whose cell is empty or
        not finite (``nan``, ``inf``), counted in a note, instead of raising (the time column must
        still be complete).

    Returns
    -------
    LogSignals
        One signal per spec, in order; row timestamps in int64 ns. Rows with equal
        timestamps are kept in file order (the last one wins in the hold).

    Raises
    ------
    InputError
        A missing column (the message lists those there are), an empty or
        non-numeric cell (naming the row), timestamps that go backwards, no rows.
    """
    path = Path(path)
    plain = _read_plain(path, specs, options)
    if plain is not None:
        return plain
    return _read_general(path, specs, options)


def _read_general(path: Path, specs: Sequence[SignalSpec], options: ReadOptions) -> LogSignals:
    """:func:`read_csv_signals` through pandas: every CSV, every error named."""
    cols, dialect = _header(path)
    frame = None
    if options.time_column is None and not any(c.strip().lower() in TIME_COLUMNS for c in cols):
        frame = _read_frame(path, dialect)
    tcol = _time_column(path, cols, options.time_column, frame, dialect)
    needs = {s: _columns_of(path, s, cols) for s in specs}
    if frame is None:
        frame = _read_frame(path, dialect)  # every column: a row with a field too many is an error
    notes: list[str] = []
    if options.recover:
        cut = _cut_last_row(path, len(cols), dialect)
        if cut is not None and len(frame) > 1:
            frame = frame.iloc[:-1]
            notes.append(f"damaged log (--recover): {cut}")
    if len(frame) == 0:
        raise InputError("the log has a header but no rows", source=str(path))
    t_ns = _times_ns(path, frame, tcol, options.time_unit, dialect)
    hint = time_unit_hint(_median_rate(t_ns), options.time_unit, column=tcol, values=frame[tcol].to_numpy())
    if hint is not None:
        raise InputError(hint, source=str(path), where=f"column {tcol!r}")
    columns: dict[str, np.ndarray] = {}

    def column(c: str) -> np.ndarray:
        if c not in columns:
            columns[c] = _numeric(path, frame, c, t_ns=t_ns, skip_bad=options.skip_bad, dialect=dialect)
        return columns[c]

    return _log_signals(path, specs, needs, column, t_ns, options, notes)


def _log_signals(path: Path, specs: Sequence[SignalSpec], needs: dict[SignalSpec, list[str]],
                 column: Callable[[str], np.ndarray], t_ns: np.ndarray, options: ReadOptions,
                 notes: list[str]) -> LogSignals:
    """The signals of ``specs`` from their columns (``column(name)``: float64, NaN where dropped)."""
    signals = []
    for s in specs:
        cols_s = [column(c) for c in needs[s]]
        keep = np.ones(t_ns.shape, dtype=bool)
        for v in cols_s:
            keep &= np.isfinite(v)
        if options.skip_bad and s.transform is not None and s.transform.takes_quaternion:
            keep &= ~invalid_quaternions(np.column_stack(cols_s))  # PX4's all-zero q
        rows = np.flatnonzero(~keep)
        if rows.size:
            if rows.size == keep.size:
                raise InputError("every cell is empty or not finite (--skip-bad)", source=str(path),
                                 where=f"signal {s.text or s.name!r}")
            is_q = s.transform is not None and s.transform.takes_quaternion
            quat = " (or an all-zero quaternion)" if is_q else ""
            notes.append(f"{s.name}: {rows.size} row(s) with an empty or non-finite cell{quat} dropped "
                         f"(--skip-bad); the first: row {int(rows[0]) + 2} "
                         f"(t = {(t_ns[rows[0]] - t_ns[0]) / 1e9:.6g} s)")
        s_t = t_ns if not rows.size else t_ns[keep]
        if s.transform is None:
            values = cols_s[0][keep] if rows.size else cols_s[0]
        else:
            raw = np.column_stack([v[keep] for v in cols_s]) if s.transform.takes_quaternion \
                else cols_s[0][keep]
            try:
                values = apply_transform(s.transform, raw)
            except SelectorError as e:
                i = int(e.where.split()[-1]) if e.where and e.where.startswith("sample ") else None
                if i is not None and rows.size:
                    i = int(np.flatnonzero(keep)[i])
                raise e.at(source=str(path)) if i is None else SelectorError(
                    e.message, source=str(path), where=f"row {i + 2}, signal {s.text or s.name!r}") from None
        signals.append(Signal(s.name, s_t, values * s.scale, source=f"{path}:{s.selector}"))
    return LogSignals(path=path, format=LogFormat.CSV, start_ns=int(t_ns[0]), end_ns=int(t_ns[-1]),
                      signals=tuple(signals), notes=notes)


_NOT_A_PLAIN_NUMBER = re.compile(r"[^0-9eE+\-.\x01]")
"""A character no plain decimal number has (``\\x01`` joins the cells of a column)."""


def _plain_column(cells: list[str]) -> np.ndarray | None:
    """A column of plain decimal numbers as pandas reads it -- int64 if every cell is a whole number that
    fits, else float64 (correctly rounded, as pandas' parser) -- or None for anything else (an empty or
    non-finite cell, text, spaces: pandas' path reads it, or names the cell)."""
    joined = "\x01".join(cells)
    if _NOT_A_PLAIN_NUMBER.search(joined):
        return None
    try:
        if "." not in joined and "e" not in joined and "E" not in joined:
            whole = [int(c) for c in cells]
            if min(whole) < -(1 << 63) or max(whole) >= 1 << 63:  # pandas: uint64 or object
                return None
            return np.array(whole, dtype=np.int64)
        values = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
    except ValueError:  # "1e", "+-1", "", ...
        return None
    return values if np.isfinite(values).all() else None


def _read_plain(path: Path, specs: Sequence[SignalSpec], options: ReadOptions) -> LogSignals | None:
    """:func:`read_csv_signals` without pandas, for the common CSV: UTF-8, unquoted, a decimal point, every
    row as long as the header, no blank line, and every cell read a plain finite number. Anything else --
    or anything that would be an error or a note -- is None, and pandas' path reads the file (and names
    the error) instead. The values are pandas' to the last bit (int64 columns as int64, floats correctly
    rounded; ``tests/test_csv_io.py`` compares the two paths)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    if b'"' in data or b"\x00" in data or data.startswith(b"\xef\xbb\xbf"):
        return None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    if "\r" in text:
        text = text.replace("\r\n", "\n")
        if "\r" in text:
            return None
    dialect, raw, _ = _sniff(path)
    sep = dialect.sep
    lines = text.split("\n")[dialect.skip:]
    if lines and lines[-1] == "":
        lines.pop()
    if len(lines) < 2 or dialect.decimal != "." or lines[0].split(sep) != raw:
        return None
    cols, body = raw, lines[1:]
    names = [c.strip() for c in cols]
    if len(cols) < 2 or not all(names) or len(set(names)) != len(cols):
        return None
    if options.time_column is not None:
        tcol = options.time_column
    else:
        tcol = next((c for c in cols if c.strip().lower() in TIME_COLUMNS), "")
    if tcol not in cols:
        return None
    try:
        needs = {s: _columns_of(path, s, cols) for s in specs}
    except SelectorError:
        return None
    k = len(cols) - 1
    if any(ln.count(sep) != k for ln in body):
        return None
    if options.recover and _cut_last_row(path, len(cols), dialect) is not None:
        return None
    flat = sep.join(body).split(sep)
    read: dict[str, np.ndarray] = {}
    for c in [tcol, *(c for cs in needs.values() for c in cs)]:
        if c not in read:
            v = _plain_column(flat[cols.index(c)::len(cols)])
            if v is None:
                return None
            read[c] = v
    t_ns = _plain_times_ns(read[tcol], options.time_unit)
    if t_ns is None or time_unit_hint(_median_rate(t_ns), options.time_unit, column=tcol,
                                      values=read[tcol]) is not None:
        return None
    try:
        return _log_signals(path, specs, needs, lambda c: read[c].astype(np.float64, copy=False), t_ns,
                            options, [])
    except McsReplayError:  # a transform's error: pandas' path names it
        return None


def _plain_times_ns(t: np.ndarray, unit: TimeUnit) -> np.ndarray | None:
    """:func:`_times_ns` of a plain column; None where it would raise."""
    limit = np.iinfo(np.int64).max // unit.ns
    if t.dtype.kind == "i":
        if ((t > limit) | (t < -limit)).any():
            return None
        out = t * np.int64(unit.ns)
    else:
        if not (np.abs(t) < limit).all():
            return None
        out = np.round(t * unit.ns).astype(np.int64)
    return None if (out[1:] < out[:-1]).any() else out


def _cut_last_row(path: Path, n_fields: int, dialect: _Dialect) -> str | None:
    """Where a CSV cut inside its last row (no newline at the end, fewer fields than the header) is cut,
    as a sentence; None for a file that ends whole."""
    size = path.stat().st_size
    with path.open("rb") as f:
        f.seek(max(0, size - (1 << 16)))
        tail = f.read()
    if not tail or tail.endswith((b"\n", b"\r")):
        return None
    start = size - len(tail) + tail.rfind(b"\n") + 1
    last = tail[tail.rfind(b"\n") + 1:].decode("utf-8", errors="replace")
    fields = next(csv.reader([last], delimiter=dialect.sep), [])
    if len(fields) >= n_fields and fields[-1].strip():
        return None
    return (f"the file ends at byte {size} inside the row that starts at byte {start} ({len(fields)} of "
            f"{n_fields} fields, the last empty or missing, no newline: truncated); read every row before "
            f"it, {size - start} byte(s) lost")


def csv_info(path: Path, options: ReadOptions = DEFAULT_READ) -> dict:
    """Describe a CSV log: its rows, time span, rate and the numeric columns usable as selectors.

    Parameters
    ----------
    path : Path
        The CSV file.
    options : ReadOptions
        ``time_column`` and ``time_unit``.

    Returns
    -------
    dict
        JSON-serializable: ``path``, ``format``, ``rows``, ``time_column``,
        ``start_s``, ``end_s``, ``duration_s``, ``rate_hz``, ``columns`` (each with
        ``name``, ``numeric``, ``selector``). With no time column found, ``time_column`` is None,
        ``time_candidates`` lists the columns that could be it and a warning says so; with an
        implausible rate for the unit, ``time_unit_hint`` (and a warning) names the ``--time-unit``
        that fits. ``notes`` holds these sentences.
    """
    import pandas as pd

    path = Path(path)
    cols, dialect = _header(path)
    frame = _read_frame(path, dialect)
    try:
        tcol: str | None = _time_column(path, cols, options.time_column, frame, dialect)
    except SelectorError:
        raise
    except InputError as e:  # no time column found: still list the columns, and the likely time columns
        tcol, missing = None, e.message.partition(" (columns: ")[0]  # info lists the columns itself
        warnings.warn(f"{path}: {missing}", McsReplayWarning, stacklevel=2)
    info: dict = {"path": str(path), "format": "csv", "rows": len(frame), "time_column": tcol,
                  "columns": []}
    if tcol is None:
        info["time_candidates"] = _time_candidates(frame, cols)
        info["notes"] = [missing]
    elif len(frame):
        t_ns = _times_ns(path, frame, tcol, options.time_unit, dialect)
        d = np.diff(t_ns.astype(np.float64))  # float: a span of more than 292 years overflows int64
        d = d[d > 0]
        info.update(start_s=t_ns[0] / 1e9, end_s=t_ns[-1] / 1e9,
                    duration_s=(float(t_ns[-1]) - float(t_ns[0])) / 1e9,
                    rate_hz=(1e9 / float(np.median(d))) if d.size else None)
        hint = time_unit_hint(info["rate_hz"], options.time_unit, column=tcol, values=frame[tcol].to_numpy())
        if hint is not None:
            info["time_unit_hint"] = hint
            info["notes"] = [hint]
            warnings.warn(f"{path}: {hint}", McsReplayWarning, stacklevel=2)
    for c in cols:
        if c == tcol:
            continue
        numeric = bool(pd.api.types.is_numeric_dtype(frame[c].dtype))
        info["columns"].append({"name": c, "numeric": numeric, "selector": c})
    return info


def _median_rate(t_ns: np.ndarray) -> float | None:
    d = np.diff(t_ns.astype(np.float64))
    d = d[d > 0]
    return 1e9 / float(np.median(d)) if d.size else None
