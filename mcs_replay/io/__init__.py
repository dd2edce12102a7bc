"""The edges: readers that turn a log into signals, writers that put results into files.

Everything here may import the core; the core imports nothing from here.

:class:`ReadOptions` is the one declaration of how a log is read: each field's
metadata gives its command-line option, from which the CLI's options
(:func:`mcs_replay.cli.common.log_options`) and the session-file keys
(:data:`mcs_replay.cli.session.KEYS`) are made. A new reading option is one field
here and the reader that uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the CLI imports this module at start-up: keep numpy out of it
    from ..signals import Signal, SignalSpec

__all__ = ["DEFAULT_READ", "MCAP_MAGIC", "ULOG_MAGIC", "LogFormat", "LogSignals", "ReadOptions", "TimeSource",
           "TimeUnit"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The first eight bytes of an MCAP file."""
ULOG_MAGIC = b"ULog\x01\x12\x35"
"""The first seven bytes of a PX4 ULog file (the eighth is the format version)."""


class LogFormat(StrEnum):
    """The log formats the readers know."""

    CSV = "csv"
    MCAP = "mcap"
    ULOG = "ulog"
    ULOG_CSV = "ulog-csv"
    """A folder of pyulog ``ulog2csv`` CSVs, one per ULog topic (:mod:`mcs_replay.io.ulog_csv_reader`)."""
    ROSBAG = "rosbag"
    """A ROS 1 bag, a rosbag2 SQLite ``.db3`` or a rosbag2 folder (read through ``rosbags``)."""


class TimeSource(StrEnum):
    """Which clock an MCAP message's samples are stamped with."""

    LOG = "log"
    """The MCAP record's log_time (when the recorder wrote the message)."""
    HEADER = "header"
    """The message's own stamp: ROS 2 ``header.stamp``, protobuf (Foxglove) ``timestamp``."""


class TimeUnit(StrEnum):
    """Units of a CSV time column."""

    S = "s"
    MS = "ms"
    US = "us"
    NS = "ns"

    @property
    def ns(self) -> int:
        """Nanoseconds per unit."""
        return {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}[self.value]


@dataclass(frozen=True)
class LogSignals:
    """What a reader returns: the selected signals and the log's time span."""

    path: Path
    """The log."""
    format: LogFormat
    """Its format."""
    start_ns: int
    """The first timestamp of any record in the log, ns on its clock."""
    end_ns: int
    """The last timestamp of any record in the log, ns on its clock."""
    signals: tuple[Signal, ...]
    """One per requested spec, in request order."""
    notes: list[str] = field(default_factory=list)
    """Things worth telling the user (e.g. rows sorted, duplicates resolved)."""
    specs: tuple[SignalSpec, ...] = ()
    """The spec each signal was read by, in request order: for a spec with alternatives (``A|B``) the
    one the log had (:func:`mcs_replay.io.readers.read_signals` fills it in)."""

    def selectors(self) -> list[str]:
        """The selectors the signals were read by (the alternatives chosen), in request order."""
        return [s.selector for s in self.specs]


@dataclass(frozen=True)
class ReadOptions:
    """How a log is read: the reading options every command that reads logs shares.

    Each field's ``metadata`` declares its command-line option: ``flags`` (the long
    one first), ``help`` and, optionally, ``metavar``. The session-file key is the
    long flag without ``--``; the option's type and the key's check follow the
    field's type. Enum fields also take their values as strings. A field's ``help`` is its
documentation, written once.
    """

    time_column: str | None = field(default=None, metadata={
        "flags": ("--time-column",), "help": "CSV: the time column (default: t, time or timestamp)."})
    time_unit: TimeUnit = field(default=TimeUnit.S, metadata={
        "flags": ("--time-unit",), "help": "CSV: the time column's unit."})
    time_source: TimeSource = field(default=TimeSource.LOG, metadata={
        "flags": ("--time-source",),
        "help": "MCAP and ROS bags: time each sample by the record's log_time, or by the message's own "
        "header stamp (ROS header.stamp, protobuf timestamp)."})
    recover: bool = field(default=False, metadata={
        "flags": ("--recover",),
        "help": "MCAP, ULog, ROS bags and CSV (a last row cut short): if the log is damaged (truncated, "
        "corrupt), process the intact part -- every message before the damage -- and say what was lost, "
        "instead of stopping; every output records it (mcs_replay.recovery)."})
    skip_bad: bool = field(default=False, metadata={
        "flags": ("--skip-bad",), "help": "Drop non-finite samples (NaN, inf, empty cells, JSON null) and "
        "count them, instead of stopping at the first."})

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_unit", TimeUnit(self.time_unit))
        object.__setattr__(self, "time_source", TimeSource(self.time_source))


DEFAULT_READ = ReadOptions()
"""Every reading option at its default (the default argument of the readers)."""
