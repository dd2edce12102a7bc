"""Read JSON-encoded MCAP: selected signals out of messages, and a description of the log.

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
import json
import math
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
from ..signals import Signal, SignalSpec
from . import LogFormat, LogSignals
from .message_path import (
    Accessor,
    extract,
    format_message_path,
    matching_topics,
    numeric_paths,
    parse_accessors,
    parse_message_path,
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
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema, Statistics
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
        n_messages = n_chunks = 0  # checked against the summary's Statistics, if it has one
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
                n_chunks += 1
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
                            n_messages += 1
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
                n_messages += 1
                yield (MSG, m.channel_id, m.log_time, buf, 0, len(buf))
            else:
                if type(record) is Statistics and (record.message_count, record.chunk_count) != \
                        (n_messages, n_chunks):
                    # a record whose opcode byte was damaged is skipped as an unknown record: without
                    # a data-section CRC only the counts tell that a chunk or a message went missing
                    raise InputError(f"the summary counts {record.message_count} messages in "
                                     f"{record.chunk_count} chunks; the data section holds {n_messages} "
                                     f"in {n_chunks}: records are damaged or missing", source=src,
                                     where=f"statistics at byte {offset}")
                if type(record) is DataEnd:
                    in_summary = True
                elif type(record) is Footer:
                    footer_seen = True
                    in_summary = True
                yield (RECORD, record, offset, in_summary)


# ---------------------------------------------------------------------------------------------
# JSON decoding


class _Constant:
    """What a ``NaN``/``Infinity``/``-Infinity`` token decodes to: not a number we accept."""

    __slots__ = ("token",)

    def __init__(self, token: str):
        self.token = token

    def __repr__(self) -> str:
        return self.token


_DECODER = json.JSONDecoder(parse_constant=_Constant)
_SCAN = _DECODER.scan_once


def decode_json(data: bytes) -> Any:
    """Decode one JSON message; ``NaN``/``Infinity`` tokens (not JSON) decode to a marker, not a float.

    Parameters
    ----------
    data : bytes
        The message data, UTF-8 JSON.

    Raises
    ------
    ValueError
        If it is not UTF-8 or not JSON (``UnicodeDecodeError``, ``json.JSONDecodeError``).
    """
    text = data.decode("utf-8") if isinstance(data, bytes | bytearray) else bytes(data).decode("utf-8")
    try:  # the scanner alone (what JSONDecoder.decode calls), without the whitespace regexes
        obj, end = _SCAN(text, 0)
    except StopIteration:
        return _DECODER.decode(text)  # leading whitespace, or an error: decode() says which
    if end != len(text) and text[end:].strip():
        return _DECODER.decode(text)  # raises "Extra data"
    return obj


def _describe(value: Any) -> str:
    if isinstance(value, _Constant):
        return f"{value.token} (not a JSON number)"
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
    return f"a {type(value).__name__}"


# ---------------------------------------------------------------------------------------------
# read_mcap_signals


@dataclass
class _Candidate:
    """One (spec, topic) pair the selector may mean; values kept until the topic is decided."""

    topic: str
    accessors: tuple[Accessor, ...] | None
    parse_error: SelectorError | None = None
    channels: list[Any] = field(default_factory=list)
    t: array = field(default_factory=lambda: array("q"))
    v: array = field(default_factory=lambda: array("d"))
    error: tuple[str, int, int, bool] | None = None  # (message, index on topic, log_time, selector problem)
    unsorted: int = 0


def _encoding_problem(channel: Any, schemas: dict[int, Any]) -> str | None:
    if channel.message_encoding != "json":
        return (f"channel {channel.id} ({channel.topic}) has message encoding "
                f"{channel.message_encoding!r}; only 'json' channels can be read (ROS 2/CDR, protobuf ... "
                "are not supported)")
    if channel.schema_id != 0:
        schema = schemas.get(channel.schema_id)
        if schema is not None and schema.encoding not in ("jsonschema", ""):
            return (f"channel {channel.id} ({channel.topic}) is 'json' but its schema {schema.name!r} has "
                    f"encoding {schema.encoding!r} (expected 'jsonschema' or none)")
    return None


def read_mcap_signals(path: Path, specs: Sequence[SignalSpec]) -> LogSignals:
    """Read the signals named by ``specs`` from a JSON-encoded MCAP file, in one streaming pass.

    Only messages on the channels a selector names are decoded (``json.loads`` of
    their data). Each sample is the number at the selector's path, times the
    spec's scale, stamped with the message's log time. JSON ``true``/``false``
    read as 1/0. If the messages of a signal are out of log-time order in the
    file they are sorted (stably) by log time and a note says so.

    Parameters
    ----------
    path : Path
        The MCAP file.
    specs : sequence of SignalSpec
        The signals; selectors are message paths (``/joy.axes[1]``), see
        :mod:`mcs_replay.io.message_path`.

    Returns
    -------
    LogSignals
        One Signal per spec in order (``t_ns`` int64 ns on the log's clock,
        ``values`` float64 in the spec's unit after scaling, ``source``
        ``FILE:SELECTOR``); ``start_ns``/``end_ns`` are the smallest and largest
        log time of any message in the file.

    Raises
    ------
    SelectorError
        If a selector is malformed, names a topic not in the file (the message
        lists the topics that are), or a path that a message does not have.
    InputError
        If the file is not a readable MCAP (truncated, corrupt, CRC mismatch: the
        message names the byte offset), has no message, a selected channel is not
        JSON, or a selected value is not a finite number (the message names the
        message: index on its topic, topic, log time).
    """
    path = Path(path)
    src = str(path)
    col = _Collector(list(specs), src)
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
                targets = watch.get(ev[1])
                if targets is not None:
                    col.message(ev[1], lt, ev[3], ev[4], ev[5], targets)
            else:
                col.record(ev[1])
    col.n_msgs, col.t_min, col.t_max = n_msgs, t_min, t_max
    return col.result(path)


class _Collector:
    """The state of one :func:`read_mcap_signals` pass."""

    def __init__(self, specs: list[SignalSpec], src: str):
        self.specs = specs
        self.src = src
        # a quoted topic is fixed by the selector; a raw one is resolved against the channels seen
        self.quoted = [parse_message_path(s.selector) if s.selector.strip().startswith('"') else None
                       for s in specs]
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.cands: list[dict[str, _Candidate]] = [{} for _ in specs]
        # channel id -> the candidates fed by its messages (each message is decoded once for all)
        self.watch: dict[int, list[_Candidate]] = {}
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
            cand.channels.append(ch)
            if acc is not None and _encoding_problem(ch, self.schemas) is None:
                self.watch.setdefault(ch.id, []).append(cand)

    def too_late(self, ch_id: int, lt: int, index: int) -> None:
        """Refuse a log time beyond int64 (Signal times are int64 ns)."""
        ch = self.channels.get(ch_id)
        name = f"channel {ch_id}" if ch is None else f"channel {ch_id} {ch.topic}"
        raise InputError(f"message {index} of the file ({name}) has log_time {lt} ns, beyond the int64 "
                         "nanoseconds (year 2262) this tool works in; is the file corrupt?", source=self.src)

    def message(self, ch_id: int, lt: int, buf: bytes, a: int, b: int, targets: list[_Candidate]) -> None:
        """Decode one message of a watched channel and take each candidate's value from it."""
        topic = self.channels[ch_id].topic
        idx = self.topic_index.get(topic, 0)
        self.topic_index[topic] = idx + 1
        try:
            msg = decode_json(buf[a + MESSAGE_DATA_OFFSET : b])
        except ValueError as e:
            for cand in targets:
                if cand.error is None:
                    cand.error = (f"the message is not valid JSON ({e})", idx, lt, False)
            return
        for cand in targets:
            if cand.error is not None:
                continue
            value = msg
            try:  # the fast path; anything unusual is examined again by extract() below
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
                value = x
            else:
                try:  # says precisely what is wrong with the path, if anything
                    value = extract(msg, cand.accessors, topic=topic, topics=self.topics)
                except SelectorError as e:
                    cand.error = (e.message, idx, lt, True)
                    continue
            cand.error = (f"the value at {format_message_path(topic, cand.accessors, self.topics)} is "
                          f"{_describe(value)}, not a finite number", idx, lt, False)

    def result(self, path: Path) -> LogSignals:
        src = self.src
        if self.n_msgs == 0:
            raise InputError("the log holds no message", source=src)
        all_topics = sorted({c.topic for c in self.channels.values()})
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
                problem = _encoding_problem(ch, self.schemas)
                if problem is not None:
                    raise InputError(problem, source=src, where=where)
            if cand.error is not None:
                message, idx, lt, is_selector = cand.error
                cls = SelectorError if is_selector else InputError
                raise cls(f"{message} (selector {s.selector!r})", source=src,
                          where=f"message {idx} on {cand.topic} at log_time {lt} ns "
                                f"(t = {(lt - self.t_min) / 1e9:.6g} s)")
            t = np.frombuffer(cand.t, dtype=np.int64).copy()
            v = np.frombuffer(cand.v, dtype=np.float64) * float(s.scale)
            if t.size == 0:
                raise InputError(f"no message on {cand.topic}", source=src, where=where)
            if cand.unsorted:
                order = np.argsort(t, kind="mergesort")
                t, v = t[order], v[order]
                notes.append(f"{s.name}: {cand.unsorted} message(s) on {cand.topic} came out of log-time "
                             "order in the file; sorted by log_time (stable)")
            signals.append(Signal(name=s.name, t_ns=t, values=v, source=f"{path}:{s.selector}"))
        return LogSignals(path=path, format=LogFormat.MCAP, start_ns=int(self.t_min), end_ns=int(self.t_max),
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


def _fields(topic: str, samples: list[bytes], topics: list[str]) -> tuple[list[str], list[str]]:
    seen: dict[tuple[Accessor, ...], None] = {}
    truncated: dict[tuple[Accessor, ...], int] = {}
    notes: list[str] = []
    for i, data in enumerate(samples):
        try:
            msg = decode_json(data)
        except ValueError as e:
            notes.append(f"message {i} is not valid JSON: {e}")
            continue
        cut: list[tuple[tuple[Accessor, ...], int]] = []
        for p in numeric_paths(msg, max_array=_INFO_MAX_ARRAY, truncated=cut):
            seen.setdefault(p, None)
        for p, n in cut:
            truncated[p] = max(n, truncated.get(p, 0))
    for p, n in truncated.items():
        notes.append(f"{format_message_path(topic, p, topics)} has {n} elements; only "
                     f"[0]..[{_INFO_MAX_ARRAY - 1}] are listed (any index works as a selector)")
    return [format_message_path(topic, p, topics) for p in seen], notes


def mcap_info(path: Path) -> dict:
    """Describe an MCAP file: header, span, channels with counts and rates, selectable fields.

    One streaming pass; works on any valid MCAP (chunked or not, with or without
    summary). The numeric fields of a JSON channel are found by decoding its
    first 20 messages; arrays are listed up to 16 elements (a note says when an
    array is longer). Channels with another encoding are listed without fields.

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
        ``fields``, ``notes``), ``attachments`` (``name``, ``media_type``, ``size``, ``log_time_ns``),
        ``metadata`` (``name``, ``keys``).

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
    out_channels = []
    for ch_id in sorted(set(channels) | set(stats)):
        ch = channels.get(ch_id)
        st = stats.get(ch_id, _ChannelStats())
        notes: list[str] = []
        schema = schemas.get(ch.schema_id) if ch is not None and ch.schema_id else None
        fields: list[str] = []
        if ch is None:
            notes.append("messages refer to this channel id but the file has no Channel record for it")
        elif ch.message_encoding == "json" and st.samples:
            fields, notes = _fields(ch.topic, st.samples, topics)
        elif ch.message_encoding != "json":
            notes.append(f"message encoding {ch.message_encoding!r}: not readable by mcs-replay (JSON only)")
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

