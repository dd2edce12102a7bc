"""Coordinate frames: how a log's signals map onto the quadrotor model's axes, and back.

The quadrotor model (:mod:`mcs_replay.plants.quadrotor`) flies in a z-up world
with an FLU body (x forward, y left, z up): the ROS convention (REP 103,
ENU world / FLU body), taken as it is. PX4 logs its world in NED (x north, y
east, z down) and its body in FRD (x forward, y right, z down). A log in NED is
brought into the model by one proper rotation, the half turn about x
(``R = diag(1, -1, -1)``), applied to the world and to the body alike:

============================  ====================================
model (z up, FLU body)        log in NED / FRD
============================  ====================================
x, vx                         x, vx (north)
y, vy                         -y, -vy (the model's +y is west)
z, vz                         -z, -vz (up)
roll                          roll
pitch                         -pitch
yaw                           -yaw
roll_rate, pitch_rate,        p, -q, -r (body rates, FRD -> FLU)
yaw_rate
torques U2, U3, U4            U2, -U3, -U4
============================  ====================================

Why the half turn about x, not the NED -> ENU map (x_enu = y_ned, y_enu =
x_ned, z_enu = -z_ned, yaw_enu = π/2 - yaw_ned): both give a z-up world, and
they differ only by a quarter turn about z, to which the model is blind (no
wind, no heading-dependent term). The half turn keeps each axis's table row
about the same horizontal axis as the log's (``x`` is north in both), adds no
π/2 offset to yaw (the setpoint's steps and wraps are unchanged), keeps the
Z-Y-X Euler angles exact (``R Rz(ψ) Ry(θ) Rx(φ) R = Rz(-ψ) Ry(-θ) Rx(φ)``),
and is its own inverse: :func:`to_model` and :func:`from_model` are one map.
So ``--frame ned`` reads "the log is NED/FRD" and the model's frame is
north-west-up (NWU, FLU body); ``--frame enu`` reads "the log is z-up (ENU/FLU)"
and is taken as the model's frame.

Everything the jobs write goes back to the log's frame (the inverse map), and
every output names it. Scores (errors, overshoot, lag, RMS) do not change sign
under the map, so they are the same in either frame.

The numeric core: no file format, no CLI.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import replace
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from .exceptions import SpecError

if TYPE_CHECKING:  # a batch is converted by its signals; frames imports no simulation at run time
    from .sim import SimBatch

__all__ = [
    "FRAME_AXES", "Frame", "batch_in_frame", "default_frame", "describe_frame", "frame_sign",
    "from_model", "has_frame", "model_fields", "parse_frame", "resolve_frame", "to_model"
]


class Frame(StrEnum):
    """The frame a log's signals are in."""

    ENU = "enu"
    """z up: ROS's ENU world and FLU body (REP 103), the model's own; taken as it is."""
    NED = "ned"
    """PX4's NED world and FRD body: turned half a turn about x into the model."""


_FLIPPED = ("y", "z", "pitch", "yaw", "pitch_rate", "yaw_rate")
_KEPT = ("x", "roll", "roll_rate")
FRAME_AXES: tuple[str, ...] = (*_KEPT, *_FLIPPED)
"""The setpoint axes a frame applies to (the quadrotor's); a plant whose axes are not all here has none."""

_SIGN: dict[str, float] = {
    **{a: 1.0 for a in _KEPT}, **{a: -1.0 for a in _FLIPPED},
    "vx": 1.0, "vy": -1.0, "vz": -1.0,
    "cmd_roll_des": 1.0, "cmd_pitch_des": -1.0,
    "u2": 1.0, "u3": -1.0, "u4": -1.0,
}

_PX4_RE = re.compile(r"(?:^|[/(,\s])(?:fmu/(?:out|in)/)?(?:vehicle_\w+|trajectory_setpoint|sensor_gyro\w*|"
                     r"sensor_combined|sensor_accel\w*|actuator_\w+)(?:[.\[/]|$)")


def frame_sign(name: str, frame: Frame) -> float:
    """The factor that takes a signal from ``frame`` to the model's frame (and back).

    Parameters
    ----------
    name : str
        A setpoint axis or a quadrotor :class:`~mcs_replay.sim.SimBatch` signal (``z``, ``ref_z``,
        ``z_meas``, ``pitch_rate``, ``u3``, ...). Signals with no direction (rotor speeds, ``u1``,
        ``saturated``) keep their sign.
    frame : Frame
        The log's frame.

    Returns
    -------
    float
        1.0 or -1.0 (always 1.0 for :attr:`Frame.ENU`).
    """
    if frame is Frame.ENU:
        return 1.0
    base = name.removeprefix("ref_").removesuffix("_meas")
    return _SIGN.get(base, 1.0)


def to_model(values: Mapping[str, np.ndarray], frame: Frame) -> dict[str, np.ndarray]:
    """Signals in the log's frame -> the model's frame.

    Parameters
    ----------
    values : Mapping
        Name -> array (any shape, e.g. (n,) held setpoints or (B, n) batch signals), in the unit of
        the name (m, m/s, rad, rad/s, N).
    frame : Frame
        The log's frame.

    Returns
    -------
    dict
        Name -> the array in the model's frame (a new array where the sign flips, else the same).
    """
    out: dict[str, np.ndarray] = {}
    for name, v in values.items():
        s = frame_sign(name, frame)
        out[name] = v if s == 1.0 else -np.asarray(v)
    return out


def from_model(values: Mapping[str, np.ndarray], frame: Frame) -> dict[str, np.ndarray]:
    """Signals in the model's frame -> the log's frame (the inverse of :func:`to_model`, which is itself).

    Parameters
    ----------
    values : Mapping
        Name -> array (any shape), in the unit of the name.
    frame : Frame
        The log's frame.

    Returns
    -------
    dict
        Name -> the array in the log's frame.
    """
    return to_model(values, frame)


def has_frame(axes: Iterable[str]) -> bool:
    """Whether a plant's setpoint axes live in 3-D space (all of them in :data:`FRAME_AXES`).

    Parameters
    ----------
    axes : iterable of str
        The axes of a plant's setpoint mode.
    """
    axes = tuple(axes)
    return bool(axes) and all(a in FRAME_AXES for a in axes)


def parse_frame(text: str | Frame | None) -> Frame | None:
    """Parse ``--frame``.

    Parameters
    ----------
    text : str, Frame or None
        ``enu`` or ``ned`` (any case); None: not given.

    Raises
    ------
    SpecError
        For anything else.
    """
    if text is None or isinstance(text, Frame):
        return text
    try:
        return Frame(text.strip().lower())
    except ValueError:
        raise SpecError(f"unknown frame {text!r} (enu or ned)", where="--frame") from None


def default_frame(log_format: str, selectors: Iterable[str]) -> tuple[Frame, str]:
    """The frame of a log when ``--frame`` is not given, and why.

    A PX4 ULog is NED, and so is a folder of its ulog2csv CSVs; so is a log (MCAP, CSV) whose
    selectors name PX4 topics
    (``vehicle_*``, ``trajectory_setpoint``, ``sensor_gyro``, ... , also under
    ``/fmu/out/``); everything else is taken as ENU (ROS's convention).

    Parameters
    ----------
    log_format : str
        ``ulog``, ``mcap`` or ``csv``.
    selectors : iterable of str
        The ``-s``/``-m`` selectors.

    Returns
    -------
    tuple
        The frame and the reason, a few words for the outputs.
    """
    if str(log_format) == "ulog":
        return Frame.NED, "a PX4 ULog"
    if str(log_format) == "ulog-csv":
        return Frame.NED, "a PX4 ULog's ulog2csv CSVs"
    for sel in selectors:
        if _PX4_RE.search(sel):
            return Frame.NED, f"PX4 topic {sel!r}"
    return Frame.ENU, f"a {log_format} log without PX4 topics"


def resolve_frame(given: Frame | str | None, axes: Iterable[str], log_format: str,
                  selectors: Iterable[str], plant: str = "plant") -> tuple[Frame | None, str]:
    """The frame a job reads a log in: ``--frame`` if given, else :func:`default_frame`.

    Parameters
    ----------
    given : Frame, str or None
        ``--frame``; None: from the log.
    axes : iterable of str
        The plant's setpoint axes in the job's mode.
    log_format : str
        ``ulog``, ``mcap`` or ``csv``.
    selectors : iterable of str
        The ``-s``/``-m`` selectors.
    plant : str
        The plant's name, for the message.

    Returns
    -------
    tuple
        The frame (None for a plant whose axes have none: the helicopter's angle) and why.

    Raises
    ------
    SpecError
        If a frame is given for a plant without one, or is not a frame.
    """
    frame = parse_frame(given)
    axes = tuple(axes)
    if not axes:  # a plant that lives in the log's own frame (the rate twin)
        if frame is not None:
            raise SpecError(f"the {plant} lives in the log's own frame, where it was identified; "
                            "drop --frame", where="--frame")
        return None, f"the {plant} lives in the log's own frame"
    if not has_frame(axes):
        if frame is not None:
            raise SpecError(f"the {plant}'s setpoints ({', '.join(axes)}) have no frame; drop --frame",
                            where="--frame")
        return None, f"the {plant}'s axes have no frame"
    if frame is not None:
        return frame, "--frame"
    return default_frame(log_format, selectors)


def describe_frame(frame: Frame | None) -> str:
    """A few words naming a frame, for tables and titles.

    Parameters
    ----------
    frame : Frame or None
        The log's frame; None: a plant without one (the helicopter's single angle).
    """
    if frame is None:
        return "none (1-DOF)"
    if frame is Frame.NED:
        return "ned (PX4 NED world, FRD body; the model flies it turned half a turn about x: NWU/FLU)"
    return "enu (z up: ENU world, FLU body, the model's own)"


def model_fields(batch: SimBatch, setpoint_mode: str, frame: Frame | None) -> dict[str, str]:
    """What every output of a closed-loop job names besides its metrics: the model and the frame.

    Parameters
    ----------
    batch : SimBatch
        The simulated batch (its ``model``: the quadrotor's ``kinematics`` and ``setpoint_mode``).
    setpoint_mode : str
        The plant's setpoint mode (``""`` for a plant with one).
    frame : Frame or None
        The log's frame, in which every output is written (None: the plant has none).

    Returns
    -------
    dict
        ``setpoint_mode``, ``kinematics`` (``""`` for a plant without the option) and ``frame``
        (``enu``, ``ned`` or ``""``).
    """
    return {"setpoint_mode": batch.model.get("setpoint_mode", setpoint_mode),
            "kinematics": batch.model.get("kinematics", ""),
            "frame": frame.value if frame is not None else ""}


def batch_in_frame(batch: SimBatch, frame: Frame | None) -> SimBatch:
    """A batch's signals in the log's frame (the inverse of the conversion at the edge).

    Parameters
    ----------
    batch : SimBatch
        Signals in the model's frame.
    frame : Frame or None
        The log's frame; None: the batch as it is.
    """
    if frame is None or frame is Frame.ENU:
        return batch
    return replace(batch, signals=from_model(batch.signals, frame))
