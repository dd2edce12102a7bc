"""Orientation: roll/pitch/yaw of quaternions against SciPy, yaw unwrapping, the selector syntax."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mcs_replay.exceptions import SelectorError
from mcs_replay.io import ReadOptions
from mcs_replay.io.csv_reader import read_csv_signals
from mcs_replay.orientation import Transform, apply_transform, quaternion_from_value, quaternion_to_euler
from mcs_replay.signals import parse_signal_spec

from .conftest import ACSL_CSV


def test_euler_matches_scipy_zyx_on_random_rotations():
    rng = np.random.default_rng(7)
    rot = Rotation.random(500, random_state=rng)
    xyzw = rot.as_quat()
    wxyz = np.column_stack([xyzw[:, 3], xyzw[:, :3]]) * rng.uniform(0.5, 2.0, (500, 1))  # any norm
    roll, pitch, yaw = quaternion_to_euler(wxyz)
    ref = rot.as_euler("ZYX")  # yaw, pitch, roll (intrinsic z-y'-x'')
    np.testing.assert_allclose(yaw, ref[:, 0], atol=1e-9)
    np.testing.assert_allclose(pitch, ref[:, 1], atol=1e-9)
    np.testing.assert_allclose(roll, ref[:, 2], atol=1e-9)


def test_single_axis_rotations():
    a = 0.3
    about = {"x": (np.cos(a / 2), np.sin(a / 2), 0, 0), "y": (np.cos(a / 2), 0, np.sin(a / 2), 0),
             "z": (np.cos(a / 2), 0, 0, np.sin(a / 2))}
    for axis, q in about.items():
        r, p, y = (float(v[0]) for v in quaternion_to_euler(np.array([q])))
        assert (r, p, y) == pytest.approx({"x": (a, 0, 0), "y": (0, a, 0), "z": (0, 0, a)}[axis], abs=1e-12)


def test_yaw_is_unwrapped_so_a_turn_has_no_spike():
    yaw = np.linspace(0, 6 * np.pi, 2001)  # three full turns
    q = np.column_stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)])
    out = apply_transform(Transform.YAW, q)
    np.testing.assert_allclose(out, yaw, atol=1e-9)
    assert np.max(np.abs(np.diff(out))) < 0.01


def test_unwrap_leaves_non_finite_samples_in_place():
    a = np.array([3.0, -3.1, np.nan, -3.0, 3.1])
    out = apply_transform(Transform.UNWRAP, a)
    assert np.isnan(out[2])
    assert np.all(np.abs(np.diff(out[[0, 1, 3, 4]])) < 0.5)


@pytest.mark.parametrize("value", [
    {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    [1.0, 0.0, 0.0, 0.0],
    np.array([1.0, 0.0, 0.0, 0.0]),
])
def test_quaternion_values_of_each_shape(value):
    assert quaternion_from_value(value) == (1.0, 0.0, 0.0, 0.0)


def test_quaternion_from_an_object_with_fields():
    class Q:
        x, y, z, w = 0.0, 0.0, 1.0, 0.0

    assert quaternion_from_value(Q()) == (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("value", [[1.0, 0.0, 0.0], {"x": 1, "y": 2}, "wxyz", 1.0, [1, 2, "3", 4],
                                   [True, 0, 0, 0]])
def test_not_a_quaternion_is_a_selector_error(value):
    with pytest.raises(SelectorError, match="quaternion"):
        quaternion_from_value(value)


def test_zero_quaternion_is_named():
    with pytest.raises(SelectorError, match="quaternion 1 has norm 0"):
        quaternion_to_euler(np.array([[1.0, 0, 0, 0], [0.0, 0, 0, 0]]))


@pytest.mark.parametrize(("text", "transform", "selector", "name", "scale"), [
    ("yaw(/vehicle_attitude.q)", Transform.YAW, "/vehicle_attitude.q", "yaw_vehicle_attitude_q", 1.0),
    ("r=roll( /pose.pose.orientation )*2", Transform.ROLL, "/pose.pose.orientation", "r", 2.0),
    ("pitch(qw,qx,qy,qz)", Transform.PITCH, "qw,qx,qy,qz", "pitch_qw_qx_qy_qz", 1.0),
    ("unwrap(Yaw [rad])", Transform.UNWRAP, "Yaw [rad]", "unwrap_Yaw_rad", 1.0),
    ("/joy.axes[1]", None, "/joy.axes[1]", "joy_axes_1", 1.0),
])
def test_transform_syntax(text, transform, selector, name, scale):
    s = parse_signal_spec(text)
    assert (s.transform, s.selector, s.name, s.scale) == (transform, selector, name, scale)


@pytest.mark.parametrize("text", ["yaw()", "yaw(/a.q", "roll(/a.q) extra"])
def test_malformed_transforms(text):
    with pytest.raises(SelectorError):
        parse_signal_spec(text)


def test_csv_quaternion_columns_and_errors(tmp_path):
    yaw = np.linspace(-1, 3, 50) * 1.5  # crosses +π
    p = tmp_path / "q.csv"
    rows = ["t,qw,qx,qy,qz"] + [f"{i * 0.01},{float(np.cos(a / 2))!r},0,0,{float(np.sin(a / 2))!r}"
                                for i, a in enumerate(yaw)]
    p.write_text("\n".join(rows) + "\n")
    log = read_csv_signals(p, [parse_signal_spec("yaw(qw,qx,qy,qz)")])
    np.testing.assert_allclose(log.signals[0].values, yaw, atol=1e-12)
    with pytest.raises(SelectorError, match="four quaternion columns"):
        read_csv_signals(p, [parse_signal_spec("yaw(qw)")])
    with pytest.raises(SelectorError, match="no column 'qq'"):
        read_csv_signals(p, [parse_signal_spec("yaw(qw,qx,qy,qq)")])


def test_real_csv_yaw_that_wraps_is_unwrapped():
    path = ACSL_CSV
    raw = read_csv_signals(path, [parse_signal_spec("Yaw [rad]")],
                           ReadOptions(time_column="Current time [s]")).signals[0]
    out = read_csv_signals(path, [parse_signal_spec("unwrap(Yaw [rad])")],
                           ReadOptions(time_column="Current time [s]")).signals[0]
    assert np.max(np.abs(np.diff(raw.values))) > np.pi  # the log does wrap
    assert np.max(np.abs(np.diff(out.values))) < 0.5
    wrapped = np.angle(np.exp(1j * out.values))
    np.testing.assert_allclose(wrapped, np.angle(np.exp(1j * raw.values)), atol=1e-12)


def test_euler_to_quaternion_inverts_quaternion_to_euler() -> None:
    from mcs_replay.orientation import euler_to_quaternion

    rng = np.random.default_rng(5)
    roll, yaw = rng.uniform(-3.1, 3.1, (2, 200))
    pitch = rng.uniform(-1.5, 1.5, 200)
    q = euler_to_quaternion(roll, pitch, yaw)
    assert np.allclose(np.einsum("ij,ij->i", q, q), 1.0, atol=1e-12)
    back = quaternion_to_euler(q)
    assert np.allclose(back, (roll, pitch, yaw), atol=1e-9)
    # a 90° yaw: (cos 45°, 0, 0, sin 45°)
    assert np.allclose(euler_to_quaternion(np.zeros(1), np.zeros(1), np.full(1, np.pi / 2)),
                       [[np.sqrt(0.5), 0, 0, np.sqrt(0.5)]], atol=1e-15)
