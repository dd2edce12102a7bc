"""The bulk MCAP output path writes the very bytes of the message-by-message reference path.

``write_augmented_mcap(..., bulk=True)`` (the default) builds the tick records from arrays, merges them
with the input's messages in batches and frames them into chunks in bulk, compressing in a thread;
``bulk=False`` is the plain reference that takes one message at a time. Every case here writes both and
compares the files byte for byte: layouts with several feeds on their own ticks (ties, repeated times),
NaN as null, repeated values (formatted once per run in bulk), tiny chunks, every compression, an MCAP
input (the samples and the conformance suite), and the sources of a ULog and a ROS bag.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mcs_replay.io import mcap_writer
from mcs_replay.io.mcap_writer import AddedChannel, write_augmented_mcap

from .conftest import CONFORMANCE, SAMPLES

SCHEMA = b'{"type": "object"}'
T0 = 1_700_000_000_000_000_000


def _both(tmp_path: Path, channels: list[AddedChannel], **kw: object) -> tuple[bytes, int]:
    """Write with the bulk and the reference path; return the bytes (asserted equal) and the count."""
    outs = []
    for bulk in (False, True):
        out = tmp_path / f"{'bulk' if bulk else 'ref'}.mcap"
        kwargs = dict(kw)
        make = kwargs.pop("source_factory", None)
        if make is not None:  # a source's messages are consumed once: one fresh set per write
            kwargs["source_channels"], kwargs["extra_records"] = make()
        n = write_augmented_mcap(out, channels, command_line=["test"], version="0", bulk=bulk,
                                 **kwargs)  # type: ignore[arg-type]
        outs.append((out.read_bytes(), n))
    assert outs[0][1] == outs[1][1]
    assert outs[0][0] == outs[1][0], "the bulk path wrote other bytes than the reference path"
    return outs[1]


def _values(rng: np.random.Generator, n: int) -> np.ndarray:
    """Steps held for a while (repeated bits), noise, exact specials: -0.0, 0.0, 1e21, tiny, huge."""
    held = np.repeat(rng.uniform(-2, 2, n // 7 + 1), 7)[:n]
    noisy = rng.standard_normal(n) * 10.0 ** rng.integers(-30, 30, n)
    v = np.where(rng.random(n) < 0.5, held, noisy)
    specials = [0.0, -0.0, -0.0, 0.1, 100.0, 1e21, 1e-7, 5e-324, 1.7976931348623157e308, 2 / 3]
    v[: len(specials)] = specials[: min(n, len(specials))]
    return v


def _channels(rng: np.random.Generator, feeds: list[np.ndarray], *, nan: bool = False) -> list[AddedChannel]:
    out = []
    shared = {len(t): _values(rng, len(t)) for t in feeds}  # one array in several channels
    for k, t in enumerate(feeds):
        for j in range(1 + k % 3):
            fields = ("a", "b", "c")[: 1 + (k + j) % 3]
            arrays = [shared[len(t)] if i == 0 else _values(rng, len(t)) for i in range(len(fields))]
            if nan and len(t) > 5:
                arrays[-1] = arrays[-1].copy()
                arrays[-1][[1, 4]] = [np.nan, np.inf]
            out.append(AddedChannel(f"/added/{k}/{j}", f"test.V{len(fields)}", SCHEMA, t, fields,
                                    tuple(arrays), {"k": str(k)}, nullable=True))
    return out


@pytest.fixture
def small_pieces(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pieces and batches of a few records, so that every boundary case comes up on small inputs."""
    monkeypatch.setattr(mcap_writer, "_BULK_TICKS", 7)
    monkeypatch.setattr(mcap_writer, "_BULK_INPUT", 5)
    monkeypatch.setattr(mcap_writer, "_IN_FLIGHT", 2)
    monkeypatch.setattr(mcap_writer, "_BULK_INPUT_BYTES", 300)
    monkeypatch.setattr(mcap_writer, "_BULK_RECORDS", 10)  # a feed of 3 channels: 3 ticks a piece


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
@pytest.mark.parametrize("chunk_size", [1, 700, 1 << 20])
def test_feeds_without_input(tmp_path: Path, compression: str, chunk_size: int, small_pieces: None) -> None:
    rng = np.random.default_rng(chunk_size)
    a = T0 + np.arange(60, dtype=np.int64) * 5_000_000
    b = T0 + 2_500_000 + np.arange(25, dtype=np.int64) * 10_000_000  # ties with a every other tick
    c = np.sort(T0 + rng.integers(0, 400_000_000, 40)).astype(np.int64)
    c[5:9] = c[5]  # repeated times within a feed
    d = a.copy()  # the same ticks as a (one feed), another array object
    _data, n = _both(tmp_path, _channels(rng, [a, b, c, d], nan=True), input_path=None,
                     compression=compression, chunk_size=chunk_size)
    assert n > 0


def test_one_big_feed_default_sizes(tmp_path: Path) -> None:
    """The real sizes: 40 000 ticks, 8 channels (several pieces of ticks, chunks of 1 MiB)."""
    rng = np.random.default_rng(3)
    t = T0 + np.arange(40_000, dtype=np.int64) * 5_000_000
    chans = _channels(rng, [t] * 6)
    _data, n = _both(tmp_path, chans, input_path=None)
    assert n == 40_000 * len(chans)


def test_empty_and_single_tick_channels(tmp_path: Path, small_pieces: None) -> None:
    rng = np.random.default_rng(5)
    empty = np.zeros(0, dtype=np.int64)
    one = np.array([T0], dtype=np.int64)
    _both(tmp_path, _channels(rng, [empty, one, one + 1]), input_path=None)


@pytest.mark.parametrize("sample", ["joystick_session.mcap", "joystick_session_ros2.mcap",
                                    "attitude_session_protobuf.mcap"])
@pytest.mark.parametrize("pieces", ["small", "default"])
def test_mcap_input_merged_like_the_reference(tmp_path: Path, sample: str, pieces: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    if pieces == "small":
        monkeypatch.setattr(mcap_writer, "_BULK_TICKS", 11)
        monkeypatch.setattr(mcap_writer, "_BULK_INPUT", 13)
        monkeypatch.setattr(mcap_writer, "_BULK_INPUT_BYTES", 2000)
    from mcap.reader import make_reader

    inp = SAMPLES / sample
    with inp.open("rb") as f:
        stats = make_reader(f).get_summary().statistics
    lo, hi = stats.message_start_time, stats.message_end_time
    rng = np.random.default_rng(7)
    fast = np.arange(lo - 50_000_000, hi + 50_000_000, 4_000_000, dtype=np.int64)  # before, among, after
    slow = np.arange(lo + 1, hi, 30_000_000, dtype=np.int64)
    sparse = np.array([lo, lo, hi], dtype=np.int64)  # at an input message's time exactly
    _data, n = _both(tmp_path, _channels(rng, [fast, slow, sparse]), input_path=inp, chunk_size=50_000)
    assert n > stats.message_count


def test_every_conformance_file(tmp_path: Path, small_pieces: None) -> None:
    rng = np.random.default_rng(9)
    chans = _channels(rng, [np.arange(0, 13, dtype=np.int64), np.arange(1, 12, 3, dtype=np.int64)])
    files = sorted(CONFORMANCE.rglob("*.mcap"))
    assert len(files) > 100
    for inp in files:
        for chunk_size in (1, 1 << 20):
            _both(tmp_path, chans, input_path=inp, chunk_size=chunk_size)


def test_ulog_source_channels(tmp_path: Path, small_pieces: None) -> None:
    from mcs_replay.io.ulog_mcap import ulog_source

    log = SAMPLES / "px4_manual_flight.ulg"
    rng = np.random.default_rng(11)
    first, _ = ulog_source(log)
    t = np.arange(0, 7_000_000_000, 20_000_000, dtype=np.int64)
    assert first
    _both(tmp_path, _channels(rng, [t, t[::3] + 1]), input_path=None,
          source_factory=lambda: ulog_source(log), chunk_size=30_000)


def test_rosbag_source_channels(tmp_path: Path) -> None:
    from mcs_replay.io.rosbag_reader import bag_source

    bag = SAMPLES / "turtlesim.bag"
    rng = np.random.default_rng(13)
    chans, _ = bag_source(bag)
    assert chans
    t = np.linspace(0, 2e18, 500).astype(np.int64)
    _both(tmp_path, _channels(rng, [t]), input_path=None, source_factory=lambda: bag_source(bag))


def test_negative_tick_times_are_refused(tmp_path: Path) -> None:
    from mcs_replay.exceptions import OutputError

    t = np.array([-5, 0, 5], dtype=np.int64)
    c = AddedChannel("/added/n", "test.V", SCHEMA, t, ("v",), (np.zeros(3),))
    with pytest.raises(OutputError, match="MCAP log times are >= 0"):
        write_augmented_mcap(tmp_path / "o.mcap", [c], input_path=None, command_line=[], version="0")


def test_run_text_is_the_plain_text() -> None:
    """The run-deduplicated formatting gives, element by element, Arrow's text of every value."""
    import pyarrow as pa
    import pyarrow.compute as pc

    rng = np.random.default_rng(17)
    for nullable in (False, True):
        v = _values(rng, 5000)
        v[[10, 11, 12, 40]] = [np.nan, np.nan, np.inf, -np.inf]
        if not nullable:
            v = np.where(np.isfinite(v), v, 0.0)
        got = mcap_writer._run_text(pa, pc, v, nullable).to_pylist()
        want = mcap_writer._arrow_text(pa, pc, v, nullable).to_pylist()
        assert got == want
        assert got[1] == "-0.0" and got[2] == "-0.0" and got[0] == "0"


def test_the_typescript_reader_agrees_with_every_bulk_output(tmp_path: Path) -> None:
    """@mcap/core (streaming and indexed) reads what the bulk path writes, as the Python side does."""
    from .test_independent_reader import assert_agree, require_ts_reader, ts_read

    require_ts_reader()
    from mcs_replay.io.rosbag_reader import bag_source
    from mcs_replay.io.ulog_mcap import ulog_source

    rng = np.random.default_rng(21)
    t = T0 + np.arange(3000, dtype=np.int64) * 5_000_000
    chans = _channels(rng, [t, t[::4] + 7, np.sort(t[rng.integers(0, 3000, 200)])], nan=True)
    outs = []
    for name, kw in {
        "no_input": {"input_path": None},
        "mcap_input": {"input_path": SAMPLES / "joystick_session.mcap", "chunk_size": 100_000},
        "ros2_input": {"input_path": SAMPLES / "joystick_session_ros2.mcap", "compression": "lz4"},
        "ulog": {"input_path": None, "source": lambda: ulog_source(SAMPLES / "px4_manual_flight.ulg")},
        "bag": {"input_path": None, "source": lambda: bag_source(SAMPLES / "turtlesim.bag")},
    }.items():
        out = tmp_path / f"{name}.mcap"
        make = kw.pop("source", None)
        if make is not None:
            kw["source_channels"], kw["extra_records"] = make()  # type: ignore[operator]
        write_augmented_mcap(out, chans, command_line=["test"], version="0", **kw)  # type: ignore[arg-type]
        outs.append(out)
    ts = ts_read(outs)
    for out in outs:
        assert_agree(out, ts[str(out)])
