"""One way from a log to held setpoints, for every job: read -> pair -> name -> tick grid -> sample and hold.

Shared infrastructure, not a job. :func:`sample_log` reads the signals
(:func:`mcs_replay.io.readers.read_signals` with the job's
:class:`~mcs_replay.io.ReadOptions`), pairs each measured state with its setpoint
(:func:`mcs_replay.signals.pair_signals`), names them by a plant's axes where a
plant is given, and holds them on one grid (:func:`mcs_replay.ticks.hold_pairs`,
with the job's :class:`~mcs_replay.ticks.Window`): the grid counts from the log's
start, every setpoint is finite at every tick, and a window holds at least two
ticks (one for the filter pipeline).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..exceptions import McsReplayError
from ..io import DEFAULT_READ, LogSignals, ReadOptions
from ..signals import SignalSpec, pair_signals
from ..ticks import DEFAULT_WINDOW, HeldSignals, RateChoice, Window, hold_pairs

if TYPE_CHECKING:
    from ..sim.registry import PlantDef

__all__ = ["SampledLog", "Sampling", "sample_log"]


@dataclass(frozen=True, kw_only=True)
class Sampling:
    """How a job reads its logs and which ticks it samples: the base of every job's dataclass."""

    read: ReadOptions = DEFAULT_READ
    """How the logs are read."""
    window: Window = DEFAULT_WINDOW
    """The rate (None: the plant's control rate, or without a plant inferred from each log's setpoints) and
    the window, s from each log's start."""


@dataclass(frozen=True, eq=False)
class SampledLog(HeldSignals):
    """A log read and held on its tick grid: :class:`~mcs_replay.ticks.HeldSignals` and what was read."""

    log: LogSignals
    """The signals as read (format, start, notes)."""


def sample_log(path: Path, setpoints: Sequence[SignalSpec], measured: Sequence[SignalSpec] = (), *,
               read: ReadOptions = DEFAULT_READ, window: Window = DEFAULT_WINDOW,
               plant: PlantDef | None = None, setpoint_mode: str | None = None, by_axis: bool = True,
               min_ticks: int = 2, signals: LogSignals | None = None,
               note: Callable[[str], None] | None = None, params: Any = None) -> SampledLog:
    """Read a log's setpoints (and measured states) and hold them on one tick grid.

    Parameters
    ----------
    path : Path
        The log.
    setpoints, measured : sequence of SignalSpec
        The ``-s`` and ``-m`` arguments.
    read : ReadOptions
        How to read the log.
    window : Window
        The rate and the window.
    plant : PlantDef, optional
        Its control rate is the default rate and (with ``by_axis``) its axes name the setpoints
        (:meth:`~mcs_replay.sim.registry.PlantDef.name_setpoints`); None: the rate is inferred and
        the setpoints keep their names.
    setpoint_mode : str, optional
        The plant's setpoint mode; None: its default.
    by_axis : bool
        Name the setpoints by the plant's axes (False: the plant gives only the rate).
    min_ticks : int
        The fewest ticks the window may hold.
    signals : LogSignals, optional
        The signals, already read (a sweep's client reads them for its workers); None: read them here.
    note : callable, optional
        Told each of the reader's notes as soon as the log is read; None: they are in ``log.notes``.
    params : object, optional
        The plant's parameters: a twin's own controller rate is the default rate
        (:meth:`~mcs_replay.sim.registry.PlantDef.rate_for`).

    Returns
    -------
    SampledLog
        The grid, the rate, the pairs and their held values, and the signals as read.

    Raises
    ------
    McsReplayError
        What reading, pairing, naming or the grid refuse (:func:`~mcs_replay.ticks.hold_pairs`); an
        error about the log names it.
    """
    from ..io.readers import read_signals

    log = signals if signals is not None else read_signals(path, [*setpoints, *measured], read)
    for text in log.notes if note is not None else ():
        note(text)
    n_sp = len(setpoints)
    pairs = pair_signals(log.signals[:n_sp], log.signals[n_sp:], named=[m.named for m in measured])
    default_rate = None if plant is None else RateChoice(*plant.rate_for(params))
    if plant is not None and by_axis:
        named = plant.name_setpoints(pairs, plant.resolve_mode(setpoint_mode)[0])
    else:
        named = {p.name: p for p in pairs}
    try:
        held = hold_pairs(named, window, origin_ns=log.start_ns, default_rate=default_rate,
                          min_ticks=min_ticks)
    except McsReplayError as e:
        raise e.at(source=str(path)) from None
    return SampledLog(**vars(held), log=log)
