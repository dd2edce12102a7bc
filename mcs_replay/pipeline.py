"""The filter pipeline's core: selected signals -> tick grid -> reference generators.

No file format, no Rerun, no CLI here: readers hand in :class:`SignalPair`
objects, writers take the :class:`PipelineResult`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .exceptions import InputError, McsReplayError
from .filters import FilterOutput
from .filters._jit import plain_fits
from .signals import SignalPair
from .spec import FilterSpec, assign_labels
from .ticks import HeldSignals, RateChoice, TickGrid, Window, hold_pairs

__all__ = ["FilterRun", "InitialState", "PipelineResult", "SignalResult", "run_filters", "run_pipeline"]


@dataclass(frozen=True)
class FilterRun:
    """One generator run over one signal."""

    spec: FilterSpec
    """The spec, with its label."""
    effective: dict[str, float]
    """Every effective parameter value (what the filter resolved them to)."""
    output: FilterOutput
    """q, q̇, q̈ per tick."""

    @property
    def label(self) -> str:
        """The run's label (unique within a pipeline)."""
        assert self.spec.label is not None
        return self.spec.label


@dataclass(frozen=True)
class InitialState:
    """Where a generator starts."""

    value: float
    """q[0], in the setpoint's unit."""
    source: str
    """``"measured"`` (the state held at the first tick) or ``"setpoint"``."""


@dataclass(frozen=True)
class SignalResult:
    """Everything the pipeline computed for one setpoint."""

    pair: SignalPair
    """The raw setpoint (and measured state) as read."""
    x: np.ndarray
    """Shape (n,), float64: the setpoint held at each tick."""
    measured: np.ndarray | None
    """Shape (n,), float64: the measured state held at each tick (NaN before its first sample)."""
    initial: InitialState
    """q[0] of every generator."""
    runs: tuple[FilterRun, ...]
    """One per filter spec, in order."""

    @property
    def name(self) -> str:
        """The signal's name."""
        return self.pair.name


@dataclass(frozen=True)
class PipelineResult:
    """The grid and every signal's results."""

    grid: TickGrid
    """The ticks shared by all signals."""
    rate: RateChoice
    """The rate and why it was chosen."""
    signals: tuple[SignalResult, ...]
    """In the order of the setpoints."""


def run_pipeline(pairs: Sequence[SignalPair], specs: Sequence[FilterSpec], *,
                 rate_hz: float | None = None, origin_ns: int | None = None,
                 start_s: float | None = None, end_s: float | None = None) -> PipelineResult:
    """Sample every setpoint causally onto one grid and run every generator on it.

    Parameters
    ----------
    pairs : sequence of SignalPair
        The setpoints and their measured states.
    specs : sequence of FilterSpec
        The generators; labels are assigned here if not yet.
    rate_hz : float, optional
        The control rate; default: inferred (:func:`~mcs_replay.ticks.infer_rate`).
    origin_ns : int, optional
        The log's start, ns (``start_s``/``end_s`` count from it).
    start_s, end_s : float, optional
        A window, s from the log's start.

    Returns
    -------
    PipelineResult
        The grid, the rate choice, and per signal the sampled setpoint and each run.

    Raises
    ------
    InputError
        If there is no setpoint or no tick.
    FilterParameterError
        If a generator's parameters are invalid for this rate (e.g. an unstable ratio).
    """
    held = hold_pairs({p.name: p for p in pairs}, Window(rate_hz, start_s, end_s), origin_ns=origin_ns,
                      min_ticks=1)
    return run_filters(held, specs)


def run_filters(held: HeldSignals, specs: Sequence[FilterSpec], *,
                done: Callable[[int, int], None] | None = None) -> PipelineResult:
    """Run every generator on setpoints already held at the ticks (:func:`~mcs_replay.ticks.hold_pairs`).

    Each generator starts at the measured state held at the first tick, or at the setpoint where
    there is none.

    Parameters
    ----------
    held : HeldSignals
        The grid and the held setpoints and measured states.
    specs : sequence of FilterSpec
        The generators; labels are assigned here if not yet.
    done : callable, optional
        Told ``(runs done, runs in all)`` after each generator's run over a setpoint (for a progress
        display).

    Returns
    -------
    PipelineResult
        The grid, the rate choice, and per signal the sampled setpoint and each run.

    Raises
    ------
    InputError
        If there is no filter.
    FilterParameterError
        If a generator's parameters are invalid for this rate (e.g. an unstable ratio).
    """
    if not specs:
        raise InputError("no filter given (give -f/--filter)")
    specs = assign_labels(specs) if any(s.label is None for s in specs) else list(specs)
    grid = held.grid
    resolved = []
    for s in specs:
        try:
            resolved.append(s.filter.describe(grid.h0, s.params))
        except McsReplayError as e:
            raise e.at(where=f"filter {s.text or s.name!r}") from None
    plain_fits(len(grid) * len(specs) * len(held.pairs))  # past the plain budget: every kernel compiled
    results = []
    for name, pair in held.pairs.items():
        x, measured = held.setpoints[name], held.measured.get(name)
        initial = InitialState(float(x[0]), "setpoint")
        if measured is not None and math.isfinite(measured[0]):
            initial = InitialState(float(measured[0]), "measured")
        runs = []
        for s, eff in zip(specs, resolved, strict=True):
            runs.append(FilterRun(s, eff, _run_filter(s, x, grid, initial.value, pair.name)))
            if done is not None:
                done(len(results) * len(specs) + len(runs), len(held.pairs) * len(specs))
        results.append(SignalResult(pair, x, measured, initial, tuple(runs)))
    return PipelineResult(grid, held.rate, tuple(results))


def _run_filter(spec: FilterSpec, x: np.ndarray, grid: TickGrid, q0: float, signal: str) -> FilterOutput:
    """One generator over one held setpoint; an overflow of float64 is an error that says so.

    The setpoint is finite; an output that is not means the filter's arithmetic left float64
    (values near 1e308, or steps so large their derivatives are): refused, never written.
    """
    where = f"signal {signal}, filter {spec.label or spec.name}"
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # reported below, in one line
        try:
            out = spec.filter(x, grid.h0, q0=q0, **spec.params)
        except McsReplayError as e:
            raise e.at(where=where) from None
        except (ArithmeticError, ValueError, RuntimeError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else ""
            raise InputError(f"the filter failed on this setpoint ({type(e).__name__}: {first}); its values "
                             f"reach {float(np.max(np.abs(x))):.3g}", where=where) from None
        except Exception as e:  # e.g. ruckig.RuckigError (an Exception of its own) on absurd targets
            if type(e).__module__.split(".")[0] != "ruckig":
                raise
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise InputError(f"Ruckig cannot plan this setpoint (its values reach "
                             f"{float(np.max(np.abs(x))):.3g}): {first}", where=where) from None
    for name, a in (("q", out.q), ("q̇", out.qd), ("q̈", out.qdd)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            k = int(bad[0])
            t = (grid.t_ns[k] - grid.origin_ns) / 1e9
            raise InputError(f"{name} overflows float64 at tick {k} (t = {t:.6g} s): the setpoint's values "
                             f"reach {float(np.max(np.abs(x))):.3g}; rescale it (SELECTOR*SCALE) into a "
                             "range the filter's derivatives fit in", where=where)
    return out
