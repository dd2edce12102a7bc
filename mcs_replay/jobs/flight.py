"""Where a multicopter flew, from its PX4 log: the flown segments and the parts every stream covers.

Shared infrastructure, not a job: the twin fit (:mod:`.twin`) fits only where the vehicle flew, and a
replay on the twin (:mod:`.replay`) replays that flight by default. Also the PX4 topic names each stream of
the rate loop is looked for under (:data:`DEFAULT_SOURCES`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError
from ..plants.rate_twin import AXES
from ..signals import Signal, SignalSpec, parse_signal_spec

__all__ = ["DEFAULT_SOURCES", "GAP_S", "MIN_SEGMENT_S", "LogStreams", "choose_source", "covered_segments",
           "flown_segments", "motors_off"]

DEFAULT_SOURCES: dict[str, dict[str, tuple[str, ...]]] = {
    "setpoint": {"roll": ("vehicle_rates_setpoint.roll",), "pitch": ("vehicle_rates_setpoint.pitch",),
                 "yaw": ("vehicle_rates_setpoint.yaw",)},
    "measured": {a: (f"vehicle_angular_velocity.xyz[{i}]", f"vehicle_attitude.{a}speed",
                     f"sensor_gyro.{'xyz'[i]}", f"sensor_combined.gyro_rad[{i}]")
                 for i, a in enumerate(AXES)},
    "command": {a: (f"actuator_controls_0.control[{i}]", f"vehicle_torque_setpoint.xyz[{i}]")
                for i, a in enumerate(AXES)},
}
"""Per stream and axis, the PX4 selectors tried in order (old PX4: ``vehicle_attitude.rollspeed`` and
``actuator_controls_0``; newer: ``vehicle_angular_velocity.xyz`` and ``vehicle_torque_setpoint.xyz``, the
rate controller's output since v1.13). Logs that record only ``actuator_motors`` (after the mixer) are
fitted on the rate alone: the mixer is not inverted."""

MIN_SEGMENT_S = 1.0
"""s: flown segments shorter than this are left out (a hop's take-off and touch-down transients)."""
GAP_S = 0.1
"""s: a stream is taken to be missing where two of its samples lie more than this, or ten of its median
sample intervals, apart (a logging dropout, or a topic the logger started late): a setpoint held across
such a hole would be a value the controller never saw."""
_LANDED = "vehicle_land_detected.landed"
_ARMED = "vehicle_status.arming_state"
_THRUST = ("vehicle_rates_setpoint.thrust_body[2]", "vehicle_rates_setpoint.thrust",
           "actuator_controls_0.control[3]")
_ARMED_STATE = 2.0  # ARMING_STATE_ARMED in vehicle_status
_FLYING_THRUST = 0.1  # |thrust| above which an armed vehicle without a land detector counts as flying


def _segments(t_ns: np.ndarray, flying: np.ndarray, start_ns: int, end_ns: int) -> list[tuple[int, int]]:
    """Runs of ``flying`` (a step signal at ``t_ns``) as ``(t0, t1)`` ns, clipped to ``[start, end]``."""
    out: list[tuple[int, int]] = []
    t0 = None
    for t, f in zip(t_ns, flying, strict=True):
        if f and t0 is None:
            t0 = int(t)
        elif not f and t0 is not None:
            out.append((t0, int(t)))
            t0 = None
    if t0 is not None:
        out.append((t0, end_ns))
    return [(max(a, start_ns), min(b, end_ns)) for a, b in out if min(b, end_ns) > max(a, start_ns)]


def _covered(t_ns: np.ndarray) -> list[tuple[int, int]]:
    """The parts of the log a stream sampled at ``t_ns`` covers: its samples with every hole longer than
    :data:`GAP_S` (or ten median intervals) cut out, as ``(t0, t1)`` ns."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) < 2:
        return []
    dt = np.diff(t)
    gap = max(GAP_S * 1e9, 10.0 * float(np.median(dt)))
    cut = np.flatnonzero(dt > gap)
    starts = np.concatenate([[0], cut + 1])
    ends = np.concatenate([cut, [len(t) - 1]])
    return [(int(t[a]), int(t[b])) for a, b in zip(starts, ends, strict=True) if b > a]


def _intersect(a: Sequence[tuple[int, int]], b: Sequence[tuple[int, int]]) -> list[tuple[int, int]]:
    """The parts of the time both interval lists cover."""
    out = [(max(a0, b0), min(a1, b1)) for a0, a1 in a for b0, b1 in b]
    return [(x, y) for x, y in out if y > x]


def covered_segments(segs: Sequence[tuple[int, int]], streams: Mapping[str, Signal], start_ns: int,
                     min_s: float = MIN_SEGMENT_S) -> tuple[list[tuple[int, int]], list[str]]:
    """The flown segments cut to where every stream has samples.

    A fit on a part where a stream is missing would hold the setpoint (or score the rate) across a hole:
    the numbers would look fine and be wrong. What is cut is said.

    Parameters
    ----------
    segs : sequence of (int, int)
        The flown segments, ns on the log's clock.
    streams : mapping of str to Signal
        Selector -> its samples.
    start_ns : int
        The log's start, ns (the notes count seconds from it).
    min_s : float
        s: shorter parts left are dropped.

    Returns
    -------
    tuple
        ``(segments, notes)``.
    """
    to_s = lambda t: (t - start_ns) / 1e9  # noqa: E731
    out = list(segs)
    notes: list[str] = []
    for sel, sig in streams.items():
        cov = _covered(sig.t_ns)
        kept = _intersect(out, cov)
        if sum(b - a for a, b in kept) < sum(b - a for a, b in out):
            where = ", ".join(f"{to_s(a):.2f}–{to_s(b):.2f} s" for a, b in cov) or "nowhere"
            notes.append(f"{sel} has samples only at {where}: the flown time outside is left out")
        out = kept
    min_ns = int(min_s * 1e9)
    short = [s for s in out if s[1] - s[0] < min_ns]
    if short:
        notes.append("left out as shorter than " + f"{min_s:g} s: "
                     + ", ".join(f"{to_s(a):.2f}–{to_s(b):.2f} s" for a, b in short))
    return [s for s in out if s[1] - s[0] >= min_ns], notes


class LogStreams:
    """A log's streams read one selector at a time, each read once (a ULog is parsed anew by every read).

    Parameters
    ----------
    log : Path
        The log.
    read : ReadOptions
        How to read it.
    available : mapping of str to sequence of str
        Channel or topic -> its numeric selectors (:func:`mcs_replay.io.readers.numeric_fields`).
    """

    def __init__(self, log: Path, read: Any, available: Mapping[str, Sequence[str]]) -> None:
        self.log, self.read, self.available = log, read, available
        self._read: dict[str, Signal] = {}

    def has(self, sel: str) -> bool:
        """Whether the log lists ``sel`` among its numeric selectors.

        Parameters
        ----------
        sel : str
            A selector.
        """
        return any(sel in fields for fields in self.available.values())

    def signal(self, sel: str) -> Signal:
        """The stream ``sel`` (read on first use).

        Parameters
        ----------
        sel : str
            A selector the log has.
        """
        if sel not in self._read:
            from ..io.readers import read_signals

            self._read[sel] = read_signals(self.log, [parse_signal_spec(sel)], self.read).signals[0]
        return self._read[sel]


def flown_segments(streams: LogStreams, start_ns: int, end_ns: int) -> tuple[list[tuple[int, int]], str]:
    """The segments the vehicle was flying, ns on the log's clock.

    In order of preference: ``vehicle_land_detected.landed`` = 0; else armed
    (``vehicle_status.arming_state`` = 2) with a thrust setpoint above 0.1; else
    a thrust above 0.1 alone. Every segment is returned; :func:`covered_segments` drops those shorter
    than :data:`MIN_SEGMENT_S`, after cutting them to where the streams have samples.

    Parameters
    ----------
    streams : LogStreams
        The log's streams (and the selectors it has).
    start_ns, end_ns : int
        The window.

    Returns
    -------
    tuple
        ``(segments, reason)``.

    Raises
    ------
    InputError
        If none of those signals is in the log, or they show no flight; the message says what the log shows
        and that ``--start/--end`` choose a part by hand.
    """
    log, have, signal = streams.log, streams.has, streams.signal
    hint = "; give --start/--end to fit a part of the log you know was flown"
    min_ns = int(MIN_SEGMENT_S * 1e9)
    try:
        landed: Signal | None = signal(_LANDED)
    except InputError:
        landed = None
    if landed is not None and len(landed):
        segs = _segments(landed.t_ns, landed.values < 0.5, start_ns, end_ns)
        if not any(b - a >= min_ns for a, b in segs):
            raise InputError(f"the land detector ({_LANDED}) never shows the vehicle in the air for "
                             f"{MIN_SEGMENT_S:g} s{hint}", source=str(log))
        return segs, f"{_LANDED} = 0"
    thrust_sel = next((s for s in _THRUST if have(s)), None)
    thrust = signal(thrust_sel) if thrust_sel else None
    armed = signal(_ARMED) if have(_ARMED) else None
    if thrust is None:
        raise InputError(f"no land detector ({_LANDED}) and no thrust setpoint ({', '.join(_THRUST)}) "
                         f"to find the flight by{hint}", source=str(log))
    flying = np.abs(thrust.values) > _FLYING_THRUST
    reason = f"|{thrust_sel}| > {_FLYING_THRUST:g}"
    if armed is not None and len(armed):
        i = np.clip(np.searchsorted(armed.t_ns, thrust.t_ns, side="right") - 1, 0, len(armed) - 1)
        flying &= armed.values[i] == _ARMED_STATE
        reason += f" while {_ARMED} = armed"
        if not np.any(armed.values == _ARMED_STATE):
            raise InputError(f"the vehicle is never armed ({_ARMED} is "
                             f"{', '.join(f'{v:g}' for v in np.unique(armed.values))} "
                             f"throughout, and |{thrust_sel}| peaks at "
                             f"{float(np.max(np.abs(thrust.values))):.3g}): "
                             f"the log holds no flight{hint}", source=str(log))
    segs = _segments(thrust.t_ns, flying, start_ns, end_ns)
    if not any(b - a >= min_ns for a, b in segs):
        raise InputError(f"no flight found ({reason} for {MIN_SEGMENT_S:g} s){hint}", source=str(log))
    return segs, reason


def motors_off(streams: LogStreams, segs: Sequence[tuple[int, int]]) -> str:
    """A problem if the thrust stayed near zero over every segment fitted (the motors did not run), else
    ``""``.

    Parameters
    ----------
    streams : LogStreams
        The log's streams.
    segs : sequence of (int, int)
        The segments fitted, ns on the log's clock.
    """
    sel = next((s for s in _THRUST if streams.has(s)), None)
    if sel is None:
        return ""
    thrust = streams.signal(sel)
    inside = np.zeros(len(thrust), dtype=bool)
    for a, b in segs:
        inside |= (thrust.t_ns >= a) & (thrust.t_ns <= b)
    if not inside.any() or float(np.max(np.abs(thrust.values[inside]))) >= _FLYING_THRUST / 2:
        return ""
    return (f"|{sel}| stays below {_FLYING_THRUST / 2:g} over the part fitted: the motors were not running, "
            "so the command did nothing to the rate and no twin can come from it")


def choose_source(kind: str, axis: str, given: Mapping[str, SignalSpec], streams: LogStreams,
                  required: bool) -> SignalSpec | None:
    """The stream of ``kind`` (``setpoint``, ``measured``, ``command``) for ``axis``: the user's, else the
    first of :data:`DEFAULT_SOURCES` the log has.

    Parameters
    ----------
    kind : str
        ``setpoint``, ``measured`` or ``command``.
    axis : str
        ``roll``, ``pitch`` or ``yaw``.
    given : mapping of str to SignalSpec
        Axis -> the stream the user chose.
    streams : LogStreams
        The log's streams.
    required : bool
        Whether a missing stream is an error (else None).

    Returns
    -------
    SignalSpec or None
        The stream.

    Raises
    ------
    InputError
        If ``required`` and the log has none of them; the message names them and the flag that gives one.
    """
    if axis in given:
        return given[axis]
    for sel in DEFAULT_SOURCES[kind][axis]:
        if streams.has(sel):
            return parse_signal_spec(sel)
    if required:
        flag = {"setpoint": "-s", "measured": "-m", "command": "-u"}[kind]
        raise InputError(f"no {axis} {kind} ({' or '.join(DEFAULT_SOURCES[kind][axis])}) in the log; "
                         f"give {flag} {axis}=SELECTOR", source=str(streams.log))
    return None
