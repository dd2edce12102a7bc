"""ROS 1 bags and rosbag2 (``.db3``, folder) read through rosbags, with the message paths of ROS 2 MCAP.

Synthetic bags written here with rosbags' writers (known values: quaternions, numpy arrays, header
stamps, a NaN) and PlotJuggler's real turtlesim recording (``tests/data/turtlesim_bags``, converted
from ``../shared/data/real/mcap/plotjuggler_turtlesim_example.mcap``, see its ORIGIN.md): ``info``,
``filter`` and ``replay`` of the bag, the ``.db3`` and the folder give the numbers the MCAP gives,
and ``-o OUT.mcap`` carries every bag message.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mcs_replay.exceptions import InputError, SelectorError
from mcs_replay.io import LogFormat, ReadOptions, TimeSource
from mcs_replay.io.readers import detect_format, log_info, read_signals
from mcs_replay.signals import parse_signal_spec

from .conftest import SHARED, assert_proc_one_line_error, requires_shared, run_cli

DATA = Path(__file__).resolve().parent / "data" / "turtlesim_bags"
BAG = DATA / "turtlesim.bag"
FOLDER = DATA / "turtlesim_db3"
DB3 = FOLDER / "turtlesim_db3.db3"
MCAP = SHARED / "data" / "real" / "mcap" / "plotjuggler_turtlesim_example.mcap"
BAGS = {"bag": BAG, "db3": DB3, "folder": FOLDER}

T0 = 1_700_000_000_000_000_000
N = 50


def read(path: Path, *selectors: str, **options):
    specs = [parse_signal_spec(s) for s in selectors]
    return read_signals(path, specs, ReadOptions(**options))


# --------------------------------------------------------------------------------------------------
# synthetic bags: known answers


def _quat(roll: float, yaw: float) -> tuple[float, float, float, float]:
    """w, x, y, z of a rotation by ``roll`` about x, then ``yaw`` about z (ZYX Euler roll, 0, yaw)."""
    cx, sx, cz, sz = math.cos(roll / 2), math.sin(roll / 2), math.cos(yaw / 2), math.sin(yaw / 2)
    return cz * cx, cz * sx, sz * sx, sz * cx


def _messages(store, ros1: bool):
    """(topic, msgtype, log time, message) of the synthetic bag, in time order."""
    t = store.types
    Time = t["builtin_interfaces/msg/Time"]
    Header = t["std_msgs/msg/Header"]
    Quaternion, Vector3 = t["geometry_msgs/msg/Quaternion"], t["geometry_msgs/msg/Vector3"]
    Imu, Joy = t["sensor_msgs/msg/Imu"], t["sensor_msgs/msg/Joy"]
    out = []
    for k in range(N):
        lt = T0 + k * 10_000_000
        stamp = lt - 2_000_000
        head = dict(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="imu")
        if ros1:
            head["seq"] = k
        w, x, y, z = _quat(0.2, 0.01 * k)
        cov = np.zeros(9)
        cov[4] = k
        imu = Imu(header=Header(**head), orientation=Quaternion(x=x, y=y, z=z, w=w),
                  orientation_covariance=cov.copy(),
                  angular_velocity=Vector3(x=math.nan if k == 7 else 1.0, y=0.0, z=0.5 * k),
                  angular_velocity_covariance=cov.copy(), linear_acceleration=Vector3(x=0.0, y=0.0, z=9.81),
                  linear_acceleration_covariance=cov.copy())
        out.append(("/imu", "sensor_msgs/msg/Imu", lt, imu))
        joy = Joy(header=Header(**head), axes=np.array([0.25 * k, -1.0], dtype=np.float32),
                  buttons=np.array([k % 2, 3], dtype=np.int32))
        out.append(("/joy", "sensor_msgs/msg/Joy", lt + 1, joy))
    return out


def write_ros1_bag(path: Path, compression: str | None = None) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    w = Writer(path)
    if compression is not None:
        w.set_compression(getattr(Writer.CompressionFormat, compression))
    with w:
        conns = {}
        for topic, msgtype, lt, msg in _messages(store, ros1=True):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], lt, store.serialize_ros1(msg, msgtype))
    return path


def write_rosbag2(path: Path) -> Path:
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9) as w:
        conns = {}
        for topic, msgtype, lt, msg in _messages(store, ros1=False):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], lt, store.serialize_cdr(msg, msgtype))
    return path


@pytest.fixture(scope="module", params=["ros1", "ros1-bz2", "ros1-lz4", "db3", "folder"])
def synthetic(request, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp(request.param)
    if request.param.startswith("ros1"):
        _, _, comp = request.param.partition("-")
        return write_ros1_bag(d / "synthetic.bag", comp.upper() or None)
    folder = write_rosbag2(d / "synthetic")
    if request.param == "folder":
        return folder
    return next(folder.glob("*.db3"))


def test_detected_by_magic_not_by_name(synthetic: Path, tmp_path: Path) -> None:
    assert detect_format(synthetic) is LogFormat.ROSBAG
    if synthetic.is_file():
        renamed = tmp_path / "log.data"
        renamed.write_bytes(synthetic.read_bytes())
        assert detect_format(renamed) is LogFormat.ROSBAG


def test_values_quaternions_arrays_and_header_time(synthetic: Path) -> None:
    got = read(synthetic, "/imu.angular_velocity.z", "roll(/imu.orientation)", "yaw(/imu.orientation)",
               "/imu.orientation_covariance[4]", "/joy.axes[0]", "/joy.buttons[0]", "/joy.buttons[1]")
    assert got.format is LogFormat.ROSBAG
    k = np.arange(N)
    t = T0 + k * 10_000_000
    wz, roll, yaw, cov, ax, b0, b1 = got.signals
    for s in (wz, roll, yaw, cov):
        np.testing.assert_array_equal(s.t_ns, t)
    np.testing.assert_array_equal(ax.t_ns, t + 1)
    np.testing.assert_array_equal(wz.values, 0.5 * k)
    np.testing.assert_allclose(roll.values, 0.2, atol=1e-12)
    np.testing.assert_allclose(yaw.values, 0.01 * k, atol=1e-12)
    np.testing.assert_array_equal(cov.values, k)
    np.testing.assert_array_equal(ax.values, (0.25 * k).astype(np.float32))
    np.testing.assert_array_equal(b0.values, k % 2)
    np.testing.assert_array_equal(b1.values, 3)
    assert (got.start_ns, got.end_ns) == (T0, T0 + (N - 1) * 10_000_000 + 1)
    header = read(synthetic, "/imu.angular_velocity.z", time_source=TimeSource.HEADER)
    np.testing.assert_array_equal(header.signals[0].t_ns, t - 2_000_000)


def test_bad_paths_and_non_finite_values(synthetic: Path) -> None:
    with pytest.raises(SelectorError, match=r"no field 'q'.*/imu.angular_velocity.z"):
        read(synthetic, "/imu.angular_velocity.q")
    with pytest.raises(SelectorError, match="is not a quaternion"):
        read(synthetic, "yaw(/imu.angular_velocity)")
    with pytest.raises(SelectorError, match="topics in the log: /imu, /joy"):
        read(synthetic, "/nope.x")
    with pytest.raises(InputError, match=r"message 7 on /imu.*is nan \(not finite\)"):
        read(synthetic, "/imu.angular_velocity.x")
    got = read(synthetic, "/imu.angular_velocity.x", skip_bad=True)
    assert len(got.signals[0]) == N - 1 and any("1 non-finite sample(s) dropped" in n for n in got.notes)


def test_info_lists_fields_arrays_and_quaternions(synthetic: Path) -> None:
    info = log_info(synthetic)
    assert info["format"] == "rosbag" and info["message_count"] == 2 * N
    ch = {c["topic"]: c for c in info["channels"]}
    assert ch["/imu"]["message_count"] == N and ch["/imu"]["median_rate_hz"] == pytest.approx(100)
    assert "/imu.orientation_covariance[8]" in ch["/imu"]["fields"]
    assert "/imu.header.stamp.sec" in ch["/imu"]["fields"]
    assert ch["/imu"]["quaternions"] == ["/imu.orientation"]
    assert {"/joy.axes[0]", "/joy.axes[1]", "/joy.buttons[1]"} <= set(ch["/joy"]["fields"])
    ros1 = synthetic.suffix == ".bag"
    assert ch["/imu"]["message_encoding"] == ("ros1" if ros1 else "cdr")
    assert ch["/imu"]["schema_name"] == ("sensor_msgs/Imu" if ros1 else "sensor_msgs/msg/Imu")


# --------------------------------------------------------------------------------------------------
# the real turtlesim recording: the same numbers as from the MCAP


def test_real_bags_read_every_message() -> None:
    for path in BAGS.values():
        got = read(path, "/turtle1/cmd_vel.angular.z", "/turtle1/pose.theta")
        cmd, theta = got.signals
        assert len(cmd) == 357 and len(theta) == 1344
        assert set(np.unique(cmd.values)) == {-2.0, 0.0, 2.0}  # keyboard teleop: steps of ±2 rad/s
        assert (got.end_ns - got.start_ns) / 1e9 == pytest.approx(21.489, abs=1e-3)


@requires_shared()
def test_real_bags_equal_the_mcap() -> None:
    sels = ("/turtle1/cmd_vel.angular.z", "/turtle1/cmd_vel.linear.x", "/turtle1/pose.theta",
            "/turtle2/pose.angular_velocity", "unwrap(/turtle1/pose.theta)")
    ref = read(MCAP, *sels)
    info = log_info(MCAP)
    keys = ("topic", "message_count", "first_log_time_ns", "last_log_time_ns", "median_rate_hz", "fields",
            "quaternions")
    for name, path in BAGS.items():
        got = read(path, *sels)
        assert (got.start_ns, got.end_ns) == (ref.start_ns, ref.end_ns), name
        for a, b in zip(got.signals, ref.signals, strict=True):
            np.testing.assert_array_equal(a.t_ns, b.t_ns)
            np.testing.assert_array_equal(a.values, b.values)
        bag = log_info(path)
        assert [{k: c[k] for k in keys} for c in bag["channels"]] == \
            [{k: c[k] for k in keys} for c in info["channels"]], name
        assert bag["pairs"] == info["pairs"], name
        assert (bag["message_count"], bag["duration_s"]) == (info["message_count"], info["duration_s"])


def test_cli_info_on_each_bag() -> None:
    for name, path in BAGS.items():
        proc = run_cli("info", str(path), check=True)
        head = proc.stdout.splitlines()[0]
        assert ("ROS 1 bag" if name == "bag" else "rosbag2") in head and "3253 messages" in head
        assert "/turtle1/cmd_vel.angular.z" in proc.stdout and "/turtle1/pose.angular_velocity" in proc.stdout
        data = json.loads(run_cli("info", str(path), "--json", check=True).stdout)
        pairs = {(p["setpoint"], p["state"]) for p in data["pairs"]}
        assert ("/turtle1/cmd_vel.angular.z", "/turtle1/pose.angular_velocity") in pairs


FILTER = ("-s", "w=/turtle1/cmd_vel.angular.z", "-m", "w=/turtle1/pose.angular_velocity",
          "-f", "mcs:ratio=0.06", "-f", "fd", "--rate", "62.5")
REPLAY = ("-s", "yaw_rate=/turtle1/cmd_vel.angular.z", "-m", "yaw_rate=/turtle1/pose.angular_velocity",
          "--plant", "quadrotor", "--mode", "rate")  # a turtle's yaw rate as a quadrotor's (ENU, z up)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory) -> dict[str, dict[str, Path]]:
    """filter and replay of the bag and the .db3 (and of the MCAP, if present): CSV, table and MCAP."""
    d = tmp_path_factory.mktemp("out")
    sources = {"bag": BAG, "db3": DB3}
    if MCAP.is_file():
        sources["mcap"] = MCAP
    out: dict[str, dict[str, Path]] = {}
    for name, path in sources.items():
        o = out[name] = {k: d / f"{name}.{k}" for k in ("csv", "f.mcap", "table.csv", "r.mcap")}
        run_cli("filter", str(path), *FILTER, "-o", str(o["csv"]), "-q", check=True)
        run_cli("filter", str(path), *FILTER, "-o", str(o["f.mcap"]), "-q", check=True)
        run_cli("replay", str(path), *REPLAY, "--table", str(o["table.csv"]), "-o", str(o["r.mcap"]), "-q",
                check=True)
    return out


def test_filter_and_replay_on_each_bag(outputs: dict) -> None:
    for name in ("bag", "db3"):
        frame = pd.read_csv(outputs[name]["csv"])
        assert len(frame) == 1040 and set(np.unique(frame["w"])) <= {-2.0, 0.0, 2.0}
        assert np.all(np.abs(frame["w/mcs/q"]) <= 2.0 + 1e-9)
        table = pd.read_csv(outputs[name]["table.csv"])
        assert set(table["run"]) >= {"mcs", "conventional", "recorded"}
        assert (table["axis"] == "yaw_rate").all() and (table["n_steps"] == 6).all()
        assert not table["diverged"].fillna(0).astype(bool).any()


@requires_shared()
def test_filter_and_replay_equal_the_mcap(outputs: dict) -> None:
    for name in ("bag", "db3"):
        assert outputs[name]["csv"].read_bytes() == outputs["mcap"]["csv"].read_bytes(), name
        pd.testing.assert_frame_equal(pd.read_csv(outputs[name]["table.csv"]),
                                      pd.read_csv(outputs["mcap"]["table.csv"]))


def _mcap(path: Path) -> tuple[dict, list]:
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(c.topic, m.log_time, m.publish_time, bytes(m.data)) for _, c, m in reader.iter_messages()]
    return summary, msgs


def test_out_mcap_of_a_ros1_bag_has_every_message_unchanged(outputs: dict) -> None:
    from rosbags.rosbag1 import Reader

    with Reader(BAG) as r:
        bag = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages()]
        defs = {c.topic: c.msgdef.data for c in r.connections}
    for kind, added in (("f.mcap", "/mcs_replay/w/mcs"), ("r.mcap", "/mcs_replay/sim/mcs/state")):
        summary, msgs = _mcap(outputs["bag"][kind])
        topics = {c.topic: c for c in summary.channels.values()}
        assert added in topics
        for topic, definition in defs.items():
            ch = topics[topic]
            schema = summary.schemas[ch.schema_id]
            assert (ch.message_encoding, schema.encoding) == ("ros1", "ros1msg")
            assert schema.data.decode() == definition
            assert schema.name in ("turtlesim/Pose", "geometry_msgs/Twist")
        mine = [(t, lt, data) for t, lt, pt, data in msgs if t in defs]
        assert len(mine) == len(bag) == 3253
        assert sorted(mine) == sorted(bag)  # topic, receive time and the serialized bytes, every one


def test_out_mcap_of_a_rosbag2_decodes_as_ros2(outputs: dict) -> None:
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    r = Sqlite3Reader(DB3)
    r.open()
    try:
        bag = [(c.topic, t, bytes(raw)) for c, t, raw in r.messages(r.connections)]
    finally:
        r.close()
    topics = {t for t, _, _ in bag}
    for kind in ("f.mcap", "r.mcap"):
        _, msgs = _mcap(outputs["db3"][kind])
        mine = [(t, lt, data) for t, lt, pt, data in msgs if t in topics]
        assert sorted(mine) == sorted(bag) and len(mine) == 3253
        factory = DecoderFactory()
        decoded: dict[str, list] = {}
        with outputs["db3"][kind].open("rb") as f:
            for schema, ch, m in make_reader(f).iter_messages(topics=sorted(topics)):
                assert (ch.message_encoding, schema.encoding) == ("cdr", "ros2msg")
                dec = factory.decoder_for(ch.message_encoding, schema)
                decoded.setdefault(ch.topic, []).append(dec(m.data))
        z = [msg.angular.z for msg in decoded["/turtle1/cmd_vel"]]
        assert len(z) == 357 and set(z) == {-2.0, 0.0, 2.0}
        assert len(decoded["/turtle1/pose"]) == 1344


def test_independent_reader_accepts_the_outputs(outputs: dict) -> None:
    from . import test_independent_reader as ind

    ind.require_ts_reader()
    paths = [outputs[name][kind] for name in ("bag", "db3") for kind in ("f.mcap", "r.mcap")]
    ts = ind.ts_read(paths)
    for p in paths:
        py = ind.assert_agree(p, ts[str(p)])
        assert sum(1 for m in py["messages"] if not m[0].startswith("/mcs_replay/")) == 3253


# --------------------------------------------------------------------------------------------------
# damage: one line naming the file


def test_damaged_bags_are_one_line_errors(tmp_path: Path) -> None:
    cases = {
        "truncated.bag": (BAG.read_bytes()[:100_000], "cannot read the bag"),
        "truncated.db3": (DB3.read_bytes()[:100_000], "cannot read the bag"),
        "text.bag": (b"hello", "not a ROS 1 bag"),
        "text.db3": (b"hello", "not a rosbag2 .db3"),
    }
    for name, (data, what) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        sel = ("-s", "/turtle1/cmd_vel.angular.z", "-f", "mcs", "-o", str(tmp_path / "x.csv"))
        for cmd in (("info", str(path)), ("filter", str(path), *sel)):
            line = assert_proc_one_line_error(run_cli(*cmd), what)
            assert str(path) in line or name in line
    with pytest.raises(InputError, match="cannot read the bag"):
        read(tmp_path / "truncated.bag", "/turtle1/cmd_vel.angular.z")


def _drop_definitions(db3: Path) -> None:
    """Make a rosbag2 .db3 look recorded before ROS 2 Iron: no message_definitions table."""
    import sqlite3

    with sqlite3.connect(db3) as c:
        c.execute("UPDATE schema SET schema_version = 3")
        c.execute("DROP TABLE message_definitions")
    c.close()


def test_a_rosbag2_without_definitions(tmp_path: Path) -> None:
    folder = write_rosbag2(tmp_path / "old")
    db3 = next(folder.glob("*.db3"))
    _drop_definitions(db3)
    got = read(db3, "/imu.angular_velocity.z", "yaw(/imu.orientation)")
    np.testing.assert_array_equal(got.signals[0].values, 0.5 * np.arange(N))
    np.testing.assert_allclose(got.signals[1].values, 0.01 * np.arange(N), atol=1e-12)
    assert any("stores no message definitions" in n and "latest ROS 2" in n for n in got.notes)
    turtle = tmp_path / "turtle.db3"
    turtle.write_bytes(DB3.read_bytes())
    _drop_definitions(turtle)
    line = assert_proc_one_line_error(run_cli("info", str(turtle)), "turtle.db3",
                                      "no definition of turtlesim/msg/Pose", "before ROS 2 Iron")
    assert "geometry_msgs" not in line  # a standard type is found in rosbags' store


def test_recover_reads_the_messages_before_a_damaged_chunk(tmp_path: Path) -> None:
    data = bytearray(BAG.read_bytes())
    at = data.find(b"op=\x02", 120_000)  # a message record's header, in the middle of the bag
    data[at - 40 : at + 40] = b"\xff" * 80
    bad = tmp_path / "damaged.bag"
    bad.write_bytes(bytes(data))
    cmd = ("filter", str(bad), "-s", "/turtle1/cmd_vel.angular.z", "-f", "mcs", "-o", str(tmp_path / "x.csv"))
    line = assert_proc_one_line_error(run_cli(*cmd), "damaged.bag", "the bag is damaged after message 1606",
                                      "--recover")
    assert "4294967295 bytes;" in line
    got = read(bad, "/turtle1/cmd_vel.angular.z", "/turtle1/pose.x", recover=True)
    whole = read(BAG, "/turtle1/cmd_vel.angular.z", "/turtle1/pose.x")
    for a, b in zip(got.signals, whole.signals, strict=True):
        assert 0 < len(a) < len(b)
        np.testing.assert_array_equal(a.values, b.values[: len(a)])
        np.testing.assert_array_equal(a.t_ns, b.t_ns[: len(a)])
    assert any(n.startswith("damaged bag (--recover): reading stopped after message 1606") for n in got.notes)
    info = log_info(bad, ReadOptions(recover=True))
    assert info["message_count"] == 1606 and "1606" in info["recovery"]["note"]


def test_a_folder_without_metadata_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "a.db3").write_bytes(DB3.read_bytes())
    with pytest.raises(InputError, match=r"is a directory.*a\.db3"):
        detect_format(tmp_path)
    assert detect_format(tmp_path / "a.db3") is LogFormat.ROSBAG
