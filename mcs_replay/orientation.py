"""Angles out of orientation fields: roll, pitch and yaw of unit quaternions, and unwrapping.

A selector can be wrapped in a transform -- ``roll(SEL)``, ``pitch(SEL)``,
``yaw(SEL)`` for a quaternion field, ``unwrap(SEL)`` for an angle that wraps
at ±π (see :mod:`mcs_replay.signals`). Readers hand this module the raw
samples -- an (n, 4) array of quaternions in **w, x, y, z** order, or an (n,)
array of angles -- and get back one angle per sample.

Convention: Hamilton quaternions rotating body to world; the angles are the
aerospace (Tait-Bryan) Z-Y-X sequence -- yaw about z, then pitch about the new
y, then roll about the new x -- as in PX4's ``matrix::Eulerf`` and ROS's
``tf2::Matrix3x3::getRPY``. Yaw is always unwrapped (a step of more than π
between samples becomes the equivalent step of less than π) so that a wrap at
±π never turns into a spike of q̇; roll stays in [-π, π] and pitch in
[-π/2, π/2], as the sequence defines them.

Which order each format stores: PX4 ULog ``q[0..3]`` is w, x, y, z; ROS 2
``geometry_msgs/msg/Quaternion`` and Foxglove's ``Quaternion`` have named
fields x, y, z, w (read by name); a JSON array of four numbers is taken as
w, x, y, z; in a CSV, ``roll(qw,qx,qy,qz)`` names four columns in that order.

PX4 writes an all-zero quaternion, (0, 0, 0, 0), for one that is not valid (``q_d`` when no attitude
setpoint is in use, an estimator before it converged). It is no rotation, so it has no angle: the readers
treat it like a NaN (:func:`invalid_quaternions`) -- an error naming the message and suggesting
``--skip-bad``, or, with ``--skip-bad``, a dropped sample counted in a note.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from enum import StrEnum
from typing import Any

import numpy as np

from .exceptions import SelectorError

__all__ = ["INVALID_QUATERNION_HINT", "Transform", "apply_transform", "euler_to_quaternion",
           "invalid_quaternions", "quaternion_from_value", "quaternion_to_euler"]

INVALID_QUATERNION_HINT = ("PX4 writes all zeros for a quaternion that is not valid; --skip-bad drops such "
                           "samples")
"""What the readers add to the error on a quaternion of zero norm."""


class Transform(StrEnum):
    """What is done to a selected field before it becomes a signal."""

    ROLL = "roll"
    PITCH = "pitch"
    YAW = "yaw"
    UNWRAP = "unwrap"

    @property
    def takes_quaternion(self) -> bool:
        """Whether the transform reads a quaternion (four numbers) rather than one number."""
        return self is not Transform.UNWRAP


_NAMED = ("w", "x", "y", "z")


def quaternion_from_value(value: Any) -> tuple[float, float, float, float]:
    """Read one decoded field as a quaternion ``(w, x, y, z)``.

    Parameters
    ----------
    value : mapping, object or sequence
        A mapping or object with numeric ``x``, ``y``, ``z``, ``w`` (ROS 2,
        protobuf, JSON objects), or a sequence of four numbers in w, x, y, z order.

    Raises
    ------
    SelectorError
        If the value is not a quaternion: not four numbers, or no x, y, z, w fields.
    """
    if isinstance(value, Mapping):
        parts = [value.get(k) for k in _NAMED]
    elif isinstance(value, (str, bytes)):
        parts = []
    elif isinstance(value, Sequence) or (isinstance(value, np.ndarray) and value.ndim == 1):
        parts = list(value)
        if len(parts) != 4:
            raise SelectorError(f"a quaternion must be four numbers, this field has {len(parts)} "
                                "element(s)")
    elif all(hasattr(value, k) for k in _NAMED):
        parts = [getattr(value, k) for k in _NAMED]
    else:
        parts = []
    if len(parts) != 4 or not all(_is_number(p) for p in parts):
        raise SelectorError(f"a quaternion must be four numbers (w, x, y, z) or have numeric fields "
                            f"x, y, z, w; got {_short(value)}")
    w, x, y, z = (float(p) for p in parts)
    return w, x, y, z


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def invalid_quaternions(q: np.ndarray) -> np.ndarray:
    """Which quaternions are no rotation: a non-finite component, or zero norm (PX4's all-zero "invalid").

    Parameters
    ----------
    q : numpy.ndarray
        Shape (n, 4), w, x, y, z.

    Returns
    -------
    numpy.ndarray
        Shape (n,), bool: True where the quaternion has no angle (the readers' ``--skip-bad`` drops these).
    """
    q = np.asarray(q, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.sqrt(np.einsum("ij,ij->i", q, q))
    return ~(np.isfinite(q).all(axis=1) & (norm > 1e-9))


def euler_to_quaternion(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Convert Z-Y-X Euler angles (yaw, then pitch, then roll) to unit quaternions, body to world.

    The inverse of :func:`quaternion_to_euler` within its ranges.

    Parameters
    ----------
    roll, pitch, yaw : numpy.ndarray
        Shape (n,), rad.

    Returns
    -------
    numpy.ndarray
        Shape (n, 4): w, x, y, z.
    """
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.column_stack((cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy))


def quaternion_to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convert quaternions to Z-Y-X Euler angles.

    Parameters
    ----------
    q : numpy.ndarray
        Shape (n, 4), w, x, y, z; normalised here (any non-zero norm is accepted).

    Returns
    -------
    roll, pitch, yaw : numpy.ndarray
        Each shape (n,), rad; roll and yaw in [-π, π], pitch in [-π/2, π/2] (yaw not unwrapped).

    Raises
    ------
    SelectorError
        If a quaternion has zero or non-finite norm.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"quaternions must have shape (n, 4), got {q.shape}")
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))
    bad = ~(np.isfinite(norm) & (norm > 1e-9))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        hint = f" ({INVALID_QUATERNION_HINT})" if norm[i] == 0 else ""
        raise SelectorError(f"quaternion {i} has norm {norm[i]:g}: not a rotation{hint}", where=f"sample {i}")
    w, x, y, z = (q / norm[:, None]).T
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def apply_transform(transform: Transform, raw: np.ndarray) -> np.ndarray:
    """Turn a field's raw samples into the angle the transform names.

    Parameters
    ----------
    transform : Transform
        ``roll``, ``pitch`` or ``yaw`` of quaternions, or ``unwrap`` of an angle.
    raw : numpy.ndarray
        Shape (n, 4), w, x, y, z, for the quaternion transforms; shape (n,), rad, for ``unwrap``.

    Returns
    -------
    numpy.ndarray
        Shape (n,), float64, rad; yaw and ``unwrap`` are continuous across ±π.
    """
    raw = np.asarray(raw, dtype=np.float64)
    if transform is Transform.UNWRAP:
        if raw.ndim != 1:
            raise ValueError(f"unwrap takes shape (n,), got {raw.shape}")
        return _unwrap(raw)
    if raw.shape[0] == 0:
        return np.zeros(0)
    roll, pitch, yaw = quaternion_to_euler(raw)
    if transform is Transform.ROLL:
        return roll
    if transform is Transform.PITCH:
        return pitch
    return _unwrap(yaw)


def _unwrap(a: np.ndarray) -> np.ndarray:
    """Unwrap at ±π, leaving non-finite samples (and the step across them) alone."""
    out = a.copy()
    ok = np.isfinite(a)
    if ok.sum() > 1:
        out[ok] = np.unwrap(a[ok])
    return out
