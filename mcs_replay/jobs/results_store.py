"""A sweep's finished pieces on disk as they arrive: a Parquet dataset keyed by (log content, setting).

Shared infrastructure of the jobs (``sweep`` uses it). Every piece of work that comes back (one log,
some of its settings) is written at once as one file ``part-NNNNNN-XXXXXXXX.parquet`` in the folder
(written beside, then renamed: a file there is whole), one record per result row, with the columns

- ``log_key``: the SHA-256 of the log's content (:func:`mcs_replay.io.remote.log_key`; of a URL, of what
  its server says of its version where it does), so a log moved or renamed is the same log, and an
  edited one is not;
- ``setting_key``: a digest of the setting and of everything else of the job that changes its numbers
  (selectors, reading, window, plant, gains, noise, steps, mcs-replay's version): the *fingerprint*
  the caller gives;
- ``log``, ``setting``, ``axis``: the row's path, label and axis as written (for a person or a query);
- ``row``: the whole row (JSON: floats round-trip exactly, NaN and infinities included), ``info``: the
  log's facts (rate, ticks, frame), ``notes``: the warnings reading it gave.

An interrupted sweep leaves every piece finished before; :meth:`ResultsStore.load` hands them back to the
next run, which computes only the rest. The folder may be read as one dataset (``pyarrow.dataset``,
pandas, DuckDB).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..exceptions import OutputError

__all__ = ["PART_GLOB", "ResultsStore", "StoredSetting"]

PART_GLOB = "part-*.parquet"
"""The files of the dataset (anything else in the folder is not read)."""

_COLUMNS = ("log_key", "setting_key", "log", "setting", "axis", "row", "info", "notes")


def _jsonable(value: Any) -> Any:
    """A NumPy scalar as the Python number it is (JSON writes floats exactly, as ``repr``)."""
    item = getattr(value, "item", None)
    if callable(item):
        return item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


@dataclass(frozen=True)
class StoredSetting:
    """The stored result of one setting on one log."""

    log: str
    """The log's path when it was computed."""
    rows: list[dict[str, Any]]
    """Its rows, in the order they were computed (one per axis)."""
    info: dict[str, Any]
    """The log's facts."""
    notes: list[str]
    """The warnings reading the log gave."""

    def at(self, log: str) -> StoredSetting:
        """The same result as if computed for the log at ``log`` (the same content at another path).

        Parameters
        ----------
        log : str
            The log's path now.
        """
        if log == self.log:
            return self
        return StoredSetting(log, [{**r, "log": log} if "log" in r else r for r in self.rows],
                             {**self.info, "log": log} if "log" in self.info else self.info,
                             [n.replace(self.log, log) for n in self.notes])


class ResultsStore:
    """A folder of finished pieces (module docstring).

    Parameters
    ----------
    folder : Path
        The dataset's folder; made (with its parents) when the first piece is written.
    fingerprint : str
        What, besides the setting, changes a setting's numbers (any text; digested with each setting).
    """

    def __init__(self, folder: Path, fingerprint: str) -> None:
        self.folder = Path(folder)
        """The dataset's folder."""
        self.fingerprint = fingerprint
        """The job's part of every setting key."""
        self.written = 0
        """Pieces written by this store."""
        self._prefix = uuid.uuid4().hex[:8]
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputError("--resume must name a folder (the results dataset), not a file",
                              source=str(self.folder))

    def setting_key(self, setting: Any) -> str:
        """The key of ``setting`` in this job: a digest of the fingerprint and the setting's ``repr``.

        Parameters
        ----------
        setting : Setting
            A setting (its ``repr`` says every value it was given).

        Returns
        -------
        str
            32 hex digits.
        """
        return hashlib.sha256(f"{self.fingerprint}\0{setting!r}".encode()).hexdigest()[:32]

    def parts(self) -> list[Path]:
        """The dataset's files, in name order (the order they were written by one run)."""
        if not self.folder.is_dir():
            return []
        return sorted(self.folder.glob(PART_GLOB))

    def load(self, log_keys: set[str], setting_keys: set[str]) -> dict[tuple[str, str], StoredSetting]:
        """The stored results of these logs and settings.

        Parameters
        ----------
        log_keys : set of str
            The logs' content keys wanted.
        setting_keys : set of str
            The settings' keys wanted (:meth:`setting_key`).

        Returns
        -------
        dict
            (log key, setting key) -> its result; a pair stored twice (the same log given twice) once.

        Raises
        ------
        OutputError
            If a file of the dataset cannot be read (not one this tool wrote).
        """
        import pyarrow.parquet as pq

        found: dict[tuple[str, str], StoredSetting] = {}
        for part in self.parts():
            try:
                table = pq.read_table(part, columns=list(_COLUMNS))
            except Exception as e:  # pyarrow's errors have no common base
                raise OutputError(f"not a results file of mcs-replay ({type(e).__name__}: {e}); move it "
                                  "out of the folder", source=str(part)) from None
            cols = table.to_pydict()
            fresh: dict[tuple[str, str], StoredSetting] = {}
            for i, (lk, sk) in enumerate(zip(cols["log_key"], cols["setting_key"], strict=True)):
                key = (lk, sk)
                if lk not in log_keys or sk not in setting_keys or key in found:
                    continue
                got = fresh.get(key)
                if got is None:
                    got = fresh[key] = StoredSetting(cols["log"][i], [], json.loads(cols["info"][i]),
                                                     json.loads(cols["notes"][i]))
                got.rows.append(json.loads(cols["row"][i]))
            found.update(fresh)
        return found

    def put(self, log_key: str, log: str, setting_keys: Sequence[str], rows: Sequence[dict[str, Any]],
            info: dict[str, Any], notes: Sequence[str]) -> Path:
        """Write one piece: its settings' rows (in setting order, the same number per setting).

        Parameters
        ----------
        log_key : str
            The log's content key.
        log : str
            The log's path, as in the rows.
        setting_keys : sequence of str
            The piece's settings' keys, in order.
        rows : sequence of dict
            The piece's rows: ``len(rows) / len(setting_keys)`` per setting, in setting order.
        info : dict
            The log's facts.
        notes : sequence of str
            The warnings reading the log gave.

        Returns
        -------
        Path
            The file written.

        Raises
        ------
        OutputError
            If the folder cannot be written.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        per, rest = divmod(len(rows), max(1, len(setting_keys)))
        if rest or (setting_keys and not per and rows):
            raise ValueError(f"{len(rows)} rows do not split evenly over {len(setting_keys)} settings")
        info_text = json.dumps(info, default=_jsonable)
        notes_text = json.dumps(list(notes))
        keys = [setting_keys[i // per] for i in range(len(rows))] if per else []
        table = pa.table({
            "log_key": pa.array([log_key] * len(rows), pa.string()),
            "setting_key": pa.array(keys, pa.string()),
            "log": pa.array([log] * len(rows), pa.string()),
            "setting": pa.array([str(r.get("setting", "")) for r in rows], pa.string()),
            "axis": pa.array([str(r.get("axis", "")) for r in rows], pa.string()),
            "row": pa.array([json.dumps(r, default=_jsonable, allow_nan=True) for r in rows], pa.string()),
            "info": pa.array([info_text] * len(rows), pa.string()),
            "notes": pa.array([notes_text] * len(rows), pa.string()),
        })
        name = f"part-{self._prefix}-{self.written:06d}-{uuid.uuid4().hex[:8]}.parquet"
        final = self.folder / name
        tmp = self.folder / f".{name}.tmp"
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            try:
                pq.write_table(table, tmp)
                os.replace(tmp, final)
            finally:
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
        except OSError as e:
            raise OutputError(f"cannot write the results dataset: {e.strerror or e}",
                              source=str(self.folder)) from None
        self.written += 1
        return final

    def remove(self) -> None:
        """Delete the dataset's files and the folder if nothing else is in it."""
        for part in self.parts():
            with contextlib.suppress(FileNotFoundError):
                part.unlink()
        with contextlib.suppress(OSError):
            self.folder.rmdir()

