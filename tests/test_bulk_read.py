"""The bulk read path gives what the record-by-record, message-by-message path gives, bit for bit.

With ``bulk=True`` :func:`~mcs_replay.io.mcap_records.iter_mcap` frames a chunk's records with a
compiled loop and hands its messages over as arrays; the MCAP reader matches a JSON channel's
messages to templates of their layout (:func:`~mcs_replay.io.decode.json_template`) and converts
their numbers in one call; the writer copies the input's records in batches. Here both ways are
compared on every sample, real and conformance MCAP (every numeric field), on damaged files
(truncated and with flipped bytes, with and without ``--recover``: the same events, errors and
notes) and on JSON messages built to hit each corner of the templates.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from mcs_replay.exceptions import McsReplayError
from mcs_replay.io import DEFAULT_READ, ReadOptions, mcap_reader, mcap_records
from mcs_replay.io.decode import decode_json, json_template
from mcs_replay.io.mcap_records import MSG, MSGS, Recovery, iter_mcap
from mcs_replay.io.mcap_writer import write_augmented_mcap
from mcs_replay.io.readers import log_info, numeric_fields, read_signals
from mcs_replay.signals import parse_signal_spec

from .conftest import CONFORMANCE, REAL, SAMPLES
from .logs import T0, json_mcap, mcap_writer
from .test_damage import make_log

MCAPS = [*sorted(SAMPLES.glob("*.mcap")), *sorted((REAL / "mcap").glob("*.mcap")),
         *sorted(CONFORMANCE.rglob("*.mcap"))]


@pytest.fixture(autouse=True)
def bulk_from_the_first_byte(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every chunk framed in bulk, however small the file."""
    monkeypatch.setattr(mcap_records, "_BULK_AFTER", 0)


def events(path: Path, bulk: bool, recover: bool) -> list:
    """Every event of ``iter_mcap`` with messages one by one, then the error or the recovery note."""
    out: list = []
    rec = Recovery() if recover else None
    try:
        for ev in iter_mcap(path, bulk=bulk, recover=rec):
            if ev[0] == MSG:
                out.append((ev[1], ev[2], bytes(ev[3][ev[4]:ev[5]])))
            elif ev[0] == MSGS:
                _, buf, ch, lt, offs = ev
                assert ch.shape == lt.shape and offs.shape == (ch.shape[0] + 1,) and ch.shape[0] > 0
                out += [(int(c), int(t), bytes(buf[offs[k]:offs[k + 1]]))
                        for k, (c, t) in enumerate(zip(ch.tolist(), lt.tolist(), strict=True))]
            else:
                out.append((repr(ev[1]), ev[2], ev[3]))
    except McsReplayError as e:
        out.append(str(e))
    if rec is not None:
        out.append(rec.note() if rec.damaged else "intact")
    return out


def read(path: Path, selectors: list[str], bulk: bool, options: ReadOptions = DEFAULT_READ) -> object:
    """The signals (times, value bits), notes, or the error's text, with the bulk path on or off."""
    old = mcap_reader._BULK_READ, mcap_reader._BULK_JSON
    mcap_reader._BULK_READ = mcap_reader._BULK_JSON = bulk
    try:
        log = read_signals(path, [parse_signal_spec(s) for s in selectors], options)
    except McsReplayError as e:
        return str(e)
    finally:
        mcap_reader._BULK_READ, mcap_reader._BULK_JSON = old
    return [(s.name, s.t_ns.tolist(), s.values.view(np.uint64).tolist()) for s in log.signals], log.notes


def same(path: Path, selectors: list[str], options: ReadOptions = DEFAULT_READ) -> object:
    fast = read(path, selectors, True, options)
    assert fast == read(path, selectors, False, options)
    return fast


def test_every_file_streams_the_same_events() -> None:
    assert len(MCAPS) > 416
    for path in MCAPS:
        for recover in (False, True):
            assert events(path, True, recover) == events(path, False, recover), path


def test_every_numeric_field_of_every_file() -> None:
    read_some = 0
    for path in MCAPS:
        try:
            fields = [f for fl in numeric_fields(log_info(path)).values() for f in fl]
        except McsReplayError:
            continue
        for f in fields:
            for options in (DEFAULT_READ, ReadOptions(skip_bad=True)):
                read_some += isinstance(same(path, [f], options), tuple)
        if fields:
            same(path, fields)
    assert read_some > 100


@pytest.mark.parametrize("variant", [("zstd", True), ("lz4", True), ("none", True), ("none", False)],
                         ids=lambda v: f"{v[0]}-{'chunked' if v[1] else 'plain'}")
def test_damaged_files(variant: tuple[str, bool], tmp_path: Path) -> None:
    """Truncated anywhere, a byte flipped anywhere: the same events, errors, recoveries and signals."""
    compression, chunked = variant
    good = make_log(tmp_path / "log.mcap", compression, chunked, n=120).read_bytes()
    bad = tmp_path / "bad.mcap"
    cases = [good[:k] for k in range(0, len(good), 151)]
    for k in range(0, len(good), 139):
        b = bytearray(good)
        b[k] ^= 0x5A
        cases.append(bytes(b))
    for data in cases:
        bad.write_bytes(data)
        for recover in (False, True):
            assert events(bad, True, recover) == events(bad, False, recover)
            same(bad, ["/joy.axes[0]", "/joy.axes[1]"], ReadOptions(recover=recover))


def test_a_chunk_with_a_message_past_its_end_is_read_record_by_record(tmp_path: Path) -> None:
    """A chunk whose records the compiled loop refuses goes the record-by-record way, which says why."""
    from mcap.records import Chunk

    rec = struct.pack("<BQHIQQ", 5, 22 + 4, 1, 0, T0, T0) + b"[1]\n"
    body = rec + struct.pack("<BQHIQQ", 5, 500, 1, 1, T0, T0) + b"[2]"  # claims more than there is
    path = tmp_path / "c.mcap"
    with mcap_writer(path) as w:
        s = w.register_schema("S", "jsonschema", b"{}")
        w.register_channel("/a", "json", s)
    data = bytearray(path.read_bytes())
    from mcap.data_stream import RecordBuilder

    rb = RecordBuilder()
    Chunk(compression="", data=body, message_start_time=T0, message_end_time=T0, uncompressed_crc=0,
          uncompressed_size=len(body)).write(rb)
    chunk = rb.end()
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    damaged = bytes(data[:header_end]) + chunk + bytes(data[header_end:])
    path.write_bytes(damaged)
    for recover in (False, True):
        got = events(path, True, recover)
        assert got == events(path, False, recover)
        assert any("corrupt record at byte 35 of the chunk" in str(x) for x in got)


# ---------------------------------------------------------------------------------------------
# JSON templates


def _log(path: Path, payloads: list[bytes], topic: str = "/s", times: list[int] | None = None) -> Path:
    times = times if times is not None else [T0 + k * 1_000_000 for k in range(len(payloads))]
    json_mcap(path, list(zip(times, payloads, strict=True)), topic=topic, chunk_size=4096)
    return path


def _floats(rng: np.random.Generator, n: int) -> list[float]:
    v = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    return [float(x) for x in v]


def test_template_values_are_the_decoders(tmp_path: Path) -> None:
    """Every kind of number token: the template's value is float() of what decode_json holds."""
    rng = np.random.default_rng(3)
    tokens = [json.dumps(x) for x in _floats(rng, 3000)]
    tokens += [str(int(x)) for x in rng.integers(-(1 << 62), 1 << 62, 500)]
    tokens += ["0", "-0", "-0.0", "0.0", "1E5", "1e+5", "1e-5", "-1E-400", "1e400", "-1e400", "1" * 400,
               "123456789012345678901", "9007199254740993", "2.2250738585072011e-308", "4.9e-324",
               "0.1000000000000000055511151231257827021181583404541015625000000001", "17976931348623159e292"]
    payloads = [f'{{"a": {t}, "b": [1, {t}], "c": "x"}}'.encode() for t in tokens]
    tpl = json_template(payloads[0], [("a",), ("b", 1)])
    assert tpl is not None
    buf = b"".join(payloads)
    ends = np.cumsum([len(p) for p in payloads])
    starts = ends - [len(p) for p in payloads]
    ok, vals = tpl.values(buf, starts, ends)
    for k, p in enumerate(payloads):
        msg = decode_json(p)
        try:
            want = float(msg["a"])
        except OverflowError:
            want = None
        if want is None or not np.isfinite(want):
            assert not ok[k], p
            continue
        assert ok[k], p
        assert vals[k, 0].tobytes() == np.float64(want).tobytes() == vals[k, 1].tobytes(), p
    assert vals[tokens.index("-0"), 0].tobytes() == np.float64(0.0).tobytes()  # the integer -0 is 0
    assert vals[tokens.index("-0.0"), 0].tobytes() == np.float64(-0.0).tobytes()


def test_what_does_not_fit_a_template() -> None:
    ref = b'{"a": 1.5, "s": "x", "b": [2, 3]}'
    tpl = json_template(ref, [("a",), ("b", 0)])
    assert tpl is not None
    others = [b'{"a": 1.5, "s": "y", "b": [2, 3]}', b'{"a": 1.5, "s": "x", "b": [2, 3]} ',
              b'{"a": 1.5 , "s": "x", "b": [2, 3]}', b'{"a": 1., "s": "x", "b": [2, 3]}',
              b'{"a": 01, "s": "x", "b": [2, 3]}', b'{"a": 1e, "s": "x", "b": [2, 3]}',
              b'{"a": true, "s": "x", "b": [2, 3]}', b'{"a": NaN, "s": "x", "b": [2, 3]}',
              b'{"a": -, "s": "x", "b": [2, 3]}', b'{"a": 1.5, "s": "x", "b": [2, 3]', b'',
              b'{"a": .5, "s": "x", "b": [2, 3]}', b'{"a": +1, "s": "x", "b": [2, 3]}',
              b'{"a": 1.5, "s": "x", "b": [2, 3, 4]}', b'{"a": 1.5e+, "s": "x", "b": [2, 3]}']
    buf = b"".join(others)
    ends = np.cumsum([len(p) for p in others])
    ok, _ = tpl.values(buf, ends - [len(p) for p in others], ends)
    assert not ok.any()
    for path in ([("s",)], [("a", 0)], [("b",)], [("z",)], [("b", 5)]):  # not a number token: no template
        assert json_template(ref, path) is None
    assert json_template(b'{"a": true}', [("a",)]) is None
    assert json_template(b'{"a": 1} x', [("a",)]) is None
    assert json_template(b'\xff', [("a",)]) is None
    dup = json_template(b'{"a": 1, "a": 2}', [("a",)])  # the last of duplicate keys, as decode_json
    assert dup is not None and dup.holes.tolist() == [1]
    assert json_template(b" 7 ", [()]) is not None


def test_json_corners_read_the_same(tmp_path: Path) -> None:
    """Layouts that change (more than the templates kept), bad messages among good ones, unsorted times."""
    rng = np.random.default_rng(11)
    xs = _floats(rng, 4000)
    payloads = []
    for k, x in enumerate(xs):
        kind = k % 50
        if kind < 30:
            p = json.dumps({"roll": x, "pitch": k, "f": "base"})
        elif kind < 40:
            p = json.dumps({"roll": x, "pitch": -k, "f": f"frame{k % 7}"})  # seven layouts
        elif kind == 40:
            p = '{"roll": NaN, "pitch": 1, "f": "base"}'
        elif kind == 41:
            p = '{"roll": 1e999, "pitch": 1, "f": "base"}'
        elif kind == 42:
            p = '{"roll": null, "pitch": 1, "f": "base"}'
        elif kind == 43:
            p = '{"roll": true, "pitch": 1, "f": "base"}'
        elif kind == 44:
            p = '{"roll": -0, "pitch": ' + "9" * 400 + ', "f": "base"}'
        elif kind == 45:
            p = '  {"roll": 2, "pitch": 1, "roll": 3.25, "f": "base"}'
        elif kind == 46:
            p = '{"roll": 1.0E+2, "pitch": 1, "f": "b\\u00e9\\"se"}'
        else:
            p = json.dumps({"roll": x, "pitch": k, "f": "base"}, indent=1)
        payloads.append(p.encode())
    times = [T0 + k * 1_000_000 for k in range(len(payloads))]
    times[100], times[101] = times[101], times[100]  # out of order
    path = _log(tmp_path / "c.mcap", payloads, times=times)
    for options in (ReadOptions(skip_bad=True), DEFAULT_READ):
        same(path, ["/s.roll", "/s.pitch"], options)
    same(path, ["/s.pitch"])
    same(path, ["/s.roll"], ReadOptions(skip_bad=True))
    ok = _log(tmp_path / "ok.mcap", [p for k, p in enumerate(payloads) if k % 50 < 40])
    got = same(ok, ["r=/s.roll", "p=/s.pitch"])
    assert isinstance(got, tuple) and len(got[0][0][1]) == 3200


def test_messages_that_would_fool_a_concatenation(tmp_path: Path) -> None:
    """Messages that are not one JSON value each: the errors of the message-by-message path."""
    base = [json.dumps({"a": float(k)}).encode() for k in range(300)]
    for bad in ([b'{"a": 1}, {"a": 2}'], [b'[{"a": 1}', b'{"a": 2}]'], [b'{"a": 1}{"a": 2}'], [b"\xff"]):
        path = _log(tmp_path / "f.mcap", base[:150] + bad + base[150:])
        got = same(path, ["/s.a"])
        assert isinstance(got, str)


def test_two_channels_on_one_topic_keep_file_order(tmp_path: Path) -> None:
    path = tmp_path / "two.mcap"
    with mcap_writer(path, chunk_size=2048) as w:
        s = w.register_schema("S", "jsonschema", b"{}")
        c1 = w.register_channel("/s", "json", s)
        c2 = w.register_channel("/s", "json", s)
        for k in range(2000):
            t = T0 + (k * 7919 % 2000) * 1000
            w.add_message(c1 if k % 3 else c2, t, json.dumps({"a": k * 0.5}).encode(), t, k)
    got = same(path, ["/s.a"])
    assert isinstance(got, tuple) and "order" in " ".join(got[1])


def test_a_big_file_goes_the_bulk_way(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With the default threshold, the chunks of a file past 256 KiB are batches and its JSON is templated."""
    monkeypatch.setattr(mcap_records, "_BULK_AFTER", 1 << 18)
    rng = np.random.default_rng(5)
    path = _log(tmp_path / "big.mcap", [json.dumps({"roll": x}).encode() for x in _floats(rng, 20000)])
    kinds = {ev[0] for ev in iter_mcap(path, bulk=True)}
    assert MSGS in kinds
    calls = []
    real = mcap_reader._Collector._json_batch

    def spy(self, feed, buf, lts, starts, ends):
        calls.append(lts.shape[0])
        return real(self, feed, buf, lts, starts, ends)

    monkeypatch.setattr(mcap_reader._Collector, "_json_batch", spy)
    same(path, ["/s.roll"])
    assert sum(calls) > 15000


# ---------------------------------------------------------------------------------------------
# the writer's copy of the input


@pytest.mark.parametrize("chunk_size", [1, 1 << 20])
def test_the_writer_copies_batches_as_records(tmp_path: Path, chunk_size: int,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """The bulk writer fed with batches writes the bytes of the message-by-message writer."""
    from mcs_replay.io import mcap_writer as mw

    from .test_bulk_mcap import _channels

    monkeypatch.setattr(mw, "_BULK_INPUT_BYTES", 3000)  # batches split in pieces
    rng = np.random.default_rng(9)
    inputs = [SAMPLES / "joystick_session.mcap", SAMPLES / "joystick_session_ros2.mcap",
              *sorted((CONFORMANCE / "TenMessages").glob("*.mcap"))[:40]]
    for inp in inputs:
        stats = log_info(inp)
        lo = int(stats.get("start_ns") or T0)
        chans = _channels(rng, [lo + np.arange(-5, 400, dtype=np.int64) * 3_000_000])
        outs = []
        for bulk in (False, True):
            out = tmp_path / f"{bulk}.mcap"
            write_augmented_mcap(out, chans, input_path=inp, command_line=["t"], version="0", bulk=bulk,
                                 chunk_size=chunk_size)
            outs.append(out.read_bytes())
        assert outs[0] == outs[1], inp
