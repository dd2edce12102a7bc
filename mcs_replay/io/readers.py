"""One entry point for every log format: detect it, read signals, describe the log."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..exceptions import InputError
from ..signals import SignalSpec
from . import LogFormat, LogSignals, TimeUnit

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
                 time_unit: TimeUnit = TimeUnit.S, recover: bool = False,
                 skip_bad: bool = False) -> LogSignals:
    """Read the signals named by ``specs`` from a log of any known format.

    Every value handed back is finite. Samples that share a timestamp are kept
    in file order (the last one wins in the zero-order hold); a note counts them.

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
    recover : bool
        MCAP only: read the intact part of a damaged file (every message before
        the damage) instead of raising; a note says what was lost.
    skip_bad : bool
        Drop non-finite samples (NaN, infinities, empty cells, JSON null, a
        scale that overflows float64) instead of raising; a note counts them.

    Raises
    ------
    InputError
        If the log cannot be read, or (without ``skip_bad``) a selected value is
        not a finite number: the message names the signal and the time.
    """
    fmt = detect_format(path)
    import numpy as np

    with np.errstate(over="ignore", invalid="ignore"):  # a scale's overflow is reported below
        if fmt is LogFormat.MCAP:
            from .mcap_reader import read_mcap_signals

            log = read_mcap_signals(Path(path), specs, recover=recover, skip_bad=skip_bad)
        else:
            from .csv_reader import read_csv_signals

            log = read_csv_signals(Path(path), specs, time_column=time_column, time_unit=time_unit,
                                   skip_bad=skip_bad)
    return _checked(log, specs, skip_bad)


def _checked(log: LogSignals, specs: Sequence[SignalSpec], skip_bad: bool) -> LogSignals:
    """Refuse (or drop) values a scale made non-finite; note duplicate timestamps."""
    import numpy as np

    from ..signals import Signal

    signals = []
    for sig, spec in zip(log.signals, specs, strict=True):
        bad = ~np.isfinite(sig.values)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            t = (int(sig.t_ns[k]) - log.start_ns) / 1e9
            if not skip_bad:
                raise InputError(f"the value times the scale {spec.scale:g} is {sig.values[k]!r}: beyond "
                                 f"float64 (sample {k}, t = {t:.6g} s); use a smaller scale, or --skip-bad",
                                 source=str(log.path), where=f"signal {sig.name}")
            log.notes.append(f"{sig.name}: {int(bad.sum())} sample(s) dropped (--skip-bad): times the scale "
                             f"{spec.scale:g} they are beyond float64; the first at t = {t:.6g} s")
            sig = Signal(sig.name, sig.t_ns[~bad], sig.values[~bad], sig.source)
            if len(sig) == 0:
                raise InputError("every sample was dropped as not finite (--skip-bad)", source=str(log.path),
                                 where=f"signal {sig.name}")
        dups = int(np.count_nonzero(np.diff(sig.t_ns) == 0))
        if dups:
            k = int(np.flatnonzero(np.diff(sig.t_ns) == 0)[0])
            log.notes.append(f"{sig.name}: {dups} sample(s) share the timestamp of the one before (the first "
                             f"at t = {(int(sig.t_ns[k]) - log.start_ns) / 1e9:.6g} s); "
                             "the last one in the file wins")
        signals.append(sig)
    if all(a is b for a, b in zip(signals, log.signals, strict=True)):
        return log
    return LogSignals(path=log.path, format=log.format, start_ns=log.start_ns, end_ns=log.end_ns,
                      signals=tuple(signals), notes=log.notes)


def log_info(path: Path, *, time_column: str | None = None, time_unit: TimeUnit = TimeUnit.S,
             recover: bool = False) -> dict:
    """Describe a log: its streams, counts, span, rates and the numeric fields usable as selectors.

    Parameters
    ----------
    path : Path
        The log.
    time_column : str, optional
        CSV only: the time column.
    time_unit : TimeUnit
        CSV only: the time column's unit.
    recover : bool
        MCAP only: describe the intact part of a damaged file; the ``recovery`` entry says what was lost.
    """
    fmt = detect_format(path)
    if fmt is LogFormat.MCAP:
        from .mcap_reader import mcap_info

        return mcap_info(Path(path), recover=recover)
    from .csv_reader import csv_info

    return csv_info(Path(path), time_column=time_column, time_unit=time_unit)
