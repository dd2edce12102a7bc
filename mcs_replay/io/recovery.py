"""The recovery record of a log read with ``--recover``: what was lost and where, for every output.

An MCAP read with ``--recover`` gets, in an augmented MCAP copy, the metadata record
``mcs_replay.recovery`` (:meth:`mcs_replay.io.mcap_records.Recovery.metadata`, written by the MCAP
writer as it copies the input). :func:`recovery_record` makes the same record, from the readers'
notes, for every input format (ULog, CSV, ROS bag, MCAP), so that every output made from a recovered
log carries it:

* an MCAP made from a ULog, CSV or bag: the metadata record ``mcs_replay.recovery``;
* a Rerun recording: the recording property ``mcs_replay.recovery`` (the viewer's recording panel);
* a CSV (``filter -o OUT.csv``) or a metrics table (``--table``): comment lines
  ``# mcs_replay.recovery KEY=VALUE`` before the header (:func:`comment_lines`; ``pandas.read_csv(...,
  comment="#")`` and mcs-replay's own CSV reader skip them).

Nothing is added for a log that was read whole.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

from . import LogSignals

__all__ = ["RECORD_NAME", "comment_lines", "recovery_record"]

RECORD_NAME = "mcs_replay.recovery"
"""The name of the record (MCAP metadata, Rerun property, CSV comment)."""

_PREFIXES = ("damaged log (--recover): ", "damaged bag (--recover): ")
_CUT_RE = re.compile(r"ends at byte (\d+) inside the (?:message|row) that starts at byte (\d+)")


def recovery_record(log: LogSignals) -> dict[str, str] | None:
    """The record of what ``--recover`` lost in a log, from its reader's notes (None: nothing lost).

    Parameters
    ----------
    log : LogSignals
        What was read.

    Returns
    -------
    dict of str to str or None
        ``recovered`` (``"true"``), ``recovery_note`` (the readers' sentences), ``recovery_format``,
        ``recovery_damage_offset`` and ``recovery_bytes_lost`` where the note names the byte the damage
        starts at (a cut ULog or CSV; empty otherwise), ``recovery_last_log_time_ns`` (the last record
        read, ns on the log's clock) -- the keys of the MCAP reader's record, so one reader reads both.
    """
    notes = [n for n in log.notes if n.startswith(_PREFIXES)]
    if not notes:
        return None
    text = " ".join(next(n.removeprefix(p) for p in _PREFIXES if n.startswith(p)) for n in notes)
    m = _CUT_RE.search(text)
    return {
        "recovered": "true",
        "recovery_note": text,
        "recovery_format": str(log.format.value),
        "recovery_damage_offset": m.group(2) if m else "",
        "recovery_bytes_lost": str(int(m.group(1)) - int(m.group(2))) if m else "",
        "recovery_last_log_time_ns": str(int(log.end_ns)),
    }


def comment_lines(record: Mapping[str, str] | None) -> list[str]:
    """The record as CSV comment lines, one per entry: ``# mcs_replay.recovery KEY=VALUE``.

    Parameters
    ----------
    record : mapping of str to str or None
        :func:`recovery_record`'s; None: no lines.
    """
    if not record:
        return []
    return [f"# {RECORD_NAME} {k}={' '.join(str(v).split())}" for k, v in record.items()]
