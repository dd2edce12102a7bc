"""Frames (issue 13 item 4): a PX4 (NED/FRD) log is flown z-up in the model and written back in NED."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mcs_replay.exceptions import SpecError
from mcs_replay.frames import (
    Frame,
    default_frame,
    frame_sign,
    from_model,
    has_frame,
    parse_frame,
    resolve_frame,
    to_model,
)
from mcs_replay.io import ReadOptions
from mcs_replay.jobs.replay import ReplayJob, run_replay_job
from mcs_replay.signals import parse_signal_spec
from mcs_replay.ticks import Window

from .conftest import SAMPLES

EVENTS = SAMPLES / "px4_takeoff_sitl.ulg"  # = ../shared's sample_px4_events.ulg (PX4/pyulog, BSD-3)
"""A real PX4 flight (takeoff to 2.2 m): vehicle_local_position_setpoint.z vs vehicle_local_position.z."""


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_the_map_is_the_half_turn_about_x_for_positions_angles_and_rates():
    """Derived, not assumed: R = Rx(pi) applied to the world and to the body."""
    rng = np.random.default_rng(1)
    r = _rx(np.pi)
    for _ in range(20):
        phi, theta, psi = rng.uniform(-1.2, 1.2, 3)
        pos, omega = rng.normal(size=3), rng.normal(size=3)
        ned = {"x": pos[0], "y": pos[1], "z": pos[2], "roll": phi, "pitch": theta, "yaw": psi,
               "roll_rate": omega[0], "pitch_rate": omega[1], "yaw_rate": omega[2]}
        m = to_model({k: np.array(v) for k, v in ned.items()}, Frame.NED)
        np.testing.assert_allclose([m["x"], m["y"], m["z"]], r @ pos, atol=1e-15)
        np.testing.assert_allclose([m["roll_rate"], m["pitch_rate"], m["yaw_rate"]], r @ omega, atol=1e-15)
        rot_ned = _rz(psi) @ _ry(theta) @ _rx(phi)  # body FRD -> world NED
        rot_model = _rz(m["yaw"]) @ _ry(m["pitch"]) @ _rx(m["roll"])
        np.testing.assert_allclose(rot_model, r @ rot_ned @ r.T, atol=1e-12)
        back = from_model(m, Frame.NED)
        assert all(back[k] == ned[k] for k in ned)


def test_signs_of_batch_signals_and_enu_is_identity():
    assert [frame_sign(n, Frame.NED) for n in ("z_meas", "ref_z", "vy", "u3", "u1", "omega2", "x")] == \
        [-1, -1, -1, -1, 1, 1, 1]
    v = {"z": np.ones(3)}
    assert to_model(v, Frame.ENU)["z"] is v["z"]


def test_default_frame_from_the_format_and_px4_topic_names():
    assert default_frame("ulog", ["x"])[0] is Frame.NED
    assert default_frame("mcap", ["/fmu/out/vehicle_rates_setpoint.roll"])[0] is Frame.NED
    assert default_frame("csv", ["vehicle_local_position.z"])[0] is Frame.NED
    assert default_frame("mcap", ["roll(/fmu/out/vehicle_attitude.q)"])[0] is Frame.NED
    assert default_frame("mcap", ["/joy.axes[0]", "/attitude.roll"])[0] is Frame.ENU
    assert default_frame("csv", ["Roll reference [rad]"])[0] is Frame.ENU
    assert parse_frame("NED") is Frame.NED and parse_frame(None) is None
    with pytest.raises(SpecError, match="enu or ned"):
        parse_frame("nwu")
    assert has_frame(("x", "y", "z", "yaw")) and not has_frame(("angle",))
    with pytest.raises(SpecError, match="no frame"):
        resolve_frame("ned", ("angle",), "csv", (), "helicopter")
    assert resolve_frame(None, ("angle",), "ulog", (), "helicopter")[0] is None


def test_px4_takeoff_is_tracked_up_in_the_model_and_written_back_in_ned(tmp_path):
    out, table = tmp_path / "r.mcap", tmp_path / "r.csv"
    job = ReplayJob(log=EVENTS, plant="quadrotor",
                    setpoints=[parse_signal_spec("z=vehicle_local_position_setpoint.z")],
                    measured=[parse_signal_spec("z=vehicle_local_position.z")], runs=["mcs"],
                    read=ReadOptions(skip_bad=True), window=Window(end_s=23.0), out=out, table=table)
    rep = run_replay_job(job)
    assert rep.frame is Frame.NED and rep.frame_reason == "a PX4 ULog"
    sp = rep.setpoints["z"]
    assert sp.max() == pytest.approx(2.19, abs=0.02)  # the log's -2.19 m (up) is +2.19 m in the model
    z = rep.batch.signals["z"][0]
    assert z.max() == pytest.approx(sp.max(), abs=0.1) and z.min() > -0.1  # flown up, not underground
    assert rep.measured["z"].max() == pytest.approx(2.14, abs=0.05)  # the recorded climb, up too
    # the outputs: written back in NED and saying so
    from .logs import data_records

    recs = data_records(out)
    topics = {c.id: c for c in recs["Channel"]}
    cid = next(i for i, c in topics.items() if c.topic == "/mcs_replay/sim/mcs/state")
    z_out = np.array([json.loads(m.data)["z"] for m in recs["Message"] if m.channel_id == cid])
    np.testing.assert_array_equal(z_out, -z)
    assert topics[cid].metadata["frame"] == "ned" and topics[cid].metadata["kinematics"] == "exact"
    meta = {m.name: m.metadata for m in recs["Metadata"]}
    assert meta["mcs_replay.metrics"]["frame"] == "ned"
    assert meta["mcs_replay.metrics"]["setpoint_mode"] == "position"
    assert meta["mcs_replay"]["frame"] == "ned"
    import pandas as pd

    t = pd.read_csv(table)
    assert set(t["frame"]) == {"ned"} and set(t["kinematics"]) == {"exact"}


def test_frame_is_taken_from_the_flag_and_the_enu_sample_is_unchanged():
    joy = SAMPLES / "joystick_session.mcap"
    base = ReplayJob(log=joy, setpoints=[parse_signal_spec("roll=/joy.axes[0]*0.5")], plant="quadrotor",
                     setpoint_mode="attitude", runs=["mcs"], window=Window(end_s=2.0))
    enu = run_replay_job(base)
    ned = run_replay_job(ReplayJob(**{**vars(base), "frame": Frame.NED}))
    assert enu.frame is Frame.ENU and ned.frame is Frame.NED and ned.frame_reason == "--frame"
    # roll keeps its sign under the half turn; the response is the same
    np.testing.assert_array_equal(enu.batch.signals["roll"], ned.batch.signals["roll"])
    assert enu.rows[0]["frame"] == "enu" and ned.rows[0]["frame"] == "ned"


def test_sweep_and_tune_fly_the_px4_takeoff_in_the_models_frame_as_replay_does(tmp_path):
    from mcs_replay.jobs.sweep import SweepJob, run_sweep_job
    from mcs_replay.jobs.tune import TuneJob, run_tune_job

    sp = [parse_signal_spec("z=vehicle_local_position_setpoint.z")]
    ms = [parse_signal_spec("z=vehicle_local_position.z")]
    common = {"setpoints": sp, "measured": ms, "plant": "quadrotor", "read": ReadOptions(skip_bad=True),
              "window": Window(end_s=23.0)}
    rep = run_replay_job(ReplayJob(log=EVENTS, runs=["mcs:ratio=0.06"], **common))
    sw = run_sweep_job(SweepJob(logs=[EVENTS], grids=["mcs:ratio=0.06"], kinematics="paper",
                                rrd=tmp_path / "s.rrd", baseline="none", **common))
    assert sw.logs[0]["frame"] == "ned" and sw.logs[0]["frame_reason"] == "a PX4 ULog"
    (row,) = sw.rows
    assert (row["frame"], row["kinematics"], row["setpoint_mode"]) == ("ned", "paper", "position")
    exact = run_sweep_job(SweepJob(logs=[EVENTS], grids=["mcs:ratio=0.06"], **common))
    assert exact.rows[0]["kinematics"] == "exact"
    assert exact.rows[0]["iae"] == pytest.approx(next(r for r in rep.rows if r["run"] == "mcs")["iae"],
                                                 rel=1e-12)  # the same conversion as replay's
    tr = run_tune_job(TuneJob(logs=[EVENTS], params=["kp_z"], budget=2, particles=2, **common))
    assert tr.model == {"setpoint_mode": "position", "kinematics": "exact", "frame": "ned"}
    assert tr.per_log[0]["frame"] == "ned"
    assert tr.to_json()["frame"] == "ned"
