"""The preflight of a job's size: ticks x signals x generators x runs -> memory and output bytes, checked
before the work (shared infrastructure, not a job).

The figures are bytes per tick measured by ``tests/bench/bench_job_size.py`` (filter: peak RSS that
grows with the ticks, and file sizes, for S signals and G generators, fitted as
``A + S * B_s + S * G * B_sg`` and rounded up; replay, in its second part: the same per closed-loop run of
the helicopter). A job is refused, in one line
naming the figure and the flag that allows it, when

* its rate is more than :data:`RATE_LIMIT_FACTOR` times the log's own data rate (``--force``), or
* its memory estimate is over the budget (``--memory-budget``, default :data:`DEFAULT_MEMORY_BUDGET`;
  or ``--force``), or
* its outputs would not fit in their folder's free space (``--force``);

and a rate below 1/:data:`RATE_LIMIT_FACTOR` of the data rate is a warning (most samples are skipped).
"""

from __future__ import annotations

import re
import shutil
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..exceptions import McsReplayWarning, SpecError
from ..io.probe import LogProbe

__all__ = [
    "DEFAULT_LIMITS",
    "DEFAULT_MEMORY_BUDGET",
    "MEMORY_BYTES_PER_TICK",
    "MEMORY_BYTES_PER_TICK_RUN",
    "OUTPUT_BYTES_PER_TICK",
    "RATE_LIMIT_FACTOR",
    "JobLimits",
    "JobSize",
    "check_job_size",
    "estimate_job",
    "parse_bytes",
]

MEMORY_BYTES_PER_TICK: dict[str, tuple[int, int, int]] = {
    ".csv": (216, 24, 48), ".mcap": (88, 12, 24), ".rrd": (256, 24, 100),
}
"""Peak memory per tick by output suffix, as (A, B_s, B_sg) of ``A + S * B_s + S * G * B_sg`` (S signals, G
generators: the grid and time texts, each held signal, each generator's q, qd, qdd and their encoding);
bench_job_size.py: -o .csv 210, 24, 44; -o .mcap 85, 10, 20; --rrd 247, 19, 97 bytes (rounded up). A job
takes the largest of its outputs'; other outputs (a table, a plot, a viewer) count as ``.rrd``."""
MEMORY_BYTES_PER_TICK_RUN = 160
"""Peak memory per tick, closed-loop run and axis (the plant's state, commands, scores); bench_job_size.py's
replay part (helicopter, 1 and 3 runs): about 50 (--table), 100 (-o .mcap), 115 (--rrd) bytes, rounded up
for the quadrotor's larger state."""
OUTPUT_BYTES_PER_TICK: dict[str, tuple[int, int, int]] = {
    ".csv": (28, 20, 33), ".mcap": (4, 0, 30), ".rrd": (0, 0, 48),
}
"""Bytes written per tick: (A, B_s, B_sg) of ``A + S * B_s + S * G * B_sg`` by suffix; bench_job_size.py
(the MCAP's B_s, measured slightly negative, is 0). An augmented MCAP also holds the input's size."""
RATE_LIMIT_FACTOR = 100.0
"""A rate more than this many times the log's data rate is refused (``--force``); less than 1/this of it,
a warning."""
DEFAULT_MEMORY_BUDGET = 4 << 30
"""The default ``--memory-budget``: 4 GiB."""

_SIZE_RE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([kmgt]?)i?b?\s*$", re.IGNORECASE)


def parse_bytes(text: str) -> int:
    """A size such as ``4G``, ``512M``, ``1.5GiB`` or ``1000000`` (bytes; K, M, G, T are powers of 1024).

    Parameters
    ----------
    text : str
        The size.

    Raises
    ------
    SpecError
        If it is not a size.
    """
    m = _SIZE_RE.match(text)
    if not m:
        raise SpecError(f"not a size: {text!r} (e.g. 4G, 512M, 1000000)", where="--memory-budget")
    return int(float(m.group(1)) * 1024 ** " kmgt".index(m.group(2).lower() or " "))


def _size_text(n: float) -> str:
    for unit, k in (("TiB", 40), ("GiB", 30), ("MiB", 20), ("KiB", 10)):
        if n >= 1 << k:
            return f"{n / (1 << k):.1f} {unit}"
    return f"{n:.0f} bytes"


@dataclass(frozen=True)
class JobLimits:
    """How big a job may be before it is refused: the options every command that reads logs may take.

    Each field's ``metadata`` declares its command-line option, as :class:`~mcs_replay.io.ReadOptions`
    does.
    """

    force: bool = field(default=False, metadata={
        "flags": ("--force",), "show_default": "off: refused",
        "help": "Run a job the preflight refuses: a rate far above the log's data rate, a memory "
        "estimate over --memory-budget, outputs larger than the free space."})
    memory_budget: str | None = field(default=None, metadata={
        "flags": ("--memory-budget",), "metavar": "SIZE", "show_default": "4G",
        "help": "The memory a job may need (estimated before reading, from the ticks, signals, "
        "generators and runs), e.g. 8G, 512M."})

    @property
    def budget_bytes(self) -> int:
        """The budget in bytes."""
        return DEFAULT_MEMORY_BUDGET if self.memory_budget is None else parse_bytes(self.memory_budget)


DEFAULT_LIMITS = JobLimits()
"""The limits at their defaults."""


@dataclass(frozen=True)
class JobSize:
    """A job's size, estimated before the work."""

    ticks: int
    """Ticks of the grid."""
    memory_bytes: int
    """Peak memory the work needs (beyond the interpreter and the imports), bytes."""
    output_bytes: dict[str, int]
    """Bytes each output will take, by path."""


def estimate_job(ticks: int, signals: int, generators: int, outputs: Sequence[Path] = (), *, runs: int = 0,
                 input_bytes: int = 0) -> JobSize:
    """The memory and output bytes of a job from its ticks, signals, generators and closed-loop runs.

    Parameters
    ----------
    ticks : int
        Ticks of the grid.
    signals : int
        Setpoints (closed loop: the plant's axes).
    generators : int
        Reference generators per signal (closed loop: one per run).
    outputs : sequence of Path
        The outputs (their suffixes pick the figures of :data:`MEMORY_BYTES_PER_TICK` and
        :data:`OUTPUT_BYTES_PER_TICK`).
    runs : int
        Closed-loop runs (0: open loop).
    input_bytes : int
        The input's size (an augmented MCAP holds a copy).

    Returns
    -------
    JobSize
        The estimate.
    """
    figures = [MEMORY_BYTES_PER_TICK.get(Path(p).suffix.lower(), MEMORY_BYTES_PER_TICK[".rrd"])
               for p in outputs] or [MEMORY_BYTES_PER_TICK[".rrd"]]
    per_tick = (max(a + signals * bs + signals * generators * bsg for a, bs, bsg in figures)
                + runs * signals * MEMORY_BYTES_PER_TICK_RUN)
    out: dict[str, int] = {}
    for p in outputs:
        a, bs, bsg = OUTPUT_BYTES_PER_TICK.get(Path(p).suffix.lower(), (0, 0, 0))
        n = ticks * (a + signals * bs + signals * max(generators, runs) * bsg)
        out[str(p)] = int(n + (input_bytes if Path(p).suffix.lower() == ".mcap" else 0))
    return JobSize(ticks, int(ticks * per_tick), out)


def check_job_size(probe: LogProbe | None, *, rate_hz: float | None, start_s: float | None = None,
                   end_s: float | None = None, signals: int, generators: int, outputs: Sequence[Path] = (),
                   runs: int = 0, input_bytes: int = 0, limits: JobLimits = DEFAULT_LIMITS,
                   source: str | None = None, note: Callable[[str], None] | None = None) -> JobSize | None:
    """Refuse a job far beyond the log's own rate, the memory budget or the free space; warn of a rate far
    below the data rate.

    Parameters
    ----------
    probe : LogProbe or None
        The log's duration and data rate (:func:`mcs_replay.io.probe.probe_log`); None: unknown, nothing
        is checked.
    rate_hz : float or None
        The job's tick rate, Hz; None: the data rate (inferred from the log).
    start_s, end_s : float, optional
        The window, s from the log's start.
    signals, generators, runs : int
        As :func:`estimate_job`.
    outputs : sequence of Path
        The outputs.
    input_bytes : int
        The input's size.
    limits : JobLimits
        ``--force`` and ``--memory-budget``.
    source : str, optional
        The log, named in the messages.
    note : callable, optional
        Told the estimate (one line); None: not told.

    Returns
    -------
    JobSize or None
        The estimate; None when the probe is unknown.

    Raises
    ------
    SpecError
        A refusal: one line with the figure and the flag that allows it.
    """
    if probe is None:
        return None
    t0 = max(0.0, start_s or 0.0)
    t1 = probe.duration_s if end_s is None else min(end_s, probe.duration_s)
    span = max(0.0, t1 - t0)
    data = probe.data_rate_hz
    rate = rate_hz if rate_hz is not None else data
    if rate is None:
        return None
    ticks = int(span * rate) + 1
    size = estimate_job(ticks, signals, generators, outputs, runs=runs, input_bytes=input_bytes)
    need = (f"{ticks:,} ticks ({span:.4g} s at {rate:g} Hz, the log's duration from {probe.how}) x "
            f"{signals} signal(s) x {max(generators, 1)} generator(s)" + (f" x {runs} run(s)" if runs else "")
            + f": ~{_size_text(size.memory_bytes)} of memory and "
            f"~{_size_text(sum(size.output_bytes.values()))} of output")
    if note is not None:
        note(f"job size: {need}")
    if limits.force:
        return size
    if data and rate_hz is not None and rate_hz > RATE_LIMIT_FACTOR * data:
        raise SpecError(f"--rate {rate_hz:g} Hz is {rate_hz / data:.3g} times the log's data rate "
                        f"({data:.4g} Hz): the job would need {need}; give --force to run it anyway",
                        source=source)
    if size.memory_bytes > limits.budget_bytes:
        raise SpecError(f"the job would need {need}, over the memory budget of "
                        f"{_size_text(limits.budget_bytes)}: raise --memory-budget (or give --force), or cut "
                        "a window with --start/--end", source=source)
    by_folder: dict[Path, int] = {}
    for p, n in size.output_bytes.items():
        folder = Path(p).parent if str(Path(p).parent) else Path(".")
        by_folder[folder.resolve()] = by_folder.get(folder.resolve(), 0) + n
    for folder, n in by_folder.items():
        try:
            free = shutil.disk_usage(folder).free
        except OSError:
            continue
        if n > free:
            raise SpecError(f"the outputs would take ~{_size_text(n)}, {folder.name or folder} has "
                            f"{_size_text(free)} free ({need}); give --force to try anyway", source=source)
    if data and rate_hz is not None and rate_hz * RATE_LIMIT_FACTOR < data:
        warnings.warn(f"--rate {rate_hz:g} Hz is 1/{data / rate_hz:.3g} of the log's data rate ({data:.4g} "
                      f"Hz): {ticks:,} tick(s), each holding the latest sample; most samples are skipped",
                      McsReplayWarning, stacklevel=2)
    return size
