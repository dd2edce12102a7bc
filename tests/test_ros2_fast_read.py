"""The fast read path of ROS 2 (CDR) messages gives what the general decoder gives, bit for bit.

``read_mcap_signals`` reads the selected fields of ROS 2 messages with a compiled field reader
(:func:`mcs_replay.io.decode.cdr_field_reader`), the messages of a chunk together
(:func:`mcs_replay.io.decode.cdr_bulk_values`); any message these cannot take goes through
mcap-ros2-support's decoder as before. Here every numeric field of every sample and real ROS 2 log
is read both ways and compared (times, values, notes, errors), beside synthetic logs built to hit
each corner: strings of several lengths (several layouts in one chunk), empty and short sequences,
nested arrays, NaN and zero quaternions, truncated and non-UTF-8 messages, big-endian data.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from mcs_replay.exceptions import McsReplayError
from mcs_replay.io import DEFAULT_READ, ReadOptions, TimeSource, mcap_reader
from mcs_replay.io.decode import cdr_bulk_values, cdr_field_reader
from mcs_replay.io.readers import log_info, numeric_fields, read_signals
from mcs_replay.signals import parse_signal_spec

from .conftest import REAL, SAMPLES

ROS2_LOGS = [SAMPLES / "joystick_session_ros2.mcap", *sorted((REAL / "mcap").glob("*.mcap"))]


def _read(path: Path, selectors: list[str], fast: bool, options: ReadOptions = DEFAULT_READ):
    """The signals, or the error's text, with the fast path on or off."""
    old = mcap_reader._FAST_CDR
    mcap_reader._FAST_CDR = fast
    try:
        log = read_signals(path, [parse_signal_spec(s) for s in selectors], options)
    except McsReplayError as e:
        return str(e)
    finally:
        mcap_reader._FAST_CDR = old
    return [(s.name, s.t_ns.tolist(), s.values.view(np.uint64).tolist()) for s in log.signals], log.notes


def _same(path: Path, selectors: list[str], options: ReadOptions = DEFAULT_READ) -> object:
    fast = _read(path, selectors, True, options)
    general = _read(path, selectors, False, options)
    assert fast == general
    return fast


def _cdr_fields(path: Path) -> list[str]:
    info = log_info(path)
    cdr = {c["topic"] for c in info["channels"] if c.get("message_encoding") == "cdr"}
    return [f for topic, fields in numeric_fields(info).items() if topic in cdr for f in fields]


@pytest.mark.parametrize("path", ROS2_LOGS, ids=lambda p: p.name)
def test_every_numeric_field_of_the_ros2_logs(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} not present")
    fields = _cdr_fields(path)
    if not fields:
        pytest.skip(f"{path.name}: no numeric ROS 2 field")
    for k in range(0, len(fields), 12):  # a few at a time: one failing path would fail the others
        _same(path, fields[k:k + 12])


def test_quaternions_and_header_time_of_the_sample() -> None:
    log = SAMPLES / "joystick_session_ros2.mcap"
    got = _same(log, ["roll(/pose.pose.orientation)", "yaw(/pose.pose.orientation)", "/joy.axes[1]",
                      "/pose.header.stamp.nanosec"])
    assert isinstance(got, tuple) and len(got[0][0][1]) == 6000
    _same(log, ["/joy.axes[0]", "pitch(/pose.pose.orientation)"],
          ReadOptions(time_source=TimeSource.HEADER))


def test_the_fast_path_is_taken() -> None:
    """Not a timing: the compiled reader is what reads the sample's messages (none decoded)."""
    calls = []
    log = SAMPLES / "joystick_session_ros2.mcap"
    orig = mcap_reader._Collector.message

    def counting(self, *a):  # type: ignore[no-untyped-def]
        calls.append(1)
        return orig(self, *a)

    mcap_reader._Collector.message = counting  # type: ignore[method-assign]
    try:
        read_signals(log, [parse_signal_spec(s) for s in ("/joy.axes[0]", "roll(/pose.pose.orientation)")])
    finally:
        mcap_reader._Collector.message = orig  # type: ignore[method-assign]
    assert len(calls) == 2  # the first message of each channel: the strict walk


# ---------------------------------------------------------------------------------------------
# synthetic logs

SCHEMA = """std_msgs/Header header
float64[] values
float32[3] fixed
uint8[] raw
bool flag
Item[] items
geometry_msgs/Quaternion orientation
int64 big
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: test_msgs/Item
string name
float64 value
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
"""


class _Cdr:
    """A little CDR writer (alignment relative to the byte after the 4-byte header)."""

    def __init__(self, little: bool = True):
        self.e = "<" if little else ">"
        self.b = bytearray(b"\x00\x01\x00\x00" if little else b"\x00\x00\x00\x00")

    def _align(self, n: int) -> None:
        while (len(self.b) - 4) % n:
            self.b.append(0)

    def put(self, code: str, v: object) -> None:
        size = struct.calcsize(code)
        self._align(size)
        self.b += struct.pack(self.e + code, v)

    def string(self, s: bytes) -> None:
        self.put("I", len(s) + 1)
        self.b += s + b"\0"


def _message(frame: bytes, values: list[float], raw: bytes, items: list[tuple[bytes, float]],
             q: tuple[float, float, float, float], *, little: bool = True, sec: int = 5,
             big: int = 7) -> bytes:
    w = _Cdr(little)
    w.put("i", sec)
    w.put("I", 100)
    w.string(frame)
    w.put("I", len(values))
    for v in values:
        w.put("d", v)
    for v in (0.5, -1.5, 3.25):
        w.put("f", v)
    w.put("I", len(raw))
    w.b += raw
    w.put("B", 1)
    w.put("I", len(items))
    for name, v in items:
        w.string(name)
        w.put("d", v)
    for v in q:
        w.put("d", v)
    w.put("q", big)
    return bytes(w.b)


def _log(path: Path, datas: list[bytes], chunk_size: int = 4096) -> Path:
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        w.start()
        sid = w.register_schema("test_msgs/msg/Thing", "ros2msg", SCHEMA.encode())
        cid = w.register_channel("/thing", "cdr", sid)
        for k, d in enumerate(datas):
            t = 1_000_000_000 + k * 10_000_000
            w.add_message(cid, log_time=t, data=d, publish_time=t, sequence=k)
        w.finish()
    return path


SELECTORS = ["/thing.values[1]", "/thing.fixed[2]", "/thing.raw[0]", "/thing.flag", "/thing.items[1].value",
             "roll(/thing.orientation)", "/thing.big", "/thing.header.stamp.sec"]
Q = (0.0, 0.0, 0.38268343236508984, 0.9238795325112867)


def _good(k: int) -> bytes:
    frame = b"base" * (k % 3)  # three layouts
    return _message(frame, [0.1 * k, -0.2 * k, 3.0], bytes([k % 256, 2]),
                    [(b"a", 1.0), (b"bb" * (k % 2), k / 7)], Q, sec=k, big=2 ** 62 + k)


def test_synthetic_layouts(tmp_path: Path) -> None:
    log = _log(tmp_path / "a.mcap", [_good(k) for k in range(300)])
    got = _same(log, SELECTORS)
    assert isinstance(got, tuple)
    values = np.array(got[0][0][2], dtype=np.uint64).view(np.float64)  # /thing.values[1]
    np.testing.assert_array_equal(values, -0.2 * np.arange(300))


@pytest.mark.parametrize("damage", ["truncated", "bad utf-8", "short sequence", "nan", "zero quaternion",
                                    "big-endian", "short raw", "huge length", "empty"])
@pytest.mark.parametrize("skip_bad", [False, True])
def test_synthetic_damage(tmp_path: Path, damage: str, skip_bad: bool) -> None:
    datas = [_good(k) for k in range(40)]
    k = 23
    if damage == "truncated":
        datas[k] = datas[k][: len(datas[k]) - 9]
    elif damage == "bad utf-8":
        datas[k] = _message(b"\xff\xfe", [1.0, 2.0], b"\x01", [(b"a", 1.0), (b"b", 2.0)], Q)
    elif damage == "short sequence":
        datas[k] = _message(b"x", [1.0], b"\x01", [(b"a", 1.0), (b"b", 2.0)], Q)
    elif damage == "nan":
        datas[k] = _message(b"x", [1.0, float("nan")], b"\x01", [(b"a", 1.0), (b"b", 2.0)], Q)
    elif damage == "zero quaternion":
        datas[k] = _message(b"x", [1.0, 2.0], b"\x01", [(b"a", 1.0), (b"b", 2.0)], (0.0, 0.0, 0.0, 0.0))
    elif damage == "big-endian":
        datas[k] = _message(b"xy", [1.0, 2.0], b"\x01", [(b"a", 1.0), (b"b", 2.0)], Q, little=False)
    elif damage == "short raw":
        datas[k] = _message(b"x", [1.0, 2.0], b"", [(b"a", 1.0), (b"b", 2.0)], Q)
    elif damage == "huge length":
        d = bytearray(datas[k])
        d[12:16] = struct.pack("<I", 10_000)  # the frame_id's length: past the end
        datas[k] = bytes(d)
    elif damage == "empty":
        datas[k] = b""
    log = _log(tmp_path / "d.mcap", datas, chunk_size=1500)
    options = ReadOptions(skip_bad=skip_bad)
    for sel in SELECTORS:
        _same(log, [sel], options)
    _same(log, SELECTORS, options)


def test_compiled_reader_holds_the_decoders_values() -> None:
    """Raw mode: the very objects (type and value) mcap-ros2-support's message holds."""
    from mcap_ros2.decoder import DecoderFactory

    class S:
        id, name, encoding, data = 1, "test_msgs/msg/Thing", "ros2msg", SCHEMA.encode()

    decode = DecoderFactory().decoder_for("cdr", S())
    paths = [("values", 1), ("fixed", 0), ("raw", 1), ("flag",), ("items", 1, "value"), ("orientation", "w"),
             ("big",), ("header", "stamp", "sec"), ("header", "stamp", "nanosec")]
    reader = cdr_field_reader(S.name, SCHEMA, paths)
    assert reader is not None
    for k in range(30):
        for little in (True, False):
            data = _message(b"f" * k, [1.0 / (k + 1), -k], bytes([k, 255 - k]), [(b"", 0.5), (b"q" * k, k)],
                            Q, little=little, sec=-k, big=-(2 ** 63) + k)
            msg = decode(data)
            want = []
            for p in paths:
                v = msg
                for a in p:
                    v = v[a] if type(a) is int else getattr(v, a)
                want.append(v)
            got = reader(data, 0, len(data))
            assert got == want and [type(x) for x in got] == [type(x) for x in want]
            padded = b"junk" + data + b"more"  # in place, inside a bigger buffer
            assert reader(padded, 4, 4 + len(data)) == want
    assert reader(b"\x00\x01", 0, 2) is None
    assert cdr_field_reader(S.name, SCHEMA, [("nope",)]) is None
    assert cdr_field_reader(S.name, SCHEMA, [("items",)]) is None  # an array, not a number
    assert cdr_field_reader(S.name, SCHEMA, [("values", -1)]) is None


def test_bulk_values_equal_the_reader() -> None:
    paths = [("values", 0), ("orientation", "x"), ("raw", 0), ("flag",), ("big",)]
    reader = cdr_field_reader("test_msgs/msg/Thing", SCHEMA, paths, numbers=range(len(paths)))
    assert reader is not None
    datas = [_good(k) for k in range(50)]
    datas[7] = _message(b"x", [float("inf")], b"\x01", [(b"a", 1.0)], Q)
    buf = b"".join(datas)
    ends = np.cumsum([len(d) for d in datas]).astype(np.int64)
    starts = ends - np.array([len(d) for d in datas], dtype=np.int64)
    ok, vals = cdr_bulk_values(reader, buf, starts, ends, references=8)  # 6 layouts
    assert not ok[7] and ok.sum() == 49
    for i in np.flatnonzero(ok):
        assert vals[i].tolist() == reader(buf, int(starts[i]), int(ends[i]))


def test_messages_of_a_channel_sharing_a_topic(tmp_path: Path) -> None:
    """Two channels on one topic: their messages interleave in file order, as before."""
    from mcap.writer import Writer

    path = tmp_path / "two.mcap"
    with path.open("wb") as f:
        w = Writer(f, chunk_size=2000)
        w.start()
        sid = w.register_schema("test_msgs/msg/Thing", "ros2msg", SCHEMA.encode())
        a = w.register_channel("/thing", "cdr", sid)
        b = w.register_channel("/thing", "cdr", sid)
        for k in range(60):
            t = 1_000_000_000 + (k // 2) * 10_000_000
            w.add_message(a if k % 2 else b, log_time=t, data=_good(k), publish_time=t, sequence=k)
        w.finish()
    _same(path, SELECTORS)


def test_raw_selector_readers_match_on_the_sample() -> None:
    """The compiled reader on every message of the sample, against the decoder, field by field."""
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    compiled: dict[str, tuple] = {}
    with (SAMPLES / "joystick_session_ros2.mcap").open("rb") as f:
        for schema, _channel, message in make_reader(f).iter_messages():
            if schema.name not in compiled:
                paths = ([("axes", i) for i in range(2)] + [("buttons", 0), ("header", "stamp", "sec")]
                         if schema.name.endswith("Joy") else
                         [("pose", "position", c) for c in "xyz"]
                         + [("pose", "orientation", c) for c in "xyzw"])
                compiled[schema.name] = (paths, cdr_field_reader(schema.name, schema.data.decode(), paths),
                                         factory.decoder_for("cdr", schema))
            paths, reader, decode = compiled[schema.name]
            msg = decode(message.data)
            want = []
            for p in paths:
                v = msg
                for a in p:
                    v = v[a] if type(a) is int else getattr(v, a)
                want.append(v)
            assert reader(message.data, 0, len(message.data)) == want


def test_same_size_other_layout(tmp_path: Path) -> None:
    """Messages of one size whose strings and sequences differ: their fields are elsewhere."""
    a = _message(b"a", [1.0, 2.0], b"\x01", [(b"n", 1.0)], Q)
    b = _message(b"abcdefghi", [3.0], b"\x02", [(b"n", 2.0)], Q)
    assert len(a) == len(b)
    log = _log(tmp_path / "s.mcap", [a if k % 3 else b for k in range(90)])
    got = _same(log, ["/thing.values[0]", "/thing.fixed[2]", "roll(/thing.orientation)", "/thing.raw[0]"])
    assert isinstance(got, tuple)
    assert set(np.array(got[0][0][2], dtype=np.uint64).view(np.float64).tolist()) == {1.0, 3.0}


FIXED = """uint8 a
float64 b
int16 c
float32 d
uint64[2] e
test_msgs/Pair[2] pairs
bool f
char g
int8 h
byte i
uint32 j
================================================================================
MSG: test_msgs/Pair
uint8 tag
float64 value
"""


def test_fixed_layout_alignment() -> None:
    """A message with no string or sequence: every offset a constant, CDR's padding included."""
    from mcap_ros2.decoder import DecoderFactory

    class S:
        id, name, encoding, data = 2, "test_msgs/msg/Fixed", "ros2msg", FIXED.encode()

    decode = DecoderFactory().decoder_for("cdr", S())
    paths = [("a",), ("b",), ("c",), ("d",), ("e", 1), ("pairs", 1, "tag"), ("pairs", 1, "value"), ("f",),
             ("g",), ("h",), ("i",), ("j",)]
    reader = cdr_field_reader(S.name, FIXED, paths)
    numbers = cdr_field_reader(S.name, FIXED, paths, numbers=range(len(paths)))
    assert reader is not None and numbers is not None
    for k in range(1, 20):
        w = _Cdr()
        w.put("B", k)
        w.put("d", k / 3)
        w.put("h", -k)
        w.put("f", k / 7)
        w.put("Q", 2 ** 64 - k)
        w.put("Q", k)
        for j in range(2):
            w.put("B", j + k)
            w.put("d", -k * j / 9)
        w.put("B", k % 2)
        w.put("b", -k)
        w.put("b", k)
        w.put("B", 200 + k)
        w.put("I", 7 * k)
        data = bytes(w.b)
        msg = decode(data)
        want = []
        for p in paths:
            v = msg
            for x in p:
                v = v[x] if type(x) is int else getattr(v, x)
            want.append(v)
        assert reader(data, 0, len(data)) == want
        assert numbers(data, 0, len(data)) == [float(x) for x in want]
        assert reader(data, 0, len(data) - 1) is None  # one byte short: the decoder raises too
        starts, ends = np.array([0], dtype=np.int64), np.array([len(data)], dtype=np.int64)
        ok, vals = cdr_bulk_values(numbers, data, starts, ends)
        assert ok[0] and vals[0].tolist() == [float(x) for x in want]


def test_every_conformance_layout(tmp_path: Path) -> None:
    """The conformance suite's files hold no ROS 2 channel (their 'example' channels have encoding 'a'):
    the ROS 2 messages go into every layout of its TenMessages files instead (chunked or not, each
    compression, indexes, repeated schemas and channels, statistics, summary offsets), with log
    times out of order, and read both ways."""
    from mcap.writer import CompressionType, IndexType

    from .logs import mcap_writer
    from .test_independent_reader import ORDER, layout_features

    comps = [CompressionType.NONE, CompressionType.ZSTD, CompressionType.LZ4]
    feats = layout_features()
    assert len(feats) > 20
    for i, fs in enumerate(feats):
        index = IndexType.NONE
        for tok, bit in (("chx", IndexType.CHUNK), ("mx", IndexType.MESSAGE), ("ax", IndexType.ATTACHMENT),
                         ("mdx", IndexType.METADATA)):
            if tok in fs:
                index |= bit
        path = tmp_path / f"v{i}.mcap"
        with mcap_writer(path, compression=comps[i % 3], use_chunking="ch" in fs, index_types=index,
                         repeat_channels="rch" in fs, repeat_schemas="rsh" in fs, use_statistics="st" in fs,
                         use_summary_offsets="sumoffsets" in fs, chunk_size=700) as w:
            sid = w.register_schema("test_msgs/msg/Thing", "ros2msg", SCHEMA.encode())
            cid = w.register_channel("/thing", "cdr", sid)
            for rep in range(6):
                for seq, k in enumerate(ORDER):
                    t = (rep * 10 + k) * 10_000_000
                    w.add_message(cid, t, _good(rep * 10 + k), t, rep * 10 + seq)
        got = _same(path, SELECTORS)
        assert isinstance(got, tuple) and any("order" in n for n in got[1]), fs
