"""Outputs that appear whole or not at all, checked before the work: one *output set* per command.

Every output of a command is written to a temporary file beside its destination
(``.NAME.XXXXXXXX.tmp``, in the destination's folder, so that the rename stays on
one file system). The renames wait until every output of the command is complete;
then they are done together (:meth:`OutputSet.commit`): on any failure before or
during them, none of the outputs appears and the files that were there before are
left as they were (a destination already there is kept under a hard link
``.NAME.XXXXXXXX.bak`` until every rename succeeded, and put back otherwise). A stop
signal that lands during the renames waits until they are done, then undoes them
(:data:`mcs_replay._hooks.SIGNALS`): the command stops with none of its outputs.

:func:`output_set` opens the set of a command; :func:`atomic_output` is one
output: inside an open set it joins it, outside it is a set of its own. So a job
whose writers each call :func:`atomic_output` gets all or nothing across its
outputs when its caller (the CLI, around every command) holds a set open.

:func:`check_outputs` is the preflight of the paths, before anything is read.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._hooks import SIGNALS, at_stage
from ..exceptions import McsReplayError, OutputError

__all__ = ["OutputPath", "OutputSet", "atomic_output", "check_not_input", "check_outputs",
           "output_set", "write_json"]


def check_not_input(out: Path, inputs: Iterable[Path]) -> None:
    """Refuse an output path that is one of the inputs.

    Parameters
    ----------
    out : Path
        The output path.
    inputs : iterable of Path
        Every file the command reads.

    Raises
    ------
    OutputError
        If ``out`` is (or links to) an input.
    """
    for i in inputs:
        same = False
        try:
            same = out.exists() and os.path.samefile(out, i)
        except OSError:
            same = False
        if same or out.resolve() == Path(i).resolve():
            raise OutputError("refusing to overwrite an input file", source=str(out))


@dataclass(frozen=True)
class OutputPath:
    """One output a command was asked for, as :func:`check_outputs` checks it."""

    path: Path | None
    """Where (None: not asked for; skipped)."""
    flag: str
    """The option that names it (``-o``, ``--rrd``), for the messages."""
    suffixes: tuple[str, ...]
    """The suffixes it may end in (lower case, with the dot)."""
    what: str = "the output"
    """What it is, for the messages (``the Rerun recording``)."""
    directory: bool = False
    """A folder the command writes files into (``reproduce --rrd DIR``), not a file."""


def check_outputs(outputs: Sequence[OutputPath], inputs: Iterable[Path] = ()) -> None:
    """The preflight of a command's output paths: run it before anything is read.

    For each output given: its suffix is one it may end in; it is no input; no other output names the
    same file; it is not a folder (or, for a ``directory`` output, it is one or can be made); its folder
    exists and a file can be made there (a temporary file is created and removed: the check ``open``
    would make, including a read-only file system).

    Parameters
    ----------
    outputs : sequence of OutputPath
        The outputs (those with ``path`` None are skipped).
    inputs : iterable of Path
        Every file the command reads.

    Raises
    ------
    OutputError
        The first problem, naming the path.
    """
    inputs = [Path(i) for i in inputs]
    seen: dict[Path, str] = {}
    for o in outputs:
        if o.path is None:
            continue
        path = Path(o.path)
        if not o.directory and o.suffixes and path.suffix.lower() not in o.suffixes:
            ends = " or ".join(o.suffixes)
            raise OutputError(f"{o.what} ({o.flag}) must end in {ends}", source=str(path))
        check_not_input(path, inputs)
        key = path.resolve()
        if key in seen:
            raise OutputError(f"{seen[key]} and {o.flag} name the same file", source=str(path))
        seen[key] = o.flag
        if o.directory:
            if path.exists() and not path.is_dir():
                raise OutputError(f"{o.flag} names a folder, but this is a file", source=str(path))
            base = path
            while not base.exists() and base != base.parent:  # made with its parents, as mkdir -p
                base = base.parent
            if not base.is_dir():
                raise OutputError(f"cannot make the folder: {str(base)!r} is a file", source=str(path))
            _check_folder(base, path)
            continue
        if path.is_dir():
            raise OutputError(f"{o.what} ({o.flag}) is a folder", source=str(path))
        _check_folder(path.parent, path)


def _check_folder(parent: Path, path: Path) -> None:
    parent = parent if str(parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"directory {str(parent)!r} does not exist", source=str(path))
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as e:
        raise OutputError(f"cannot write here: {e.strerror}", source=str(path)) from None
    os.close(fd)
    os.unlink(probe)


@dataclass
class _Entry:
    path: Path
    tmp: Path
    done: bool = False


@dataclass
class OutputSet:
    """The outputs of one command: temporary files, renamed onto their destinations together.

    Use :func:`output_set` (which opens one, or joins the one already open) and :meth:`file`.
    """

    entries: list[_Entry] = field(default_factory=list)
    """Every output, in the order asked for."""

    @contextlib.contextmanager
    def file(self, path: Path) -> Iterator[Path]:
        """Yield a temporary path beside ``path``; it is renamed onto ``path`` at :meth:`commit`.

        Parameters
        ----------
        path : Path
            The destination.

        Raises
        ------
        OutputError
            If the folder does not exist or the file cannot be written (naming ``path``, not the
            temporary file).
        """
        path = Path(path)
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"directory {str(parent)!r} does not exist", source=str(path))
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
        except OSError as e:
            raise OutputError(f"cannot write here: {e.strerror}", source=str(path)) from None
        tmp = Path(tmp_name)
        for old in [e for e in self.entries if e.path.resolve() == path.resolve()]:  # asked for twice
            self.entries.remove(old)
            _remove(old.tmp)
        entry = _Entry(path, tmp)
        self.entries.append(entry)
        try:
            os.close(fd)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file the permissions open() would
            yield tmp
            entry.done = True
        except OSError as e:
            raise OutputError(f"cannot write: {e.strerror or e}", source=str(path)) from None
        except McsReplayError as e:
            if e.source == str(tmp):  # a writer named the file it was given: name the one the user asked for
                e.source = str(path)
            raise
        finally:
            if not entry.done:
                self.discard()

    def discard(self) -> None:
        """Remove every temporary file (the destinations are not touched)."""
        for e in self.entries:
            _remove(e.tmp)
        self.entries.clear()

    def commit(self, on_commit: Callable[[], None] | None = None) -> list[Path]:
        """Rename every complete output onto its destination, all or none.

        Parameters
        ----------
        on_commit : callable, optional
            Called once every rename is done, before the stop signals held meanwhile are let through
            (the CLI makes them ignored from then on: the command's work is done).

        Returns
        -------
        list of Path
            The destinations, in order.

        Raises
        ------
        OutputError
            If a rename fails: the renames done are undone (the earlier files put back) first.
        KeyboardInterrupt
            If a stop signal came during the renames: they are undone first.
        """
        entries = [e for e in self.entries if e.done]
        backups: dict[int, Path] = {}
        renamed: list[int] = []
        if SIGNALS.last is not None and not SIGNALS.raising:  # a stop signal came after the work: no rename
            self.discard()
            raise KeyboardInterrupt
        SIGNALS.depth += 1
        SIGNALS.pending = None
        try:
            try:
                for i, e in enumerate(entries):
                    backups_i = _backup(e.path)
                    if backups_i is not None:
                        backups[i] = backups_i
                for i, e in enumerate(entries):
                    os.replace(e.tmp, e.path)
                    renamed.append(i)
                    at_stage("commit")
            except OSError as err:
                failed = entries[len(renamed)].path if len(renamed) < len(entries) else entries[-1].path
                _undo(entries, renamed, backups)
                for b in backups.values():
                    _remove(b)
                raise OutputError(f"cannot write: {err.strerror or err}", source=str(failed)) from None
            if SIGNALS.pending is not None:  # stopped during the renames: none of them stays
                _undo(entries, renamed, backups)
            elif on_commit is not None:
                on_commit()
            for b in backups.values():
                _remove(b)
        finally:
            SIGNALS.depth -= 1
            self.discard()
        if SIGNALS.pending is not None and not SIGNALS.held:
            SIGNALS.pending = None
            raise KeyboardInterrupt
        return [e.path for e in entries]


def _backup(path: Path) -> Path | None:
    """A hard link to the file at ``path`` beside it (None: no file there, or links are not possible)."""
    if not path.is_file():
        return None
    for _ in range(100):
        b = path.with_name(f".{path.name}.{os.urandom(4).hex()}.bak")
        try:
            os.link(path, b)
            return b
        except FileExistsError:
            continue
        except OSError:
            return None
    return None


def _undo(entries: Sequence[_Entry], renamed: Sequence[int], backups: dict[int, Path]) -> None:
    """Put back what the renames in ``renamed`` replaced; remove what they created."""
    for i in reversed(renamed):
        path = entries[i].path
        if i in backups:
            os.replace(backups.pop(i), path)
        else:
            path.unlink(missing_ok=True)


_ACTIVE: ContextVar[OutputSet | None] = ContextVar("mcs_replay_output_set", default=None)


@contextlib.contextmanager
def output_set(on_commit: Callable[[], None] | None = None) -> Iterator[OutputSet]:
    """Open the output set of a command (or join the one already open).

    The outermost block commits when it ends without an exception or with ``SystemExit`` of status 0
    (:meth:`OutputSet.commit`) and discards every temporary file otherwise (including on
    KeyboardInterrupt, which the CLI raises on SIGINT, SIGTERM and SIGHUP). Only a process killed
    outright (SIGKILL, power loss) can leave temporary files behind; the destinations are untouched
    then too.

    Parameters
    ----------
    on_commit : callable, optional
        Passed to :meth:`OutputSet.commit` (outermost block only).

    Yields
    ------
    OutputSet
        The set; write each output inside ``with outputs.file(path) as tmp``.
    """
    active = _ACTIVE.get()
    if active is not None:
        yield active
        return
    outputs = OutputSet()
    token: Any = _ACTIVE.set(outputs)
    try:
        try:
            yield outputs
        except SystemExit as e:
            if e.code not in (0, None):
                raise
            _ACTIVE.reset(token)
            token = None
            outputs.commit(on_commit)
            raise
        if token is not None:
            _ACTIVE.reset(token)
            token = None
        outputs.commit(on_commit)
    finally:
        if token is not None:
            _ACTIVE.reset(token)
        outputs.discard()


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``, renamed onto it when the command's outputs are complete.

    Inside an open :func:`output_set` the file joins it (renamed with the others at its end); outside,
    it is renamed as soon as the block succeeds. On any exception the temporary file is removed and
    ``path`` is left as it was.

    Parameters
    ----------
    path : Path
        The destination.

    Raises
    ------
    OutputError
        If the directory does not exist or the file cannot be written.
    """
    with output_set() as outputs, outputs.file(path) as tmp:
        yield tmp


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON (indented by one space), whole or not at all (:func:`atomic_output`).

    Parameters
    ----------
    path : Path
        The destination.
    data : object
        Plain JSON data: dicts, lists, text, finite numbers, bools and None (NaN is refused with
        ``ValueError``: JSON has no number for it).
    """
    import json

    text = json.dumps(data, indent=1, allow_nan=False)
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def _remove(tmp: Path) -> None:
    """Remove ``tmp`` if it is still there, even if a second Ctrl-C / SIGTERM arrives meanwhile."""
    try:
        tmp.unlink(missing_ok=True)
    except KeyboardInterrupt:
        tmp.unlink(missing_ok=True)
        raise
