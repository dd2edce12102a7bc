"""Read MCAP (JSON, ROS 2 CDR, protobuf): selected signals out of messages, and a description of the log.

One streaming pass per call. Top-level records come from
:class:`mcap.stream_reader.StreamReader` (``validate_crcs=True``, ``emit_chunks=True``,
record size limited by the file's size); chunks are decompressed, CRC-checked
and split here (:func:`iter_mcap`), so that messages on channels nobody asked
for cost one ``struct.unpack_from`` and are never turned into objects. (The
seeking ``make_reader(...).iter_messages()`` of mcap 1.6 fails with a bare
``KeyError`` on about a quarter of the conformance files; the stream reader
reads them all.) Every problem with the file becomes an :class:`InputError`
naming the file and the byte offset or message.
"""

from __future__ import annotations

import contextlib
import gc
import math
import operator
import struct
import zlib
from array import array
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, McsReplayError, SelectorError
from ..orientation import apply_transform, quaternion_from_value
from ..signals import Signal, SignalSpec
from . import LogFormat, LogSignals, TimeSource
from .decode import (
    ChannelDecoder,
    Decoders,
    UndecodableChannel,
    decode_json,
    header_stamp_ns,
    is_json_constant,
    one_line,
)
from .message_path import (
    Accessor,
    extract,
    field_names,
    format_message_path,
    matching_topics,
    numeric_hint,
    numeric_paths,
    orientation_paths,
    parse_accessors,
    parse_message_path,
    type_name,
)

__all__ = ["MSG", "RECORD", "iter_mcap", "mcap_info", "read_mcap_signals"]

MSG = 0
"""Event kind of :func:`iter_mcap`: a message."""
RECORD = 1
"""Event kind of :func:`iter_mcap`: any other record."""

_HDR = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time: bytes 9..23 of a message record
_MSG_RECORD_HEAD = struct.Struct("<BQHIQQ")
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05
MESSAGE_DATA_OFFSET = 31
"""Where a message's data starts inside its record (opcode, length, channel, sequence, two times)."""

_INT64_MAX = (1 << 63) - 1
_INT64_MIN = -(1 << 63)
_NO_TIME = 1 << 64  # above every uint64 log time
_MISSING = object()
_MAX_CHUNK = 4 << 30  # uncompressed bytes of one chunk (mcap's own default record size limit)
_INFO_DECODE = 20
_INFO_MAX_ARRAY = 16


@contextlib.contextmanager
def paused_gc() -> Iterator[None]:
    """Pause the cyclic garbage collector for a streaming loop; restore its state after.

    The loops here allocate a few short-lived tuples per message and keep no
    cycles; the collector's periodic passes over them cost a third of a write.
    Reference counting still frees everything as usual.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _corrupt_errors() -> tuple[type[BaseException], ...]:
    from mcap.exceptions import McapError

    errors: list[type[BaseException]] = [McapError, struct.error, UnicodeDecodeError, ValueError,
                                         KeyError, IndexError, OverflowError, MemoryError, EOFError]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - zstandard ships with mcap
        pass
    return tuple(errors)


def _decompress(chunk: Any, offset: int, source: str) -> bytes:
    """Return a chunk's records, decompressed and checked against its CRC."""
    where = f"chunk at byte {offset}"
    comp = chunk.compression
    if comp and chunk.uncompressed_size > _MAX_CHUNK:
        raise InputError(f"the chunk claims {chunk.uncompressed_size} bytes uncompressed, more than the "
                         f"{_MAX_CHUNK >> 30} GiB this reader accepts (corrupt?)", source=source, where=where)
    try:
        if comp == "":
            data = chunk.data
        elif comp == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                           max_output_size=chunk.uncompressed_size)
        elif comp == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        else:
            raise InputError(f"unsupported chunk compression {comp!r}", source=source, where=where)
    except McsReplayError:
        raise
    except Exception as e:  # decompressors raise their own types (ZstdError, RuntimeError, ...)
        raise InputError(f"cannot decompress the {comp} chunk: {e}", source=source, where=where) from None
    if len(data) != chunk.uncompressed_size:
        raise InputError(f"the chunk decompresses to {len(data)} bytes, its header says "
                         f"{chunk.uncompressed_size} (corrupt)", source=source, where=where)
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise InputError(f"CRC mismatch: the chunk's data has CRC {crc:#010x}, its header says "
                             f"{chunk.uncompressed_crc:#010x} (corrupt)", source=source, where=where)
    return data


def _read_inner(cls: Any, data: bytes, start: int, end: int) -> Any:
    from mcap.data_stream import ReadDataStream

    return cls.read(ReadDataStream(BytesIO(data[start + 9 : end])))


def _skimming_reader(f: Any, size: int) -> Any:
    """A StreamReader that does not parse top-level MessageIndex records.

    Nothing here uses them (writers rebuild them), and parsing their entries one
    ``read8`` at a time costs as much as reading the messages. Their bytes still
    pass through the reader's stream, so the data section CRC is still checked.
    """
    from mcap.opcode import Opcode
    from mcap.stream_reader import StreamReader

    class _Skimming(StreamReader):
        def _read_record(self, opcode: int, length: int) -> Any:
            if opcode == Opcode.MESSAGE_INDEX and hasattr(self, "_stream"):
                self._stream.read(length)
                return None
            return super()._read_record(opcode, length)

    return _Skimming(f, emit_chunks=True, validate_crcs=True, record_size_limit=max(size, 64))


def _top_level_error(e: BaseException, *, start: int, first: bool, footer_seen: bool, size: int,
                     at_eof: bool, source: str) -> InputError:
    """Turn what StreamReader raised into an InputError naming the byte offset."""
    from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
    from mcap.stream_reader import CRCValidationError

    if isinstance(e, RecordLengthLimitExceeded):
        msg = (f"the record at byte {start} claims an impossible length ({e}); the file has {size} bytes "
               "(corrupt or truncated)")
    elif isinstance(e, CRCValidationError):
        msg = (f"data section CRC mismatch (expected {e.expected:#010x}, computed {e.actual:#010x}) at the "
               f"DataEnd record at byte {start} (corrupt)")
    elif first and size < 8:
        msg = ("the file is empty (0 bytes)" if size == 0
               else f"the file has only {size} bytes: not an MCAP file")
    elif isinstance(e, InvalidMagic):
        msg = ("not an MCAP file (bad magic bytes at byte 0)" if first
               else f"the file does not end with the MCAP magic (bad magic bytes at byte {start})")
    elif isinstance(e, EndOfFile) or at_eof:
        if footer_seen:
            msg = f"the file ends at byte {size} before its closing magic (truncated)"
        elif start >= size:
            msg = f"the file ends at byte {size} without a Footer record (truncated)"
        else:
            msg = f"the file ends at byte {size} inside the record that starts at byte {start} (truncated)"
    else:
        msg = f"corrupt record at byte {start}: {type(e).__name__}: {e}"
    return InputError(msg, source=source)


def iter_mcap(path: Path, *, source: str | None = None) -> Iterator[tuple]:
    """Stream every record of an MCAP file, chunks opened, in file order.

    Parameters
    ----------
    path : Path
        The MCAP file.
    source : str, optional
        How to name the file in errors (default ``str(path)``).

    Yields
    ------
    tuple
        ``(MSG, channel_id, log_time, buf, start, end)`` for a message: its whole
        record (opcode, length, fields, data) is ``buf[start:end]`` and its data
        ``buf[start + MESSAGE_DATA_OFFSET:end]``; or ``(RECORD, record, offset, in_summary)``
        for any other record (an ``mcap.records`` object: Header, Schema, Channel,
        Attachment, Metadata, DataEnd, summary records, Footer). A Chunk record is
        yielded first, then its contents (messages, schemas, channels). ``offset`` is the byte
        offset of the record (of its chunk, for records inside a chunk);
        ``in_summary`` is True after the DataEnd record. Top-level MessageIndex
        records are skipped (not parsed, not yielded).

    Raises
    ------
    InputError
        If the file cannot be opened, is not MCAP, is truncated, or is corrupt
        (bad magic, impossible record length, CRC mismatch, undecodable chunk);
        the message names the byte offset.
    """
    from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import CRCValidationError

    path = Path(path)
    src = str(path) if source is None else source
    corrupt = _corrupt_errors()
    try:
        f = path.open("rb")
        size = path.stat().st_size
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=src) from None
    hdr_unpack = _HDR.unpack_from
    msg_unpack = _MSG_HEAD.unpack_from
    pack_msg = _MSG_RECORD_HEAD.pack
    with f:
        records = iter(_skimming_reader(f, size).records)
        start = 8  # the first record follows the magic
        first = True
        in_summary = False
        footer_seen = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (RecordLengthLimitExceeded, CRCValidationError, InvalidMagic, EndOfFile, *corrupt) as e:
                raise _top_level_error(e, start=start, first=first, footer_seen=footer_seen, size=size,
                                       at_eof=f.tell() >= size, source=src) from None
            first = False
            offset, start = start, f.tell()
            if type(record) is Chunk:
                yield (RECORD, record, offset, in_summary)
                data = _decompress(record, offset, src)
                n = len(data)
                pos = 0
                try:
                    while pos < n:
                        op, length = hdr_unpack(data, pos)
                        end = pos + 9 + length
                        if end > n:
                            raise struct.error(f"record at {pos} runs past the chunk's end")
                        if op == _OP_MESSAGE:
                            if length < 22:
                                raise struct.error(f"message record at {pos} is too short")
                            ch, _seq, lt = msg_unpack(data, pos + 9)
                            yield (MSG, ch, lt, data, pos, end)
                        elif op == _OP_SCHEMA:
                            yield (RECORD, _read_inner(Schema, data, pos, end), offset, in_summary)
                        elif op == _OP_CHANNEL:
                            yield (RECORD, _read_inner(Channel, data, pos, end), offset, in_summary)
                        pos = end
                except corrupt as e:
                    raise InputError(f"corrupt record at byte {pos} of the chunk's uncompressed data: "
                                     f"{type(e).__name__}: {e}", source=src,
                                     where=f"chunk at byte {offset}") from None
            elif type(record) is Message:
                m = record
                buf = pack_msg(_OP_MESSAGE, 22 + len(m.data), m.channel_id, m.sequence, m.log_time,
                               m.publish_time) + m.data
                yield (MSG, m.channel_id, m.log_time, buf, 0, len(buf))
            else:
                if type(record) is DataEnd:
                    in_summary = True
                elif type(record) is Footer:
                    footer_seen = True
                    in_summary = True
                yield (RECORD, record, offset, in_summary)


# ---------------------------------------------------------------------------------------------
# decoded values


def _describe(value: Any) -> str:
    if is_json_constant(value):
        return f"{value!r} (not a JSON number)"
    if value is None:
        return "null"
    if isinstance(value, str):
        s = value if len(value) <= 40 else value[:37] + "..."
        return f"a string {s!r}"
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return f"an array of {len(value)}"
    if isinstance(value, float):
        return f"{value!r} (not finite)"
    if isinstance(value, int):
        s = str(value)
        return f"the integer {s if len(s) <= 40 else s[:37] + '...'} (beyond float64)"
    if isinstance(value, bytes | bytearray):
        return f"an array of {len(value)} bytes"
    if isinstance(value, Sequence) and not isinstance(value, str):
        return f"an array of {len(value)}"
    if field_names(value) is not None:
        name = type_name(value)
        return f"an object ({name})" if name else "an object"
    return f"a {type(value).__name__}"


def _is_structure(value: Any) -> bool:
    """An object, message or array: a selector that stops here should go further in."""
    return isinstance(value, dict | list | bytes | bytearray) or field_names(value) is not None or (
        isinstance(value, Sequence) and not isinstance(value, str))


def _as_number(value: Any) -> float | None:
    """A finite float from an int, float or bool (or a numpy scalar); None for anything else."""
    if isinstance(value, bool | int | float) or type(value).__module__ == "numpy":
        try:
            x = float(value)
        except (TypeError, ValueError, OverflowError):
            return None
        return x if math.isfinite(x) else None
    return None


# ---------------------------------------------------------------------------------------------
# read_mcap_signals


@dataclass(eq=False)
class _Candidate:
    """One (spec, topic) pair the selector may mean; values kept until the topic is decided."""

    topic: str
    accessors: tuple[Accessor, ...] | None
    parse_error: SelectorError | None = None
    channels: list[Any] = field(default_factory=list)
    t: array = field(default_factory=lambda: array("q"))
    v: array = field(default_factory=lambda: array("d"))  # one number per message, or w, x, y, z
    error: tuple[str, int, int, bool] | None = None  # (message, index on topic, log_time, selector problem)
    unsorted: int = 0
    quaternion: bool = False  # roll()/pitch()/yaw(): the field is a quaternion, four numbers a message
    getter: Any = None  # the fast walk of typed (ROS 2, protobuf) messages


@dataclass(eq=False)
class _Feed:
    """One watched channel: its decoder and the candidates its messages feed."""

    topic: str
    decoder: ChannelDecoder
    targets: list[_Candidate] = field(default_factory=list)
    checked: bool = False  # a first message went through the strict walk (typed messages)
    typed: bool = False  # ROS 2 / protobuf objects rather than JSON values (decoder.typed, looked up once)
    decode: Any = None  # decoder.decode, looked up once
    handle: Any = None  # handle(lt, buf, a, b, feed): the collector's method for this channel's messages

    def __post_init__(self) -> None:
        self.typed = self.decoder.typed
        self.decode = self.decoder.decode


def _typed_getter(accessors: tuple[Accessor, ...]) -> Any:
    """A fast walk of a typed message: attributes for names, ``[i]`` for indices.

    Only used once a first message has been walked strictly (names checked against
    the schema's fields), since ``getattr`` would also find class attributes.
    """
    if all(type(a) is str for a in accessors):
        return operator.attrgetter(".".join(accessors)) if accessors else (lambda m: m)

    def walk(msg: Any) -> Any:
        for a in accessors:
            msg = getattr(msg, a) if type(a) is str else msg[a]
        return msg

    return walk


def read_mcap_signals(path: Path, specs: Sequence[SignalSpec], *,
                      time_source: TimeSource = TimeSource.LOG) -> LogSignals:
    """Read the signals named by ``specs`` from an MCAP file, in one streaming pass.

    Only messages on the channels a selector names are decoded: JSON (``json``
    channels), ROS 2 (``cdr`` with a ``ros2msg`` schema, by ``mcap-ros2-support``)
    and protobuf (``protobuf`` with a FileDescriptorSet schema, by
    ``mcap-protobuf-support``). Each sample is the number at the selector's path
    -- after the spec's transform, if any: ``roll``/``pitch``/``yaw`` of a
    quaternion (an object with numeric x, y, z, w, or a JSON array w, x, y, z),
    ``unwrap`` of an angle -- times the spec's scale, stamped with the message's
    log time (or its header stamp, see ``time_source``). Booleans read as 1/0.
    If the messages of a signal are out of time order in the file they are
    sorted (stably) by time and a note says so.

    Parameters
    ----------
    path : Path
        The MCAP file.
    specs : sequence of SignalSpec
        The signals; selectors are message paths (``/joy.axes[1]``), see
        :mod:`mcs_replay.io.message_path`.
    time_source : TimeSource
        ``LOG``: each sample at its message's MCAP log_time. ``HEADER``: at the
        message's own stamp (``header.stamp`` of ROS 2, ``timestamp`` of protobuf
        Foxglove messages; see :func:`mcs_replay.io.decode.header_stamp_ns`).

    Returns
    -------
    LogSignals
        One Signal per spec in order (``t_ns`` int64 ns on the chosen clock,
        ``values`` float64 in the spec's unit after transform and scaling, ``source``
        ``FILE:SELECTOR``). With ``LOG``, ``start_ns``/``end_ns`` are the smallest and
        largest log time of any message in the file; with ``HEADER``, the smallest and
        largest stamp of the selected messages.

    Raises
    ------
    SelectorError
        If a selector is malformed, names a topic not in the file (the message
        lists the topics that are), a path that a message does not have or that is
        not a number (the message lists the numeric fields there are), or a field
        that a transform needs to be a quaternion and is not.
    InputError
        If the file is not a readable MCAP (truncated, corrupt, CRC mismatch: the
        message names the byte offset), has no message, a selected channel cannot
        be decoded (its encoding is not supported or its schema does not parse:
        the message names the channel and the encoding), a selected value is not
        a finite number, or, with ``HEADER``, a message has no stamp (the message
        names the message: index on its topic, topic, log time).
    """
    path = Path(path)
    src = str(path)
    col = _Collector(list(specs), src, TimeSource(time_source))
    watch = col.watch  # filled in place as channels appear
    n_msgs, t_min, t_max = 0, _NO_TIME, -1
    with paused_gc():
        for ev in iter_mcap(path, source=src):
            if ev[0] == MSG:
                lt = ev[2]
                n_msgs += 1
                if lt < t_min:
                    t_min = lt
                if lt > t_max:
                    t_max = lt
                    if lt > _INT64_MAX:
                        col.too_late(ev[1], lt, n_msgs - 1)
                feed = watch.get(ev[1])
                if feed is not None:
                    feed.handle(lt, ev[3], ev[4], ev[5], feed)
            else:
                col.record(ev[1])
    col.n_msgs, col.t_min, col.t_max = n_msgs, t_min, t_max
    return col.result(path)


class _Collector:
    """The state of one :func:`read_mcap_signals` pass."""

    def __init__(self, specs: list[SignalSpec], src: str, time_source: TimeSource = TimeSource.LOG):
        self.specs = specs
        self.src = src
        self.header_time = time_source is TimeSource.HEADER
        # a quoted topic is fixed by the selector; a raw one is resolved against the channels seen
        self.quoted = [parse_message_path(s.selector) if s.selector.strip().startswith('"') else None
                       for s in specs]
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.cands: list[dict[str, _Candidate]] = [{} for _ in specs]
        # channel id -> its decoder and the candidates fed by its messages (each decoded once for all)
        self.watch: dict[int, _Feed] = {}
        self.problems: dict[int, str] = {}  # channel id -> why its messages cannot be decoded
        self.decoders = Decoders()
        self.topic_index: dict[str, int] = {}
        self.topics: list[str] = []
        self.n_msgs = 0
        self.t_min = 0
        self.t_max = 0

    def record(self, rec: Any) -> None:
        kind = type(rec).__name__
        if kind == "Schema":
            self.schemas.setdefault(rec.id, rec)
        elif kind == "Channel" and rec.id not in self.channels:
            self.channels[rec.id] = rec
            self.topics = sorted({c.topic for c in self.channels.values()})
            self._add_channel(rec)

    def _add_channel(self, ch: Any) -> None:
        for k, s in enumerate(self.specs):
            q = self.quoted[k]
            if q is not None:
                if q.topic != ch.topic:
                    continue
                acc, perr = q.accessors, None
            else:
                sel = s.selector.strip()
                if not matching_topics(sel, [ch.topic]):
                    continue
                try:
                    acc, perr = parse_accessors(sel[len(ch.topic):], selector=sel), None
                except SelectorError as e:
                    acc, perr = None, e
            cand = self.cands[k].get(ch.topic)
            if cand is None:
                cand = self.cands[k][ch.topic] = _Candidate(ch.topic, acc, perr)
                cand.quaternion = s.transform is not None and s.transform.takes_quaternion
                if acc is not None:
                    cand.getter = _typed_getter(acc)
            cand.channels.append(ch)
            if acc is None:
                continue
            feed = self.watch.get(ch.id)
            if feed is None and ch.id not in self.problems:
                schema = self.schemas.get(ch.schema_id) if ch.schema_id else None
                try:
                    decoder = self.decoders.for_channel(ch, schema)
                except UndecodableChannel as e:
                    self.problems[ch.id] = str(e)
                else:
                    feed = self.watch[ch.id] = _Feed(ch.topic, decoder, checked=not decoder.typed,
                                                     handle=self._first_message)
            if feed is not None:
                feed.targets.append(cand)

    def too_late(self, ch_id: int, lt: int, index: int) -> None:
        """Refuse a log time beyond int64 (Signal times are int64 ns)."""
        ch = self.channels.get(ch_id)
        name = f"channel {ch_id}" if ch is None else f"channel {ch_id} {ch.topic}"
        raise InputError(f"message {index} of the file ({name}) has log_time {lt} ns, beyond the int64 "
                         "nanoseconds (year 2262) this tool works in; is the file corrupt?", source=self.src)

    @staticmethod
    def _fail_all(feed: _Feed, message: str, idx: int, lt: int, is_selector: bool = False) -> None:
        for cand in feed.targets:
            if cand.error is None:
                cand.error = (message, idx, lt, is_selector)

    def _stamp(self, msg: Any, feed: _Feed, idx: int, lt: int) -> int | None:
        """The message's header stamp (``--time-source header``), or None after recording why not."""
        t = header_stamp_ns(msg)
        if t is None:
            self._fail_all(feed, f"the message on channel {feed.topic} has no header stamp "
                                 "(header.stamp.sec/nanosec, or timestamp) to time it by with "
                                 "--time-source header; use --time-source log", idx, lt)
            return None
        if not _INT64_MIN <= t <= _INT64_MAX:
            self._fail_all(feed, f"its header stamp {t} ns is beyond the int64 nanoseconds this tool "
                                 "works in", idx, lt)
            return None
        return t

    def _first_message(self, lt: int, buf: bytes, a: int, b: int, feed: _Feed) -> None:
        """Choose how this channel's messages are handled (its candidates are all known now), then do it."""
        plain = (not feed.typed and not self.header_time and feed.decode is decode_json
                 and not any(c.quaternion for c in feed.targets))
        feed.handle = self._json_message if plain else self.message
        feed.handle(lt, buf, a, b, feed)

    def _json_message(self, lt: int, buf: bytes, a: int, b: int, feed: _Feed) -> None:
        """:meth:`message` for the common case, kept lean: JSON, log time, scalar selectors."""
        topic = feed.topic
        idx = self.topic_index.get(topic, 0)
        self.topic_index[topic] = idx + 1
        try:
            msg = decode_json(buf[a + MESSAGE_DATA_OFFSET : b])
        except ValueError as e:
            self._fail_all(feed, feed.decoder.bad_data(e), idx, lt)
            return
        for cand in feed.targets:
            if cand.error is not None:
                continue
            value = msg
            try:  # the fast path; anything unusual is examined by message() below
                for key in cand.accessors:  # type: ignore[union-attr]
                    value = value[key]
            except (KeyError, IndexError, TypeError):
                value = _MISSING
            kind = type(value)
            if kind is float:
                if value - value == 0.0:  # finite
                    tv = cand.t
                    if tv and lt < tv[-1]:
                        cand.unsorted += 1
                    tv.append(lt)
                    cand.v.append(value)
                    continue
            elif kind is int or kind is bool:
                try:
                    x = float(value)
                except OverflowError:  # an integer literal beyond float64
                    x = math.inf
                if math.isfinite(x):
                    tv = cand.t
                    if tv and lt < tv[-1]:
                        cand.unsorted += 1
                    tv.append(lt)
                    cand.v.append(x)
                    continue
            self._values(msg, lt, lt, idx, feed, (cand,), False)  # the strict walk says what is wrong

    def message(self, lt: int, buf: bytes, a: int, b: int, feed: _Feed) -> None:
        """Decode one message of a watched channel and take each candidate's value from it."""
        topic = feed.topic
        idx = self.topic_index.get(topic, 0)
        self.topic_index[topic] = idx + 1
        try:
            msg = feed.decode(buf[a + MESSAGE_DATA_OFFSET : b])
        except feed.decoder.errors as e:
            self._fail_all(feed, feed.decoder.bad_data(e), idx, lt)
            return
        t = lt
        if self.header_time:
            stamp = self._stamp(msg, feed, idx, lt)
            if stamp is None:
                return
            t = stamp
        self._values(msg, t, lt, idx, feed, feed.targets, feed.checked)
        feed.checked = True

    def _values(self, msg: Any, t: int, lt: int, idx: int, feed: _Feed, targets: Sequence[_Candidate],
                fast: bool) -> None:
        """Take each target's value (stamped ``t``) from one decoded message of ``feed``.

        ``fast``: walk with ``[]``/``getattr`` first; else strictly (:func:`extract`) from the start.
        """
        topic = feed.topic
        typed = feed.typed
        for cand in targets:
            if cand.error is not None:
                continue
            if cand.quaternion:
                self._quaternion(cand, msg, t, idx, lt, typed)
                continue
            value = msg
            if fast:  # the fast path; anything unusual is examined again by extract() below
                try:
                    if typed:
                        value = cand.getter(msg)
                    else:
                        for key in cand.accessors:  # type: ignore[union-attr]
                            value = value[key]
                except (KeyError, IndexError, TypeError, AttributeError):
                    value = _MISSING
                kind = type(value)
                if kind is float:
                    if value - value == 0.0:  # finite
                        tv = cand.t
                        if tv and t < tv[-1]:
                            cand.unsorted += 1
                        tv.append(t)
                        cand.v.append(value)
                        continue
                elif kind is int or kind is bool:
                    try:
                        x = float(value)
                    except OverflowError:  # an integer literal beyond float64
                        x = math.inf
                    if math.isfinite(x):
                        tv = cand.t
                        if tv and t < tv[-1]:
                            cand.unsorted += 1
                        tv.append(t)
                        cand.v.append(x)
                        continue
                    value = x
            if type(value) is not float:
                try:  # says precisely what is wrong with the path, if anything
                    value = extract(msg, cand.accessors, topic=topic, topics=self.topics)  # type: ignore
                except SelectorError as e:
                    cand.error = (e.message, idx, lt, True)
                    continue
                x = _as_number(value)
                if x is not None:
                    tv = cand.t
                    if tv and t < tv[-1]:
                        cand.unsorted += 1
                    tv.append(t)
                    cand.v.append(x)
                    continue
            where = format_message_path(topic, cand.accessors, self.topics)  # type: ignore[arg-type]
            text = f"the value at {where} is {_describe(value)}, not a finite number"
            structural = _is_structure(value) or (typed and not isinstance(value, int | float))
            if structural or isinstance(value, str) or value is None:
                text += "; " + numeric_hint(msg, cand.accessors, value, topic=topic,  # type: ignore[arg-type]
                                            topics=self.topics)
            cand.error = (text, idx, lt, structural)

    def _quaternion(self, cand: _Candidate, msg: Any, t: int, idx: int, lt: int, typed: bool) -> None:
        """Take the quaternion at a candidate's path, as w, x, y, z."""
        topic = cand.topic
        try:
            value = extract(msg, cand.accessors, topic=topic, topics=self.topics)  # type: ignore[arg-type]
        except SelectorError as e:
            cand.error = (e.message, idx, lt, True)
            return
        where = format_message_path(topic, cand.accessors, self.topics)  # type: ignore[arg-type]
        try:
            w, x, y, z = quaternion_from_value(value)
        except SelectorError as e:
            hint = ""
            paths = [format_message_path(topic, p, self.topics) for p in orientation_paths(msg)]
            if paths:
                hint = f"; quaternion fields of the message: {', '.join(paths[:20])}"
            cand.error = (f"{where} is not a quaternion: {one_line(e.message)}{hint}", idx, lt, True)
            return
        n2 = w * w + x * x + y * y + z * z
        if not (math.isfinite(n2) and n2 > 1e-18):
            cand.error = (f"the quaternion at {where} (w, x, y, z = {w:g}, {x:g}, {y:g}, {z:g}) has norm "
                          f"{math.sqrt(n2) if math.isfinite(n2) else n2:g}: not a rotation", idx, lt, False)
            return
        tv = cand.t
        if tv and t < tv[-1]:
            cand.unsorted += 1
        tv.append(t)
        cand.v.extend((w, x, y, z))

    def result(self, path: Path) -> LogSignals:
        src = self.src
        if self.n_msgs == 0:
            raise InputError("the log holds no message", source=src)
        all_topics = sorted({c.topic for c in self.channels.values()})
        clock, key = ("header-stamp", "header stamp") if self.header_time else ("log-time", "log_time")
        signals = []
        notes: list[str] = []
        for k, s in enumerate(self.specs):
            where = f"selector {s.selector!r}"
            if not self.cands[k]:
                try:  # the path parser writes the message: it lists the topics there are
                    parse_message_path(s.selector, all_topics)
                except SelectorError as e:
                    raise e.at(source=src) from None
                raise SelectorError(f"no channel of the log has this topic; topics: {', '.join(all_topics)}",
                                    source=src, where=where)  # pragma: no cover - parse_message_path raised
            cand = max(self.cands[k].values(), key=lambda c: len(c.topic))
            if cand.parse_error is not None:
                raise cand.parse_error.at(source=src, where=where)
            for ch in cand.channels:
                problem = self.problems.get(ch.id)
                if problem is not None:
                    raise InputError(problem, source=src, where=where)
            if cand.error is not None:
                message, idx, lt, is_selector = cand.error
                cls = SelectorError if is_selector else InputError
                raise cls(f"{message} (selector {s.selector!r})", source=src,
                          where=f"message {idx} on {cand.topic} at log_time {lt} ns "
                                f"(t = {(lt - self.t_min) / 1e9:.6g} s)")
            t = np.frombuffer(cand.t, dtype=np.int64).copy()
            v = np.frombuffer(cand.v, dtype=np.float64)
            if cand.quaternion:
                v = v.reshape(-1, 4)
            if t.size == 0:
                raise InputError(f"no message on {cand.topic}", source=src, where=where)
            if cand.unsorted:
                order = np.argsort(t, kind="mergesort")
                t, v = t[order], v[order]
                notes.append(f"{s.name}: {cand.unsorted} message(s) on {cand.topic} came out of {clock} "
                             f"order in the file; sorted by {key} (stable)")
            if s.transform is not None:
                v = apply_transform(s.transform, v)
            signals.append(Signal(name=s.name, t_ns=t, values=v * float(s.scale),
                                  source=f"{path}:{s.selector}"))
        start, end = int(self.t_min), int(self.t_max)
        if self.header_time and signals:
            start = min(int(sg.t_ns[0]) for sg in signals)
            end = max(int(sg.t_ns[-1]) for sg in signals)
            notes.append(f"times from the messages' header stamps (--time-source header): "
                         f"{(start - self.t_min) / 1e9:+.6g} s from the first log_time")
        return LogSignals(path=path, format=LogFormat.MCAP, start_ns=start, end_ns=end,
                          signals=tuple(signals), notes=notes)


# ---------------------------------------------------------------------------------------------
# mcap_info


@dataclass
class _ChannelStats:
    count: int = 0
    first: int | None = None
    last: int | None = None
    times: array = field(default_factory=lambda: array("Q"))  # log times are uint64
    samples: list[bytes] = field(default_factory=list)


def _median_rate(times: array) -> float | None:
    t = np.sort(np.frombuffer(times, dtype=np.uint64))
    d = np.diff(t)
    d = d[d > 0]
    if d.size == 0:
        return None
    return float(1e9 / float(np.median(d)))


def _fields(topic: str, samples: list[bytes], topics: list[str],
            decoder: ChannelDecoder) -> tuple[list[str], list[str], list[str]]:
    """The numeric fields and the quaternion fields of a channel's first messages, and notes."""
    seen: dict[tuple[Accessor, ...], None] = {}
    quats: dict[tuple[Accessor, ...], None] = {}
    truncated: dict[tuple[Accessor, ...], int] = {}
    notes: list[str] = []
    for i, data in enumerate(samples):
        try:
            msg = decoder.decode(data)
        except decoder.errors as e:
            notes.append(f"message {i}: {decoder.bad_data(e)}")
            continue
        cut: list[tuple[tuple[Accessor, ...], int]] = []
        for p in numeric_paths(msg, max_array=_INFO_MAX_ARRAY, truncated=cut):
            seen.setdefault(p, None)
        for p in orientation_paths(msg):
            quats.setdefault(p, None)
        for p, n in cut:
            truncated[p] = max(n, truncated.get(p, 0))
    for p, n in truncated.items():
        notes.append(f"{format_message_path(topic, p, topics)} has {n} elements; only "
                     f"[0]..[{_INFO_MAX_ARRAY - 1}] are listed (any index works as a selector)")
    return ([format_message_path(topic, p, topics) for p in seen],
            [format_message_path(topic, p, topics) for p in quats], notes)


def mcap_info(path: Path) -> dict:
    """Describe an MCAP file: header, span, channels with counts and rates, selectable fields.

    One streaming pass; works on any valid MCAP (chunked or not, with or without
    summary). The numeric fields of a channel are found by decoding its first 20
    messages -- JSON, ROS 2 (``cdr`` + ``ros2msg``) and protobuf channels alike;
    arrays are listed up to 16 elements (a note says when an array is longer).
    Objects with numeric x, y, z, w (the fields ``roll()``, ``pitch()`` and
    ``yaw()`` take) are listed apart. A channel that cannot be decoded (another
    encoding, or a schema that does not parse) is listed without fields, with a
    note saying why.

    Parameters
    ----------
    path : Path
        The MCAP file.

    Returns
    -------
    dict
        JSON-serializable: ``path``, ``format`` (``"mcap"``), ``file_size``, ``profile``,
        ``library``, ``message_count``, ``start_ns``, ``end_ns`` (None without messages),
        ``duration_s``, ``chunk_count``, ``compression`` (list), ``channels`` (list of dicts:
        ``id``, ``topic``, ``message_encoding``, ``schema_id``, ``schema_name``, ``schema_encoding``,
        ``metadata``, ``message_count``, ``first_log_time_ns``, ``last_log_time_ns``, ``median_rate_hz``,
        ``fields``, ``quaternions``, ``notes``), ``attachments`` (``name``, ``media_type``, ``size``,
        ``log_time_ns``), ``metadata`` (``name``, ``keys``).

    Raises
    ------
    InputError
        If the file is not a readable MCAP (the message names the byte offset).
    """
    from mcap.records import Attachment, Channel, Chunk, Header, Metadata, Schema

    path = Path(path)
    src = str(path)
    header = None
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    stats: dict[int, _ChannelStats] = {}
    attachments: list[dict] = []
    metadata: list[dict] = []
    n_chunks = 0
    compressions: set[str] = set()
    with paused_gc():
        for ev in iter_mcap(path, source=src):
            if ev[0] == MSG:
                _, ch_id, lt, buf, a, b = ev
                st = stats.get(ch_id)
                if st is None:
                    st = stats[ch_id] = _ChannelStats()
                st.count += 1
                st.times.append(lt)
                if len(st.samples) < _INFO_DECODE:
                    st.samples.append(bytes(buf[a + MESSAGE_DATA_OFFSET : b]))
                continue
            rec = ev[1]
            if type(rec) is Header:
                header = rec
            elif type(rec) is Schema:
                schemas.setdefault(rec.id, rec)
            elif type(rec) is Channel:
                channels.setdefault(rec.id, rec)
            elif type(rec) is Attachment:
                attachments.append({"name": rec.name, "media_type": rec.media_type, "size": len(rec.data),
                                    "log_time_ns": rec.log_time})
            elif type(rec) is Metadata and not ev[3]:
                metadata.append({"name": rec.name, "keys": sorted(rec.metadata)})
            elif type(rec) is Chunk:
                n_chunks += 1
                compressions.add(rec.compression or "none")
    n_msgs = 0
    t_min: int | None = None
    t_max: int | None = None
    for st in stats.values():
        t = np.frombuffer(st.times, dtype=np.uint64)
        st.first, st.last = int(t.min()), int(t.max())
        n_msgs += st.count
        t_min = st.first if t_min is None else min(t_min, st.first)
        t_max = st.last if t_max is None else max(t_max, st.last)
    topics = sorted({c.topic for c in channels.values()})
    decoders = Decoders()
    out_channels = []
    for ch_id in sorted(set(channels) | set(stats)):
        ch = channels.get(ch_id)
        st = stats.get(ch_id, _ChannelStats())
        notes: list[str] = []
        schema = schemas.get(ch.schema_id) if ch is not None and ch.schema_id else None
        fields: list[str] = []
        quats: list[str] = []
        if ch is None:
            notes.append("messages refer to this channel id but the file has no Channel record for it")
        else:
            try:
                decoder = decoders.for_channel(ch, schema)
            except UndecodableChannel as e:
                notes.append(f"not readable by mcs-replay: {e}")
            else:
                if st.samples:
                    fields, quats, notes = _fields(ch.topic, st.samples, topics, decoder)
        out_channels.append({
            "id": ch_id,
            "topic": None if ch is None else ch.topic,
            "message_encoding": None if ch is None else ch.message_encoding,
            "schema_id": None if ch is None else ch.schema_id,
            "schema_name": None if schema is None else schema.name,
            "schema_encoding": None if schema is None else schema.encoding,
            "metadata": {} if ch is None else dict(ch.metadata),
            "message_count": st.count,
            "first_log_time_ns": st.first,
            "last_log_time_ns": st.last,
            "median_rate_hz": _median_rate(st.times) if st.count > 1 else None,
            "fields": fields,
            "quaternions": quats,
            "notes": notes,
        })
    size = path.stat().st_size
    return {
        "path": src,
        "format": LogFormat.MCAP.value,
        "file_size": size,
        "profile": None if header is None else header.profile,
        "library": None if header is None else header.library,
        "message_count": n_msgs,
        "start_ns": t_min,
        "end_ns": t_max,
        "duration_s": None if t_min is None or t_max is None else (t_max - t_min) / 1e9,
        "chunk_count": n_chunks,
        "compression": sorted(compressions),
        "channels": out_channels,
        "attachments": attachments,
        "metadata": metadata,
    }
