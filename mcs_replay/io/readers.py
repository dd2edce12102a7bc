"""One entry point for every log format: detect it, read signals, describe the log."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

from ..exceptions import InputError, SelectorError
from ..signals import SignalSpec
from . import DEFAULT_READ, MCAP_MAGIC, ULOG_MAGIC, LogFormat, LogSignals, ReadOptions, TimeSource

BAG1_MAGIC = b"#ROSBAG V2.0"  # as in rosbag_reader (not imported here: that module imports rosbags)
SQLITE_MAGIC = b"SQLite format 3\x00"

__all__ = ["detect_format", "log_info", "numeric_fields", "read_log_params", "read_signals", "with_pairs"]

class _Format(NamedTuple):
    module: str  # imported when a log of the format is first read (MCAP's needs mcap, CSV's pandas)
    read: str  # read(path, specs, options) -> LogSignals
    info: str  # info(path, options) -> dict; "module.name" if not in the reader's module


_FORMATS: dict[LogFormat, _Format] = {
    LogFormat.CSV: _Format("csv_reader", "read_csv_signals", "csv_info"),
    LogFormat.MCAP: _Format("mcap_reader", "read_mcap_signals", "mcap_info.mcap_info"),
    LogFormat.ULOG: _Format("ulog_reader", "read_ulog_signals", "ulog_info"),
    LogFormat.ULOG_CSV: _Format("ulog_csv_reader", "read_ulog_csv_signals", "ulog_csv_info"),
    LogFormat.ROSBAG: _Format("rosbag_reader", "read_bag_signals", "bag_info"),
}
"""Each format's reader module and its two entry points, by name."""


def _entry(fmt: LogFormat, which: str) -> Callable:
    f = _FORMATS[fmt]
    module, _, name = getattr(f, which).rpartition(".")
    return getattr(importlib.import_module(f".{module or f.module}", __package__), name)


def detect_format(path: Path) -> LogFormat:
    """Tell a log's format from its first bytes (MCAP, ULog, ROS 1 bag or SQLite magic) or its suffix
    (``.csv``); a folder with a ``metadata.yaml`` is a rosbag2 bag.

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
    if path.is_dir():  # a rosbag2 folder, a folder of ulog2csv CSVs (one log), or a folder of logs
        if (path / "metadata.yaml").is_file():
            return LogFormat.ROSBAG
        from .ulog_csv_reader import check_ulog_csv_folder, looks_like_ulog_csv_folder

        if looks_like_ulog_csv_folder(path):
            check_ulog_csv_folder(path)  # or an error naming the file that is not one
            return LogFormat.ULOG_CSV
        raise InputError(f"is a directory, not a log file{_directory_hint(path)}; a folder is read as a "
                         "rosbag2 folder (metadata.yaml) or as the CSVs of `ulog2csv LOG.ulg -o DIR` "
                         "(LOG_TOPIC_INSTANCE.csv, a timestamp column first), and it holds neither",
                         source=str(path))
    try:
        with path.open("rb") as f:
            head = f.read(len(MCAP_MAGIC))
            sniff = head + f.read(_SNIFF - len(head))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=str(path)) from None
    if head.startswith(b"\x89MCAP"):
        return LogFormat.MCAP
    if head.startswith(ULOG_MAGIC):
        return LogFormat.ULOG
    if sniff.startswith(BAG1_MAGIC) or sniff.startswith(SQLITE_MAGIC):
        return LogFormat.ROSBAG
    if path.suffix.lower() == ".mcap":
        raise InputError("not an MCAP file (the magic bytes at offset 0 are wrong)", source=str(path))
    if path.suffix.lower() == ".ulg":
        if not head:
            raise InputError("the file is empty (0 bytes)", source=str(path))
        if len(head) < len(ULOG_MAGIC) and ULOG_MAGIC.startswith(head):
            raise InputError(f"the file has only {len(head)} bytes: truncated inside the ULog header",
                             source=str(path))
        raise InputError("not a ULog file (the magic bytes at offset 0 are wrong)", source=str(path))
    if path.suffix.lower() == ".bag":
        raise InputError("not a ROS 1 bag (the file does not start with '#ROSBAG V2.0')", source=str(path))
    if path.suffix.lower() == ".db3":
        raise InputError("not a rosbag2 .db3 (the file is not an SQLite database)", source=str(path))
    if path.suffix.lower() in (".csv", ".txt"):
        return LogFormat.CSV
    raise InputError("unknown log format (expected .mcap, .ulg, .bag, .db3 or .csv)"
                     f"{_unknown_hint(path, sniff)}", source=str(path))


_SNIFF = 512
"""Bytes read from an unknown file to say what it is."""

_LOG_SUFFIXES = (".mcap", ".ulg", ".bag", ".db3", ".csv", ".txt")


def _archive_members(path: Path) -> list[str]:
    """The names in a zip or tar archive (empty if it cannot be listed)."""
    import tarfile
    import zipfile

    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                return [n for n in z.namelist() if not n.endswith("/")]
        if tarfile.is_tarfile(path):
            with tarfile.open(path) as t:
                return [m.name for m in t.getmembers() if m.isfile()]
    except (OSError, zipfile.BadZipFile, tarfile.TarError, EOFError):
        pass
    return []


def _holds(names: Sequence[str]) -> str:
    """``" (it holds a.ulg)"``: the logs among an archive's or a folder's names, or the first names."""
    logs = [n for n in names if Path(n).suffix.lower() in _LOG_SUFFIXES] or list(names)
    if not logs:
        return " (it is empty)"
    more = f" and {len(logs) - 3} more" if len(logs) > 3 else ""
    return f" (it holds {', '.join(logs[:3])}{more})"


def _unknown_hint(path: Path, head: bytes) -> str:
    """What a file of no known format is, and what to do with it, from its first bytes and its name."""
    name = path.name.lower()
    if not head:
        return ": the file is empty (0 bytes)"
    if head.startswith(b"PK\x03\x04") or head.startswith(b"PK\x05\x06"):
        return f": a zip archive: unzip it first{_holds(_archive_members(path))}"
    if head.startswith(b"\x1f\x8b"):
        inner = path.name[:-3] if name.endswith(".gz") else "the log"
        members = _archive_members(path)
        if members:
            return f": a gzip-compressed tar archive: unpack it first{_holds(members)}"
        return f": gzip-compressed: decompress it first (gunzip: {inner})"
    if head.startswith(b"BZh"):
        return ": bzip2-compressed: decompress it first (bunzip2)"
    if head.startswith(b"\xfd7zXZ\x00"):
        return ": xz-compressed: decompress it first (unxz)"
    if head.startswith(b"(\xb5/\xfd"):
        return ": zstd-compressed: decompress it first (unzstd)"
    if head.startswith(b"7z\xbc\xaf\x27\x1c"):
        return ": a 7-Zip archive: unpack it first"
    if len(head) >= 262 and head[257:262] == b"ustar":
        return f": a tar archive: unpack it first{_holds(_archive_members(path))}"
    if head.startswith(b"\x89HDF"):
        return ": an HDF5 file: export the signals to CSV (a time column and one column per signal)"
    if head.startswith(b"\x93NUMPY"):
        return ": a NumPy .npy array: save it as CSV with a time column"
    if name.endswith(".tlog"):
        return ": a MAVLink telemetry log: convert it to CSV (e.g. pymavlink's mavlogdump.py --format csv)"
    if name.endswith(".toml"):
        return ": a TOML file: a session file is given with --config, beside the log"
    text = head.decode("utf-8", errors="replace")
    lines = text.splitlines()
    if b"\x00" not in head and len(lines) >= 2:
        if text.lstrip().startswith(("{", "[")):
            return ": it looks like JSON: write it as CSV (a time column and one column per signal) or MCAP"
        for d in (",", ";", "\t"):
            if lines[0].count(d) > 0 and lines[0].count(d) == lines[1].count(d):
                return ": it looks like delimited text: name it .csv (or .txt) to read it as CSV"
    return ""


def _directory_hint(path: Path) -> str:
    """What a directory given as a log holds: the logs inside to name instead."""
    try:
        names = sorted(p.name for p in path.iterdir() if p.is_file())
    except OSError:
        return ""
    logs = [n for n in names if Path(n).suffix.lower() in _LOG_SUFFIXES]
    if not logs:
        return (" (the readers take a .mcap, .ulg, .bag, .db3 or .csv file, or a rosbag2 folder with "
                "metadata.yaml; it holds none)")
    return f": name one log file inside it{_holds(logs)}"


def read_signals(path: Path, specs: Sequence[SignalSpec],
                 options: ReadOptions = DEFAULT_READ) -> LogSignals:
    """Read the signals named by ``specs`` from a log of any known format.

    Every value handed back is finite. Samples that share a timestamp are kept
    in file order (the last one wins in the zero-order hold); a note counts them.

    Parameters
    ----------
    path : Path
        The log.
    specs : sequence of SignalSpec
        The signals to read; selectors are column names (CSV), message paths (MCAP) or
        ``TOPIC[:INSTANCE].FIELD`` (ULog). A spec with alternatives (``A|B``) is read by the first
        one the log has; a note of the log says which (``LogSignals.specs`` holds the ones used).
    options : ReadOptions
        How to read it (time column and unit, time source, recover, skip_bad).

    Raises
    ------
    InputError
        If the log cannot be read, ``HEADER`` is asked of a log that is not MCAP, or (without
        ``skip_bad``) a selected value is not a finite number: the message names the signal and the time.
    SelectorError
        If a selector names nothing in the log; for alternatives, if none does: the message names the
        log, the signal and every alternative with why it is not there.
    """
    fmt = detect_format(path)
    if options.time_source is TimeSource.HEADER and fmt not in (LogFormat.MCAP, LogFormat.ROSBAG):
        how = ("by its time column (--time-column)" if fmt is LogFormat.CSV
               else "by each message's timestamp field")
        raise InputError(f"--time-source header is for MCAP logs (messages with header stamps); a "
                         f"{fmt.value.upper()} log is timed {how}", source=str(path))
    import numpy as np

    read = _entry(fmt, "read")
    with np.errstate(over="ignore", invalid="ignore"):  # a scale's overflow is reported below
        log, chosen = _read_choosing(read, Path(path), specs, options)
    return _checked(log, chosen, options.skip_bad)


def _shown(spec: SignalSpec) -> str:
    """One alternative as written: ``roll(SEL)*0.5``."""
    sel = spec.selector if spec.transform is None else f"{spec.transform.value}({spec.selector})"
    return sel if spec.scale == 1.0 else f"{sel}*{spec.scale:g}"


def _why_not(e: SelectorError) -> str:
    """A reader's reason an alternative is not in the log, short enough for one line of several."""
    text = e.message
    for cut in ("; topics:", "; fields:", " (topics:", " (columns:", "; columns:"):
        if cut in text:
            text = text[:text.index(cut)]
    return text if len(text) <= 160 else text[:157] + "..."


def _next_alternatives(read: Callable, path: Path, specs: Sequence[SignalSpec], chosen: list[SignalSpec],
                       options: ReadOptions, first: SelectorError,
                       skipped: dict[int, list[str]]) -> LogSignals | None:
    """With one spec of alternatives: the log read with the first of its later ones that succeeds (``chosen``
    and ``skipped`` updated), or None (``chosen`` as it was) if there are several or none succeeds."""
    which = [i for i, s in enumerate(specs) if s.alternatives]
    if len(which) != 1:
        return None
    i = which[0]
    why = [f"{_shown(chosen[i])} ({_why_not(first)})"]
    for alt in specs[i].alternatives[1:]:
        try:
            log = read(path, [*chosen[:i], alt, *chosen[i + 1:]], options)
        except SelectorError as e:
            why.append(f"{_shown(alt)} ({_why_not(e)})")
            continue
        chosen[i] = alt
        skipped[i] = why
        return log
    return None


def _read_choosing(read: Callable, path: Path, specs: Sequence[SignalSpec],
                   options: ReadOptions) -> tuple[LogSignals, tuple[SignalSpec, ...]]:
    """Read the specs, each with alternatives (``A|B``) as the first one the log has; the specs used.

    Every first choice at once first (one read when the log has them all). Else, with one spec of
    alternatives, everything again with its next alternative, until a read succeeds (which shows the
    earlier ones were what the log lacks); with several, or if none succeeds, each spec of alternatives
    alone, alternative by alternative, then everything with the ones found (so that an error is told
    of the spec it is about). Which was used (and why the ones before it were not) is a note of the log."""

    if not any(s.alternatives for s in specs):
        log = read(path, specs, options)
        return replace(log, specs=tuple(specs)), tuple(specs)
    chosen = [s.choices()[0] for s in specs]
    skipped: dict[int, list[str]] = {}
    try:
        log = read(path, chosen, options)
    except SelectorError as first:
        log = _next_alternatives(read, path, specs, chosen, options, first, skipped)
    if log is None:
        for i, s in enumerate(specs):
            if not s.alternatives:
                continue
            why = []
            for alt in s.alternatives:
                try:
                    read(path, [alt], options)
                except SelectorError as e:
                    why.append(f"{_shown(alt)} ({_why_not(e)})")
                    continue
                chosen[i] = alt
                break
            else:
                raise SelectorError(f"none of the {len(s.alternatives)} alternatives is in the log: "
                                    + "; ".join(why), source=str(path), where=f"signal {s.name}") from None
            skipped[i] = why
        log = read(path, chosen, options)
    for i, s in enumerate(specs):
        if s.alternatives:
            k = s.alternatives.index(chosen[i]) + 1
            note = f"{s.name}: read {_shown(chosen[i])} (alternative {k} of {len(s.alternatives)})"
            if skipped.get(i):
                note += "; not in the log: " + "; ".join(skipped[i])
            log.notes.append(note)
    return replace(log, specs=tuple(chosen)), tuple(chosen)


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
                      signals=tuple(signals), notes=log.notes, specs=log.specs)


def log_info(path: Path, options: ReadOptions = DEFAULT_READ) -> dict:
    """Describe a log: its streams, counts, span, rates, the numeric fields usable as selectors, and
    ``pairs``: the likely setpoint/state pairs among them (:func:`with_pairs`).

    Parameters
    ----------
    path : Path
        The log.
    options : ReadOptions
        How to read it (CSV: the time column and unit; ``recover``: describe the intact part of a
        damaged file, the ``recovery`` entry says what was lost).
    """
    fmt = detect_format(path)
    info = _entry(fmt, "info")
    if fmt is LogFormat.MCAP:  # mcap_info takes its one option by name
        return with_pairs(info(Path(path), recover=options.recover))
    return with_pairs(info(Path(path), options))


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


def read_log_params(path: Path) -> dict[str, float | int]:
    """The parameters of a log: a ``.ulg``'s initial parameters, or a ulog2csv folder's parameter file.

    Parameters
    ----------
    path : Path
        A ULog file (read with pyulog: its ``initial_parameters``), a ulog2csv folder (its
        parameter file, see the module's docstring) or a ``ulog_params`` output file.

    Returns
    -------
    dict
        Name -> value, sorted by name: ``int`` for PX4's INT32 parameters, ``float`` (the float32
        value, widened exactly) for FLOAT ones. E.g. ``MC_ROLLRATE_P``.

    Raises
    ------
    InputError
        If the path does not exist, a folder has no parameter file (or two that disagree), or the
        file is neither a ULog nor a parameter file.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", source=str(path))
    if path.is_dir():
        from .ulog_csv_reader import _scan

        folder = _scan(path)
        if folder.param_file is None:
            raise InputError("no parameter file in the folder: write one with `ulog_params LOG.ulg "
                             f"{path}/params.txt` (its csv, octave or qgc form)", source=str(path))
        return dict(folder.params)
    try:
        with path.open("rb") as f:
            head = f.read(len(ULOG_MAGIC))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=str(path)) from None
    if head == ULOG_MAGIC:
        from .ulog_reader import load_ulog

        ulog = load_ulog(path, [])
        import numpy as np

        return {str(k): (int(v) if isinstance(v, int | np.integer) else float(v))
                for k, v in sorted(ulog.initial_parameters.items())}
    from .px4_params import read_param_file

    return read_param_file(path)[0]
