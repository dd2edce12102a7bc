"""The edges: readers that turn a log into signals, writers that put results into files.

Everything here may import the core; the core imports nothing from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the CLI imports this module at start-up: keep numpy out of it
    from ..signals import Signal

__all__ = ["LogFormat", "LogSignals", "TimeSource", "TimeUnit"]


class LogFormat(StrEnum):
    """The log formats the readers know."""

    CSV = "csv"
    MCAP = "mcap"
    ULOG = "ulog"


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
    """What a reader returns: the selected signals and the log's time span.

    Attributes
    ----------
    path : Path
        The log.
    format : LogFormat
        Its format.
    start_ns, end_ns : int
        The first and last timestamp of any record in the log, ns on its clock.
    signals : tuple of Signal
        One per requested spec, in request order.
    notes : list of str
        Things worth telling the user (e.g. rows sorted, duplicates resolved).
    """

    path: Path
    format: LogFormat
    start_ns: int
    end_ns: int
    signals: tuple[Signal, ...]
    notes: list[str] = field(default_factory=list)
