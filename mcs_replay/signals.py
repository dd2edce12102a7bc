"""Signals: what a reader hands to the core, and how the user names them.

A :class:`Signal` is one scalar stream with integer-nanosecond timestamps. A
:class:`SignalSpec` is the parsed form of a ``-s/--setpoint`` or
``-m/--measured`` argument, ``[NAME=]SELECTOR[*SCALE]``, where the selector
may be wrapped in a transform -- ``roll(SEL)``, ``pitch(SEL)``, ``yaw(SEL)``
of a quaternion field, ``unwrap(SEL)`` of a wrapping angle (see
:mod:`mcs_replay.orientation`). Parsing never evaluates anything: the scale
is a plain decimal literal and the transform one of four words.

**Alternatives.** ``NAME=A|B|C`` names one signal that each log holds under one
of several selectors (a ULog's ``vehicle_angular_velocity.xyz[0]``, an older
ULog's ``vehicle_attitude.rollspeed``, a ROS 2 MCAP's
``/fmu/out/vehicle_angular_velocity.xyz[0]``): each alternative is a whole
``SELECTOR[*SCALE]`` (with its own transform and scale), and the reader uses the
first one the log has (:func:`mcs_replay.io.readers.read_signals`). A ``|``
inside a quoted ``"..."`` topic or field is not a separator.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .exceptions import SelectorError
from .orientation import Transform

__all__ = ["Signal", "SignalPair", "SignalSpec", "default_name", "parse_signal_spec"]

_NAME_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*=(?!=)\s*(.*)$", re.DOTALL)
_SCALE_RE = re.compile(r"^(.*?)\s*\*\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*$", re.DOTALL)
_NOT_WORD_RE = re.compile(r"[^A-Za-z0-9_]+")
_TRANSFORM_RE = re.compile(r"^(roll|pitch|yaw|unwrap)\s*\((.*)\)$", re.DOTALL)


def default_name(selector: str) -> str:
    """Return the default signal name of a selector.

    Every run of characters outside ``[A-Za-z0-9_]`` becomes ``_`` and the
    result is stripped of ``_`` at both ends: ``/joy.axes[1]`` -> ``joy_axes_1``.

    Parameters
    ----------
    selector : str
        The selector as written by the user.
    """
    name = _NOT_WORD_RE.sub("_", selector).strip("_")
    return name or "signal"


@dataclass(frozen=True)
class SignalSpec:
    """A parsed ``[NAME=]SELECTOR[*SCALE]`` argument."""

    name: str
    """The signal's name in every output."""
    selector: str
    """Where the signal is in the log (a CSV column, an MCAP message path)."""
    scale: float = 1.0
    """Factor applied to every sample, after the transform (e.g. joystick axis [-1, 1] -> rad)."""
    text: str = ""
    """The argument as the user wrote it, for error messages."""
    transform: Transform | None = None
    """``roll``/``pitch``/``yaw`` of the quaternion at ``selector``, or ``unwrap`` of the angle there."""
    named: bool = False
    """The user gave the name (``NAME=SELECTOR``); False: it is :func:`default_name` of the selector."""
    alternatives: tuple[SignalSpec, ...] = ()
    """For ``A|B|...``: each alternative as a spec of its own (same name), in the order tried; the fields
    above are the first's. Empty for a single selector."""

    def choices(self) -> tuple[SignalSpec, ...]:
        """The selectors to try, in order: :attr:`alternatives`, or this spec alone."""
        return self.alternatives or (self,)


def _split_alternatives(text: str) -> list[str]:
    """``A|B|C`` split at every ``|`` outside a ``"..."`` quote (``\\"`` escapes a quote inside one)."""
    parts, cur, quoted, i = [], [], False, 0
    while i < len(text):
        c = text[i]
        if quoted and c == "\\" and i + 1 < len(text):
            cur.append(text[i:i + 2])
            i += 2
            continue
        if c == '"':
            quoted = not quoted
        if c == "|" and not quoted:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(c)
        i += 1
    parts.append("".join(cur))
    return parts


def parse_signal_spec(text: str) -> SignalSpec:
    """Parse ``[NAME=]SELECTOR[*SCALE]``, or ``[NAME=]A|B|...`` (alternatives), without evaluating anything.

    Parameters
    ----------
    text : str
        The argument, e.g. ``roll=/joy.axes[0]*0.5``, ``yaw(/vehicle_attitude.q)`` or
        ``roll=vehicle_angular_velocity.xyz[0]|vehicle_attitude.rollspeed``.

    Returns
    -------
    SignalSpec
        The name (given or derived with :func:`default_name` of the first selector), the selector, the
        scale and the transform; with alternatives, each in :attr:`SignalSpec.alternatives`.

    Raises
    ------
    SelectorError
        If a selector is empty, a scale is not a finite number, a transform is malformed or an
        alternative is given twice.
    """
    rest = text.strip()
    name: str | None = None
    m = _NAME_RE.match(rest)
    if m:
        name, rest = m.group(1), m.group(2).strip()
    parts = _split_alternatives(rest)
    if len(parts) == 1:
        return _parse_one(text, name, rest)
    alts = []
    for k, part in enumerate(parts, 1):
        if not part.strip():
            raise SelectorError(f"alternative {k} of {len(parts)} is empty (write A|B, each a selector)",
                                where=f"signal {text!r}")
        alts.append(_parse_one(text, name, part.strip()))
    if name is None:
        alts = [replace(a, name=alts[0].name) for a in alts]
    seen: set[tuple] = set()
    for a in alts:
        key = (a.selector, a.transform, a.scale)
        if key in seen:
            raise SelectorError(f"alternative {a.selector!r} is given twice", where=f"signal {text!r}")
        seen.add(key)
    return replace(alts[0], alternatives=tuple(alts))


def _parse_one(text: str, name: str | None, rest: str) -> SignalSpec:
    """One ``SELECTOR[*SCALE]`` (after the name); ``text`` is the whole argument, for messages."""
    scale = 1.0
    m = _SCALE_RE.match(rest)
    if m:
        rest, scale = m.group(1).strip(), float(m.group(2))
        if not math.isfinite(scale) or scale == 0.0:
            raise SelectorError(f"scale must be a finite, non-zero number, got {m.group(2)!r}",
                                where=f"signal {text!r}")
    if "*" in rest:
        tail = rest[rest.rindex("*") + 1 :].strip()
        raise SelectorError(f"the scale after '*' must be a decimal number, got {tail!r}",
                            where=f"signal {text!r}")
    if not rest:
        raise SelectorError("empty selector", where=f"signal {text!r}")
    full = rest
    transform: Transform | None = None
    m = _TRANSFORM_RE.match(rest)
    if m:
        transform, rest = Transform(m.group(1)), m.group(2).strip()
        if not rest:
            raise SelectorError(f"{transform.value}() needs a selector inside the parentheses",
                                where=f"signal {text!r}")
    elif re.match(r"^(roll|pitch|yaw|unwrap)\s*\(", rest):
        raise SelectorError("a transform must be written WORD(SELECTOR), with the closing parenthesis last",
                            where=f"signal {text!r}")
    return SignalSpec(name=name or default_name(full), selector=rest, scale=scale, text=text,
                      transform=transform, named=name is not None)


@dataclass(frozen=True, eq=False)
class Signal:
    """One scalar stream read from a log."""

    name: str
    """The signal's name (from its :class:`SignalSpec`)."""
    t_ns: np.ndarray
    """Shape (n,), int64, nanoseconds on the log's clock; non-decreasing."""
    values: np.ndarray
    """Shape (n,), float64, in the signal's unit after scaling."""
    source: str = ""
    """Where it came from, for messages: ``FILE:SELECTOR``."""

    def __post_init__(self) -> None:
        t = np.asarray(self.t_ns)
        v = np.asarray(self.values, dtype=np.float64)
        if t.dtype != np.int64:
            raise TypeError(f"Signal {self.name!r}: t_ns must be int64, got {t.dtype}")
        if t.shape != v.shape or t.ndim != 1:
            raise ValueError(f"Signal {self.name!r}: t_ns {t.shape} and values {v.shape} differ")
        object.__setattr__(self, "t_ns", t)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])


@dataclass(frozen=True, eq=False)
class SignalPair:
    """A setpoint and, optionally, the measured state it commands."""

    setpoint: Signal
    """The commanded stream."""
    measured: Signal | None = None
    """The state the setpoint commands, if the log has it."""

    @property
    def name(self) -> str:
        """The pair's name: its setpoint's name."""
        return self.setpoint.name


def pair_signals(setpoints: Sequence[Signal], measured: Sequence[Signal], *,
                 named: Sequence[bool] | None = None) -> list[SignalPair]:
    """Pair each measured state with the setpoint of the same name, or an unnamed one with the only setpoint.

    A measured state the user named (``-m NAME=SELECTOR``) must carry the name of
    a setpoint, with one setpoint as with several: ``-s roll=R -m pitch=P`` is an
    error, not P scored as roll. An unnamed one (``-m SELECTOR``, its name derived
    from the selector) goes to the only setpoint when there is one.

    Parameters
    ----------
    setpoints : sequence of Signal
        The setpoints, in order.
    measured : sequence of Signal
        The measured states.
    named : sequence of bool, optional
        Per measured state, whether the user named it (:attr:`SignalSpec.named`); None: none was
        named (every one may go to an only setpoint).

    Raises
    ------
    SelectorError
        If a measured state matches no setpoint, or two match one.
    """
    by_name = {s.name: s for s in setpoints}
    if len(by_name) != len(setpoints):
        dup = next(s.name for s in setpoints if sum(t.name == s.name for t in setpoints) > 1)
        raise SelectorError(f"two setpoints are named {dup!r}; name them with NAME=SELECTOR",
                            where="-s/--setpoint")
    flags = [False] * len(measured) if named is None else list(named)
    if len(flags) != len(measured):
        raise ValueError(f"named has {len(flags)} flags for {len(measured)} measured states")
    paired: dict[str, Signal] = {}
    for m, was_named in zip(measured, flags, strict=True):
        if m.name in by_name:
            target = m.name
        elif len(setpoints) == 1 and not was_named:
            target = setpoints[0].name
        else:
            raise SelectorError(
                f"measured state {m.name!r} matches no setpoint (setpoints: {', '.join(by_name)}); "
                "give it the setpoint's name with NAME=SELECTOR"
                + (", or leave it unnamed (-m SELECTOR) to pair it with the only setpoint"
                   if len(setpoints) == 1 else ""), where="-m/--measured")
        if target in paired:
            raise SelectorError(f"two measured states for setpoint {target!r}", where="-m/--measured")
        paired[target] = m
    return [SignalPair(s, paired.get(s.name)) for s in setpoints]
