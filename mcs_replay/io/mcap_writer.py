"""Write the augmented MCAP: every record of the input unchanged, plus new JSON channels of per-tick results.

What is added is a sequence of :class:`AddedChannel` -- a topic, a JSON Schema
and one array per message field on the channel's ticks -- whatever produced it:
a filter pipeline's outputs (:func:`filter_output_channels`), a closed-loop
run's state, references and commands. A non-MCAP input's own messages (a
ULog's topics) come in as :class:`SourceChannel`.

How the input's records stay unchanged
--------------------------------------
:class:`mcap.writer.Writer` numbers schemas and channels itself
(``register_schema``/``register_channel`` return ``len(...) + 1``) and builds
every message through a dataclass and one ``struct.pack`` per field, about
10 µs a message. So this module writes the file with the mcap package's
lower-level pieces instead: the record classes of :mod:`mcap.records`
(``Schema``, ``Channel``, ``Attachment``, ``Metadata``, ``Statistics``,
``ChunkIndex``, ... each with its ``write(RecordBuilder)``), written in the
layout ``Writer`` uses (magic, header, data section with chunks followed by
their message indexes, DataEnd with the data section CRC, summary with
repeated schemas and channels, statistics, chunk/attachment/metadata indexes,
summary offsets, footer with the summary CRC, magic). Schemas and channels are
written with their own ids, in their original place in the record order
(inside the chunk where they appeared); messages are copied as the bytes of
their record (channel id, sequence, log_time, publish_time, data), as
:func:`~mcs_replay.io.mcap_records.iter_mcap` hands them over. The new schemas
and channels get ids above the input's largest (read from its summary when the
summary lists every schema and channel, otherwise from a first pass).

Output layout: zstd chunks (level 1) of about 1 MiB holding input messages in
file order merged with the new tick messages by log time (a tick is written
just before the first input message with a later log time), so a reader that
plays the file in order sees them interleaved.

Speed: the input is streamed, never held, and the garbage collector is paused
during the pass (:func:`~mcs_replay.io.mcap_records.paused_gc`). The tick
messages' numbers are the shortest text that reads back to the same float64
(pyarrow's vectorized float-to-string cast, which rerun-sdk brings along;
``repr`` if pyarrow is missing). With pyarrow the default is the bulk path
(:class:`_BulkTicks`, :class:`_BulkMerge`, :meth:`_Out.add_records`): the records
of a range of ticks are built as one Arrow array per channel (each run of
bit-identical values formatted once), interleaved tick by tick, merged with the
input's messages in batches by ``searchsorted`` on log times, framed into chunks
by their offsets, and each chunk is compressed in a thread while the next are
built. It writes the same bytes as the message-by-message path (``bulk=False``),
which stays as the plain reference (tests hold them equal).
"""

from __future__ import annotations

import heapq
import json
import struct
import zlib
from array import array
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from ..exceptions import InputError, OutputError
from .mcap_records import (
    MAGIC,
    MESSAGE_HEAD,
    MSG,
    MSGS,
    OP_CHUNK,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    RECORD,
    Recovery,
    iter_mcap,
    paused_gc,
    read_summary,
)

if TYPE_CHECKING:
    from ..pipeline import PipelineResult

__all__ = ["FILTER_OUTPUT_SCHEMA_NAME", "AddedChannel", "SourceChannel", "filter_output_channels",
           "filter_output_schema", "new_topic", "pipeline_metadata", "write_augmented_mcap"]

FILTER_OUTPUT_SCHEMA_NAME = "mcs_replay.FilterOutput"
"""The name of the filter output channels' schema."""

_CHUNK_HEAD = struct.Struct("<BQQQQI")
_MSG_INDEX_HEAD = struct.Struct("<BQHI")
_FOOTER_PREFIX = struct.Struct("<BQQQ")
_TICK_BLOCK = 8192
_NEVER = 1 << 64
_IN_FLIGHT = 16  # chunks being compressed (about 1 MiB each) before the writer waits for the oldest


def filter_output_schema() -> bytes:
    """Return the bytes of ``schemas/filter_output.json``, the filter output channels' JSON Schema.

    It is found in the source tree (``schemas/`` at the repository's top) or, when
    installed from a wheel, in ``mcs_replay/_data/schemas`` (see ``pyproject.toml``).

    Raises
    ------
    OutputError
        If the schema file is in neither place.
    """
    from .._resources import data_dir

    try:
        return (data_dir("schemas") / "filter_output.json").read_bytes()
    except (FileNotFoundError, OSError) as e:
        raise OutputError(f"the bundled JSON Schema filter_output.json is missing: {e}") from None


def new_topic(signal: str, label: str) -> str:
    """Return the topic of a filter output channel: ``/mcs_replay/<signal>/<label>``.

    Parameters
    ----------
    signal : str
        The signal's name.
    label : str
        The filter run's label.
    """
    return f"/mcs_replay/{signal}/{label}"


# ---------------------------------------------------------------------------------------------
# the record writer


class _Out:
    """A chunked MCAP data section and summary, written record by record to a binary stream."""

    def __init__(self, f: IO[bytes], *, compression: str, chunk_size: int, threaded: bool = False):
        from mcap.data_stream import RecordBuilder

        self._f = f
        self._pos = 0
        self._crc = 0
        self._rb = RecordBuilder
        self.compression = compression
        self.chunk_size = chunk_size
        if compression == "zstd":
            import zstandard

            # level 1: on JSON chunks as fast as it gets and (measured) smaller than the default 3
            self._compress = zstandard.ZstdCompressor(level=1).compress
        elif compression == "lz4":
            import lz4.frame

            self._compress = lz4.frame.compress
        elif compression == "":
            self._compress = None
        else:
            raise OutputError(f"unknown chunk compression {compression!r} (zstd, lz4 or '')")
        self._parts: list[Any] = []
        self._size = 0
        self._pending: deque[tuple[Any, list[tuple[int, np.ndarray]], int]] = deque()
        self._pool: Any = None
        if threaded:  # zstd, lz4 and crc32 release the GIL: a chunk is compressed beside the next one's build
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-chunk")
        self._index: dict[int, array] = {}
        self._bulk: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (channel, log time, offset) runs
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.counts: dict[int, int] = {}
        self.chunk_indexes: list[Any] = []
        self.attachment_indexes: list[Any] = []
        self.metadata_indexes: list[Any] = []
        self.n_messages = 0
        self.t_min: int | None = None
        self.t_max: int | None = None

    # raw output
    def _write(self, data: bytes) -> None:
        self._f.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def _encode(self, record: Any) -> bytes:
        rb = self._rb()
        record.write(rb)
        return rb.end()

    def start(self, profile: str, library: str) -> None:
        from mcap.records import Header

        self._write(MAGIC)
        self._write(self._encode(Header(profile=profile, library=library)))

    # chunk contents
    def add_message(self, channel_id: int, log_time: int, record: bytes) -> None:
        """Add a whole message record (opcode, length, fields, data) to the open chunk."""
        idx = self._index.get(channel_id)
        if idx is None:
            idx = self._index[channel_id] = array("Q")
        idx.append(log_time)
        idx.append(self._size)
        self._parts.append(record)
        self._size += len(record)
        if self._size >= self.chunk_size:
            self.finish_chunk()

    def add_records(self, ch: np.ndarray, lt: np.ndarray, data: Any, offs: np.ndarray) -> None:
        """Add ``n`` whole message records in this order, closing chunks where :meth:`add_message` would.

        Record ``k`` is ``data[offs[k]:offs[k + 1]]`` (``data`` any bytes-like object, kept
        referenced until its chunk is written), on channel ``ch[k]`` at log time ``lt[k]``
        (uint64); ``offs`` has shape (n + 1,), int64, strictly increasing.
        """
        n = int(ch.shape[0])
        view = memoryview(data).cast("B")
        pos = 0
        while pos < n:
            base = int(offs[pos])
            # the first record after which the chunk holds chunk_size bytes or more
            j = max(pos + 1, int(np.searchsorted(offs, base + self.chunk_size - self._size, side="left")))
            end = min(j, n)
            stop = int(offs[end])
            self._bulk.append((ch[pos:end], lt[pos:end], offs[pos:end] - base + self._size))
            self._parts.append(view[base:stop])
            self._size += stop - base
            if j <= n:
                self.finish_chunk()
            pos = end

    def _chunk_entries(self) -> list[tuple[int, np.ndarray]]:
        """The open chunk's message index: per channel (first-seen order), its (log time, offset) pairs."""
        if not self._bulk:
            return [(c, np.frombuffer(idx, dtype=np.uint64).reshape(-1, 2)) for c, idx in self._index.items()]
        assert not self._index, "a chunk is written either message by message or in bulk"
        ch = np.concatenate([b[0] for b in self._bulk]).astype(np.uint16)  # ids are 16-bit
        lt = np.concatenate([b[1] for b in self._bulk]).astype(np.uint64)
        off = np.concatenate([b[2] for b in self._bulk]).astype(np.uint64)
        order = np.argsort(ch, kind="stable")  # a radix sort on 16 bits; stable: file order per channel
        by_ch = ch[order]
        starts = np.flatnonzero(np.r_[True, by_ch[1:] != by_ch[:-1]])
        ends = np.r_[starts[1:], by_ch.shape[0]]
        entries = []
        for k in np.argsort(order[starts], kind="stable").tolist():  # channels in first-seen order
            sel = order[starts[k]:ends[k]]
            pairs = np.empty((sel.shape[0], 2), dtype=np.uint64)
            pairs[:, 0] = lt[sel]
            pairs[:, 1] = off[sel]
            entries.append((int(by_ch[starts[k]]), pairs))
        return entries

    def add_schema(self, schema: Any) -> None:
        self.schemas.setdefault(schema.id, schema)
        b = self._encode(schema)
        self._parts.append(b)
        self._size += len(b)

    def add_channel(self, channel: Any) -> None:
        self.channels.setdefault(channel.id, channel)
        b = self._encode(channel)
        self._parts.append(b)
        self._size += len(b)

    def finish_chunk(self) -> None:
        """Close the open chunk; with a compression thread, written once the next one closes (or any
        other record is written)."""
        if not self._index and not self._bulk:
            return  # schemas/channels only: they stay for the next chunk (like mcap's Writer)
        entries = self._chunk_entries()
        data = self._parts[0] if len(self._parts) == 1 else b"".join(self._parts)  # one slice: no copy
        self._parts = []
        self._size = 0
        self._index = {}
        self._bulk = []
        if self._pool is None:
            self._emit(self._pack(data), entries, len(data))
        else:  # compressed while the next chunks' records are built; written in order
            self._pending.append((self._pool.submit(self._pack, data), entries, len(data)))
            if len(self._pending) > _IN_FLIGHT:
                self.drain(_IN_FLIGHT)

    def _pack(self, data: bytes) -> tuple[int, bytes]:
        return zlib.crc32(data), (data if self._compress is None else self._compress(data))

    def drain(self, keep: int = 0) -> None:
        """Write the chunks being compressed, in order, until at most ``keep`` are left."""
        while len(self._pending) > keep:
            fut, entries, size = self._pending.popleft()
            self._emit(fut.result(), entries, size)

    def close(self) -> None:
        """Stop the compression thread (after :meth:`finish`, or on an error)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _emit(self, packed: tuple[int, bytes], entries: list[tuple[int, np.ndarray]], size: int) -> None:
        from mcap.records import ChunkIndex

        crc, payload = packed
        t_lo = t_hi = None
        n = 0
        for ch, pairs in entries:
            times = pairs[:, 0]
            lo, hi = int(times.min()), int(times.max())
            t_lo = lo if t_lo is None or lo < t_lo else t_lo
            t_hi = hi if t_hi is None or hi > t_hi else t_hi
            self.counts[ch] = self.counts.get(ch, 0) + times.size
            n += times.size
        assert t_lo is not None and t_hi is not None
        comp = self.compression.encode()
        body_len = 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(payload)
        start = self._pos
        self._write(_CHUNK_HEAD.pack(OP_CHUNK, body_len, t_lo, t_hi, size, crc)
                    + struct.pack("<I", len(comp)) + comp + struct.pack("<Q", len(payload)))
        self._write(payload)
        chunk_length = self._pos - start
        offsets: dict[int, int] = {}
        index_start = self._pos
        for ch, pairs in entries:
            offsets[ch] = self._pos
            body = pairs.astype("<u8").tobytes()
            self._write(_MSG_INDEX_HEAD.pack(OP_MESSAGE_INDEX, 6 + len(body), ch, len(body)) + body)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=t_lo, message_end_time=t_hi, chunk_start_offset=start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=self._pos - index_start, compression=self.compression,
            compressed_size=len(payload), uncompressed_size=size))
        self.n_messages += n
        self.t_min = t_lo if self.t_min is None else min(self.t_min, t_lo)
        self.t_max = t_hi if self.t_max is None else max(self.t_max, t_hi)

    # top-level records
    def add_attachment(self, att: Any) -> None:
        from mcap.records import AttachmentIndex

        self.drain()
        b = self._encode(att)
        self.attachment_indexes.append(AttachmentIndex(
            offset=self._pos, length=len(b), log_time=att.log_time, create_time=att.create_time,
            data_size=len(att.data), name=att.name, media_type=att.media_type))
        self._write(b)

    def add_metadata(self, md: Any) -> None:
        from mcap.records import MetadataIndex

        self.drain()
        b = self._encode(md)
        self.metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(b), name=md.name))
        self._write(b)

    def finish(self) -> None:
        """Close the last chunk; write DataEnd, the summary, the footer and the closing magic."""
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        self.finish_chunk()
        self.drain()
        for rec in self._parts:  # schemas/channels after the last message: written at the top level
            self._write(rec)
        self._parts = []
        self._write(self._encode(DataEnd(data_section_crc=self._crc)))
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = []
        stats = Statistics(
            message_count=self.n_messages, schema_count=len(self.schemas), channel_count=len(self.channels),
            attachment_count=len(self.attachment_indexes), metadata_count=len(self.metadata_indexes),
            chunk_count=len(self.chunk_indexes), message_start_time=self.t_min or 0,
            message_end_time=self.t_max or 0,
            channel_message_counts={k: self.counts[k] for k in sorted(self.counts)})
        for opcode, records in (
            (Opcode.SCHEMA, [self.schemas[k] for k in sorted(self.schemas)]),
            (Opcode.CHANNEL, [self.channels[k] for k in sorted(self.channels)]),
            (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self.attachment_indexes),
            (Opcode.METADATA_INDEX, self.metadata_indexes),
        ):
            if records:
                groups.append((int(opcode), b"".join(self._encode(r) for r in records)))
        summary = bytearray()
        offsets = []
        for opcode, blob in groups:
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + len(summary),
                                         group_length=len(blob)))
            summary += blob
        offset_start = summary_start + len(summary)
        for so in offsets:
            summary += self._encode(so)
        prefix = _FOOTER_PREFIX.pack(OP_FOOTER, 20, summary_start, offset_start)
        summary_crc = zlib.crc32(prefix, zlib.crc32(bytes(summary)))
        self._f.write(bytes(summary))
        self._f.write(self._encode(Footer(summary_start=summary_start, summary_offset_start=offset_start,
                                          summary_crc=summary_crc)))
        self._f.write(MAGIC)


# ---------------------------------------------------------------------------------------------
# the new channels


@dataclass(frozen=True, eq=False)
class AddedChannel:
    """A channel to add to the output: one JSON message per tick, a number per field."""

    topic: str
    """The channel's topic, e.g. ``/mcs_replay/roll/mcs`` or ``/mcs_replay/sim/mcs/state``."""
    schema_name: str
    """Its schema's name; channels with the same name share one schema record (so their ``schema`` must be
    the same)."""
    schema: bytes
    """The JSON Schema of its messages."""
    t_ns: np.ndarray
    """Shape (n,), int64, non-decreasing: each message's log time (and publish time), ns; its index is the
    message's sequence number."""
    fields: tuple[str, ...]
    """The messages' keys, in order."""
    arrays: tuple[np.ndarray, ...]
    """One per field, shape (n,): the values (float64; bool and int are written as numbers)."""
    metadata: Mapping[str, str] = field(default_factory=dict)
    """The channel's metadata."""
    nullable: bool = True
    """Write a non-finite value as ``null``; if False it is an :class:`OutputError` (naming the field, the
    tick and ``name``) raised before anything is written."""
    name: str = ""
    """How errors name the channel; default ``channel <topic>``."""
    message_encoding: str = "json"
    """``json``, the only encoding written."""


def _num(x: float) -> str:
    return repr(float(x))


def _selector(source: str, logs: Sequence[str]) -> str:
    """A Signal's selector: its source (``FILE:SELECTOR``) without the log's path."""
    for log in logs:
        if source.startswith(f"{log}:"):
            return source[len(log) + 1 :]
    return source


def pipeline_metadata(result: PipelineResult) -> dict[str, str]:
    """The entries of the ``mcs_replay`` metadata record that describe a filter pipeline's ticks.

    Parameters
    ----------
    result : PipelineResult
        The pipeline's output.

    Returns
    -------
    dict
        ``rate_hz``, ``rate_reason``, ``h0`` and ``ticks`` (their number), as text.
    """
    return {"rate_hz": _num(result.rate.rate_hz), "rate_reason": result.rate.reason,
            "h0": _num(result.grid.h0), "ticks": str(len(result.grid))}


def filter_output_channels(result: PipelineResult, *, logs: Sequence[str] = ()) -> list[AddedChannel]:
    """One channel per signal and filter run: ``/mcs_replay/<signal>/<label>``, messages ``{x, q, qd, qdd}``.

    Schema :data:`FILTER_OUTPUT_SCHEMA_NAME` (``schemas/filter_output.json``), one
    message per tick of the pipeline's grid. Channel metadata: ``signal``,
    ``label``, ``filter``, ``params`` (JSON of the effective parameters), ``h0``
    and ``rate_hz``, ``rate_reason``, ``initial_value`` and ``initial_source``,
    ``selector`` (the setpoint's source without the log's path), ``source``, and
    ``measured``/``spec`` when known. The values must all be finite (JSON has no
    number for the others).

    Parameters
    ----------
    result : PipelineResult
        The grid and, per signal, the held setpoint and every run's q, q̇, q̈.
    logs : sequence of str
        The paths the setpoints' sources may start with (``FILE:SELECTOR``), removed from the
        ``selector`` entry.
    """
    schema = filter_output_schema()
    grid = result.grid
    out = []
    for s in result.signals:
        src = s.pair.setpoint.source
        measured = s.pair.measured
        for run in s.runs:
            meta = {
                "signal": s.name,
                "label": run.label,
                "filter": run.spec.name,
                "params": json.dumps(run.effective, sort_keys=True, default=str),
                "h0": _num(grid.h0),
                "rate_hz": _num(grid.rate_hz),
                "rate_reason": result.rate.reason,
                "initial_value": _num(s.initial.value),
                "initial_source": s.initial.source,
                "selector": _selector(src, logs),
                "source": src,
            }
            if measured is not None:
                meta["measured"] = measured.source
            if run.spec.text:
                meta["spec"] = run.spec.text
            out.append(AddedChannel(
                new_topic(s.name, run.label), FILTER_OUTPUT_SCHEMA_NAME, schema, grid.t_ns,
                ("x", "q", "qd", "qdd"), (s.x, run.output.q, run.output.qd, run.output.qdd), meta,
                nullable=False, name=f"signal {s.name}, filter {run.label}"))
    return out


@dataclass(frozen=True, eq=False)
class _NewChannel:
    id: int
    schema_id: int
    topic: str
    metadata: dict[str, str]
    t_ns: np.ndarray
    fields: tuple[str, ...]
    arrays: tuple[np.ndarray, ...]  # float64, one per field
    nullable: bool  # NaN written as null (else a non-finite value is an error, checked before)


def _new_channels(channels: Sequence[AddedChannel], first_id: int, first_schema: int
                  ) -> tuple[list[_NewChannel], dict[str, tuple[int, bytes]]]:
    """Number the added channels and their schemas; check each before anything is written."""
    schemas: dict[str, tuple[int, bytes]] = {}
    new = []
    for c in channels:
        where = c.name or f"channel {c.topic}"
        if c.schema_name not in schemas:
            schemas[c.schema_name] = (first_schema + len(schemas), c.schema)
        elif schemas[c.schema_name][1] != c.schema:
            raise OutputError(f"two schemas are named {c.schema_name!r}", where=where)
        if c.message_encoding != "json":
            raise OutputError(f"message encoding {c.message_encoding!r}: only json is written", where=where)
        t = np.asarray(c.t_ns)
        if t.dtype != np.int64 or t.ndim != 1 or (t.size > 1 and np.any(np.diff(t) < 0)):
            raise OutputError("t_ns must be int64 ns of shape (n,), in non-decreasing order", where=where)
        if t.size and t[0] < 0:
            raise OutputError(f"t_ns[0] is {int(t[0])} ns: MCAP log times are >= 0", where=where)
        arrays = tuple(np.asarray(a, dtype=np.float64) for a in c.arrays)
        if len(c.fields) != len(arrays) or any(a.shape != t.shape for a in arrays):
            raise OutputError("one array of the ticks' shape per field is needed", where=where)
        if not c.nullable:
            for name, a in zip(c.fields, arrays, strict=True):
                bad = np.flatnonzero(~np.isfinite(a))
                if bad.size:
                    k = int(bad[0])
                    raise OutputError(f"{name} is {float(a[k])!r} at tick {k}: JSON has no number for it",
                                      where=where)
        if first_id + len(new) > 0xFFFF:
            raise OutputError("too many channels: MCAP channel ids are 16-bit")
        new.append(_NewChannel(first_id + len(new), schemas[c.schema_name][0], c.topic, dict(c.metadata), t,
                               tuple(c.fields), arrays, c.nullable))
    return new, schemas


@dataclass(frozen=True, eq=False)
class SourceChannel:
    """A channel of a non-MCAP input (e.g. one ULog topic) written into the output with its own messages."""

    topic: str
    """As for :class:`AddedChannel`."""
    schema_name: str
    """As for :class:`AddedChannel` (channels with the same schema name and schema share one record)."""
    schema: bytes
    """As for :class:`AddedChannel`."""
    metadata: dict[str, str]
    """As for :class:`AddedChannel`."""
    messages: Iterable[tuple[int, bytes]]
    """``(log_time_ns, data)`` in non-decreasing log time; consumed once, while writing. The sequence number
    is the message's place in this iterable."""
    message_encoding: str = "json"
    """``json`` (a ULog's topics), or a bag's ``ros1`` or ``cdr`` (the serialized messages unchanged)."""
    schema_encoding: str = "jsonschema"
    """``jsonschema`` (a ULog's topics), or a bag's ``ros1msg`` or ``ros2msg``."""


def _source_records(channels: Sequence[tuple[int, SourceChannel]]) -> Iterator[tuple[int, int, bytes]]:
    """Every source message as ``(log_time, channel_id, whole record)``, merged in log-time order."""
    pack = MESSAGE_HEAD.pack

    def one(cid: int, ch: SourceChannel) -> Iterator[tuple[int, int, bytes]]:
        last = -1
        for seq, (t, data) in enumerate(ch.messages):
            if t < last:
                raise OutputError(f"channel {ch.topic}: message {seq} has log time {t} ns, before the one "
                                  f"before it ({last} ns)")
            last = t
            yield t, cid, pack(OP_MESSAGE, 22 + len(data), cid, seq & 0xFFFFFFFF, t, t) + data

    return heapq.merge(*(one(cid, ch) for cid, ch in channels), key=lambda m: m[0])


_MSG_HEAD_DTYPE = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"),
                            ("pub", "<u8")])  # a message record's first 31 bytes, packed


def _arrow() -> Any:
    """pyarrow's compute module if importable (it comes with rerun-sdk), else None."""
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
    except ImportError:  # pragma: no cover - rerun-sdk depends on pyarrow
        return None
    return pa, pc


def _arrow_text(pa: Any, pc: Any, a: np.ndarray, nullable: bool = False) -> Any:
    """Shortest round-trip decimal text of each float64 (Arrow's cast, double-conversion ``ToShortest``).

    It writes JavaScript's number format (``0.1``, ``100``, ``1e+21``, ``1e-7``),
    which is valid JSON; ``-0.0`` would come out as ``-0``, which Python's json
    reads as the integer 0, so it is written ``-0.0``.
    """
    text = pc.cast(pa.array(a, type=pa.float64()), pa.string())
    negative_zero = (a == 0) & np.signbit(a)
    if negative_zero.any():
        text = pc.if_else(pa.array(negative_zero), "-0.0", text)
    if nullable:
        bad = ~np.isfinite(a)
        if bad.any():
            text = pc.if_else(pa.array(bad), "null", text)
    return text


def _repr_texts(a: np.ndarray, nullable: bool) -> list[str]:
    """``repr`` of each float64 (shortest round-trip text); NaN/inf as ``null`` when nullable."""
    out = list(map(repr, a.tolist()))
    if nullable:
        for k in np.flatnonzero(~np.isfinite(a)).tolist():
            out[k] = "null"
    return out


def _arrow_records(pa: Any, pc: Any, cid: int, t: np.ndarray, first_seq: int, texts: list,
                   fields: Sequence[str] = ("x", "q", "qd", "qdd")) -> list[bytes]:
    """Whole message records (header + JSON) for ticks ``t``, built by Arrow; one text array per field."""
    return _arrow_record_array(pa, pc, cid, t, first_seq, texts, fields).to_pylist()


def _arrow_record_array(pa: Any, pc: Any, cid: int, t: np.ndarray, first_seq: int, texts: list,
                        fields: Sequence[str]) -> Any:
    """:func:`_arrow_records` as one Arrow binary array (no Python object per message)."""
    pieces: list[Any] = []
    for i, (name, text) in enumerate(zip(fields, texts, strict=True)):
        pieces += [("{" if i == 0 else ",") + json.dumps(name) + ":", text]
    joined = pc.binary_join_element_wise(*pieces, "}", "")
    payload = pc.cast(joined, pa.binary())
    head = np.empty(t.shape[0], _MSG_HEAD_DTYPE)
    head["op"] = OP_MESSAGE
    head["len"] = 22 + pc.binary_length(payload).to_numpy()
    head["ch"] = cid
    head["seq"] = np.arange(first_seq, first_seq + t.shape[0], dtype=np.uint64) & 0xFFFFFFFF
    head["log"] = t
    head["pub"] = t
    heads = pa.FixedSizeBinaryArray.from_buffers(pa.binary(31), t.shape[0], [None, pa.py_buffer(head)])
    return pc.binary_join_element_wise(pc.cast(heads, pa.binary()), payload, b"")


def _run_text(pa: Any, pc: Any, a: np.ndarray, nullable: bool) -> Any:
    """:func:`_arrow_text` of ``a``, each run of bit-identical values formatted once.

    Held setpoints, flags and saturated commands repeat for long runs; the text
    of a value depends on its bits only, so formatting a run's first value and
    repeating its text gives the same strings.
    """
    n = a.shape[0]
    if n < 2:
        return _arrow_text(pa, pc, a, nullable)
    bits = a.view(np.uint64)
    new = np.empty(n, dtype=bool)
    new[0] = True
    np.not_equal(bits[1:], bits[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    if starts.shape[0] > n // 2:  # few repeats: not worth the take
        return _arrow_text(pa, pc, a, nullable)
    text = _arrow_text(pa, pc, a[starts], nullable)
    return text.take(pa.array(np.cumsum(new, dtype=np.int64) - 1))


def _bulk_record_array(pa: Any, pc: Any, cid: int, t: np.ndarray, first_seq: int, texts: list,
                       fields: Sequence[str]) -> Any:
    """The records of :func:`_arrow_record_array` (the same bytes) in one join: header and JSON together."""
    n = t.shape[0]
    keys = [("{" if i == 0 else ",") + json.dumps(name) + ":" for i, name in enumerate(fields)]
    length = np.full(n, 22 + sum(len(k.encode()) for k in keys) + 1, dtype=np.uint64)
    for text in texts:
        length += pc.binary_length(text).to_numpy(zero_copy_only=False).astype(np.uint64)
    head = np.empty(n, _MSG_HEAD_DTYPE)
    head["op"] = OP_MESSAGE
    head["len"] = length
    head["ch"] = cid
    head["seq"] = np.arange(first_seq, first_seq + n, dtype=np.uint64) & 0xFFFFFFFF
    head["log"] = t
    head["pub"] = t
    head_offs = np.arange(0, 31 * (n + 1), 31, dtype=np.int32)
    heads = pa.Array.from_buffers(pa.binary(), n, [None, pa.py_buffer(head_offs), pa.py_buffer(head)])
    pieces: list[Any] = [heads]
    for key, text in zip(keys, texts, strict=True):
        pieces += [pa.scalar(key.encode(), pa.binary()), text.view(pa.binary())]
    pieces.append(pa.scalar(b"}", pa.binary()))
    return pc.binary_join_element_wise(*pieces, pa.scalar(b"", pa.binary()))


def _tick_blocks(t_ns: np.ndarray, channels: Sequence[_NewChannel], *, use_arrow: bool = True
                 ) -> Iterator[tuple[list[int], list]]:
    """Yield the tick messages block by block: ``(ticks_ns, [(channel_id, [record bytes per tick]), ...])``.

    Every number is written as the shortest text that reads back to the same
    float64: by Arrow's vectorized cast when pyarrow is there (about five times
    faster), else by ``repr``; both are valid JSON for every finite float. The
    setpoint's text is computed once per signal and shared by its runs. The
    sequence number is the tick index (mod 2**32).
    """
    arrow = _arrow() if use_arrow else None
    pack = MESSAGE_HEAD.pack
    n = int(t_ns.shape[0])
    for lo in range(0, n, _TICK_BLOCK):
        hi = min(n, lo + _TICK_BLOCK)
        ts = t_ns[lo:hi].tolist()
        cache: dict[tuple[int, bool], Any] = {}  # the same array (a signal's setpoint) is formatted once
        per_channel = []
        for c in channels:
            texts = []
            for a in c.arrays:
                key = (id(a), c.nullable)
                if key not in cache:
                    if arrow is not None:
                        cache[key] = _arrow_text(arrow[0], arrow[1], a[lo:hi], c.nullable)
                    else:
                        cache[key] = _repr_texts(a[lo:hi], c.nullable)
                texts.append(cache[key])
            if arrow is not None:
                recs = _arrow_records(arrow[0], arrow[1], c.id, t_ns[lo:hi], lo, texts, c.fields)
            else:
                seqs = range(lo, hi) if hi <= 0xFFFFFFFF else [k & 0xFFFFFFFF for k in range(lo, hi)]
                fmt = "{" + ",".join(f"{json.dumps(f)}:%s" for f in c.fields) + "}"
                payloads = [(fmt % row).encode() for row in zip(*texts, strict=True)]
                recs = [pack(OP_MESSAGE, 22 + len(p), c.id, k, t, t) + p
                        for k, t, p in zip(seqs, ts, payloads, strict=True)]
            per_channel.append((c.id, recs))
        yield ts, per_channel


class _TickFeed:
    """The tick messages, handed to the output in log-time order as the input's messages pass by."""

    def __init__(self, t_ns: np.ndarray, channels: Sequence[_NewChannel], add: Any):
        self._blocks = _tick_blocks(t_ns, channels)
        self._add = add
        self._ts: list[int] = []
        self._per: list = []
        self._i = 0
        self.next_t = _NEVER
        self._load()

    def _load(self) -> None:
        block = next(self._blocks, None)
        if block is None:
            self._ts, self._per, self.next_t = [], [], _NEVER
        else:
            self._ts, self._per = block
            self.next_t = self._ts[0]
        self._i = 0

    def before(self, limit: int) -> None:
        """Write every pending tick earlier than ``limit`` ns (all of them for ``_NEVER``)."""
        add = self._add
        while self._ts and self.next_t < limit:
            ts, per, i = self._ts, self._per, self._i
            n = len(ts)
            while i < n and ts[i] < limit:
                t = ts[i]
                for cid, recs in per:
                    add(cid, t, recs[i])
                i += 1
            if i == n:
                self._load()
            else:
                self._i = i
                self.next_t = ts[i]


class _Ticks:
    """Every added channel's tick messages, merged by log time; channels on the same ticks share one feed."""

    def __init__(self, channels: Sequence[_NewChannel], add: Any):
        groups: list[tuple[np.ndarray, list[_NewChannel]]] = []
        for c in channels:
            for t, members in groups:
                if t is c.t_ns or np.array_equal(t, c.t_ns):
                    members.append(c)
                    break
            else:
                groups.append((c.t_ns, [c]))
        self._feeds = [_TickFeed(t, members, add) for t, members in groups]
        self.next_t = min((f.next_t for f in self._feeds), default=_NEVER)

    def before(self, limit: int) -> None:
        """Write every pending tick earlier than ``limit`` ns, feed by feed in log-time order."""
        feeds = self._feeds
        if len(feeds) == 1:
            feeds[0].before(limit)
        while len(feeds) > 1:
            i, j = sorted(range(len(feeds)), key=lambda k: feeds[k].next_t)[:2]  # stable: ties in feed order
            if feeds[i].next_t >= min(limit, _NEVER):  # nothing earlier, or every feed done
                break
            # feed i up to the next tick of feed j (at the same time, the feed added first goes first)
            feeds[i].before(min(limit, feeds[j].next_t + (1 if i < j else 0)))
        self.next_t = min((f.next_t for f in feeds), default=_NEVER)


# ---------------------------------------------------------------------------------------------
# the bulk path: the same records in the same order, built and framed from arrays

_BULK_TICKS = 8192  # ticks of one feed built at a time (8 channels: about 6 MB of records) ...
_BULK_RECORDS = 65536  # ... and at most this many records (a feed of many channels takes fewer ticks)
_BULK_INPUT = 8192  # input messages gathered before they are merged with the ticks
_BULK_INPUT_BYTES = 64 << 20  # ... or input bytes (Arrow's binary arrays have 32-bit offsets)


class _Records:
    """Whole message records in output order: record ``k`` is ``data[offs[k]:offs[k + 1]]``."""

    __slots__ = ("ch", "data", "lt", "offs")

    def __init__(self, ch: np.ndarray, lt: np.ndarray, data: Any, offs: np.ndarray):
        self.ch = ch  # (n,) int64 channel ids
        self.lt = lt  # (n,) uint64 log times, ns
        self.data = data  # bytes-like
        self.offs = offs  # (n + 1,) int64

    @classmethod
    def from_arrow(cls, ch: np.ndarray, lt: np.ndarray, arr: Any) -> _Records:
        buffers = arr.buffers()
        offs = np.frombuffer(buffers[1], dtype=np.int32)[arr.offset:arr.offset + len(arr) + 1]
        return cls(ch, lt, buffers[2], offs.astype(np.int64))

    def arrow(self, pa: Any) -> Any:
        """The records as one Arrow binary array (for :func:`_interleave`)."""
        n = self.ch.shape[0]
        base = int(self.offs[0])
        offs = (self.offs - base).astype(np.int32)
        data = memoryview(self.data).cast("B")[base:int(self.offs[n])]
        return pa.Array.from_buffers(pa.binary(), n, [None, pa.py_buffer(offs), pa.py_buffer(data)])

    def __len__(self) -> int:
        return int(self.ch.shape[0])


def _interleave(pa: Any, parts: Sequence[_Records], order: np.ndarray) -> _Records:
    """The records of ``parts`` (concatenated) in ``order`` (indices into the concatenation)."""
    arr = pa.concat_arrays([p.arrow(pa) for p in parts]).take(pa.array(order))
    ch = np.concatenate([p.ch for p in parts])[order]
    lt = np.concatenate([p.lt for p in parts])[order]
    return _Records.from_arrow(ch, lt, arr)


class _BulkFeed:
    """The tick messages of channels on the same ticks, built a range of ticks at a time."""

    def __init__(self, t_ns: np.ndarray, channels: Sequence[_NewChannel], arrow: Any):
        self.t = t_ns.astype(np.uint64)
        self.channels = channels
        self.i = 0  # the first tick not yet handed over
        self.cap = max(1, min(_BULK_TICKS, _BULK_RECORDS // max(1, len(channels))))  # ticks a piece
        self._pa, self._pc = arrow

    @property
    def next_t(self) -> int:
        return int(self.t[self.i]) if self.i < self.t.shape[0] else _NEVER

    def end_before(self, limit: int | None) -> int:
        """The index after the last tick earlier than ``limit`` ns (None: every tick)."""
        n = self.t.shape[0]
        return n if limit is None else int(np.searchsorted(self.t, np.uint64(limit), side="left"))

    def take(self, j: int) -> _Records:
        """The records of ticks ``i .. j - 1``: tick by tick, each tick's channels in order."""
        pa, pc = self._pa, self._pc
        lo, hi = self.i, j
        self.i = j
        t = self.t[lo:hi]
        m = hi - lo
        cache: dict[tuple[int, bool], Any] = {}
        per = []
        for c in self.channels:
            texts = []
            for a in c.arrays:
                key = (id(a), c.nullable)
                if key not in cache:
                    cache[key] = _run_text(pa, pc, a[lo:hi], c.nullable)
                texts.append(cache[key])
            per.append(_bulk_record_array(pa, pc, c.id, t, lo, texts, c.fields))
        k = len(self.channels)
        ch = np.repeat(np.array([[c.id for c in self.channels]], dtype=np.int64), m, axis=0).ravel()
        lt = np.repeat(t, k)
        if k == 1:
            return _Records.from_arrow(ch, lt, per[0])
        order = (np.arange(m)[:, None] + m * np.arange(k)[None, :]).ravel()
        return _Records.from_arrow(ch, lt, pa.concat_arrays(per).take(pa.array(order)))


class _BulkTicks:
    """Every added channel's tick messages merged by log time (as :class:`_Ticks` hands them over), in
    pieces of at most :data:`_BULK_TICKS` ticks (and :data:`_BULK_RECORDS` records) per feed."""

    def __init__(self, channels: Sequence[_NewChannel], arrow: Any):
        groups: list[tuple[np.ndarray, list[_NewChannel]]] = []
        for c in channels:
            for t, members in groups:
                if t is c.t_ns or np.array_equal(t, c.t_ns):
                    members.append(c)
                    break
            else:
                groups.append((c.t_ns, [c]))
        self._pa = arrow[0]
        self._feeds = [_BulkFeed(t, members, arrow) for t, members in groups]

    @property
    def next_t(self) -> int:
        return min((f.next_t for f in self._feeds), default=_NEVER)

    def take_before(self, limit: int | None) -> _Records | None:
        """The next piece of the pending ticks earlier than ``limit`` ns (None: no limit), or None."""
        feeds = self._feeds
        ends = [min(f.end_before(limit), f.i + f.cap) for f in feeds]
        capped = [f.t[e] for f, e in zip(feeds, ends, strict=True) if e < f.end_before(limit)]
        if capped:  # a feed stops short of the limit: the others stop before its first tick left
            cut = int(min(capped))
            ends = [min(e, f.end_before(cut)) for f, e in zip(feeds, ends, strict=True)]
        if capped and all(e == f.i for f, e in zip(feeds, ends, strict=True)):
            # every tick left is at the cut or later: the first feed in merge order (earliest next tick,
            # then the one added first) hands over its ticks at that time, as many as a piece takes
            f = min(feeds, key=lambda g: g.next_t)  # min() keeps the first of equal keys
            same = int(np.searchsorted(f.t, f.t[f.i], side="right"))
            return f.take(min(same, f.i + f.cap, f.end_before(limit)))
        parts = [f.take(e) for f, e in zip(feeds, ends, strict=True) if e > f.i]
        if not parts:
            return None
        if len(parts) == 1:
            return parts[0]
        # stable by log time: at the same time the feed added first goes first, then its tick's channels
        times = np.concatenate([p.lt for p in parts])
        return _interleave(self._pa, parts, np.argsort(times, kind="stable"))


class _BulkMerge:
    """Input (or source) messages gathered in batches and merged with the ticks in bulk.

    A tick goes just before the first message with a later log time, as in the
    message-by-message path; what is merged goes to the output through
    :meth:`_Out.add_records`.
    """

    def __init__(self, out: _Out, ticks: _BulkTicks, pa: Any):
        self._out = out
        self._ticks = ticks
        self._pa = pa
        self.ch: list[int] = []
        self.lt: list[int] = []
        self.recs: list[bytes] = []
        self.size = 0  # bytes gathered

    def add(self, ch: int, lt: int, rec: bytes) -> None:
        self.ch.append(ch)
        self.lt.append(lt)
        self.recs.append(rec)
        self.size += len(rec)
        if len(self.recs) >= _BULK_INPUT or self.size >= _BULK_INPUT_BYTES:
            self.flush()

    def add_batch(self, ch: np.ndarray, lt: np.ndarray, data: Any, offs: np.ndarray) -> None:
        """Add consecutive whole records ``data[offs[k]:offs[k + 1]]`` (an ``MSGS`` event of ``iter_mcap``)
        after the messages gathered; the same as :meth:`add` of each, in order."""
        self.flush()
        n = ch.shape[0]
        lo = 0
        while lo < n:  # pieces of at most _BULK_INPUT_BYTES (Arrow's 32-bit offsets), at least one record
            hi = int(np.searchsorted(offs, offs[lo] + _BULK_INPUT_BYTES, side="right")) - 1
            hi = min(n, max(hi, lo + 1))
            self._merge(_Records(ch[lo:hi], lt[lo:hi], data, offs[lo:hi + 1]))
            lo = hi

    def flush(self) -> None:
        """Write the gathered messages and every tick before them."""
        if not self.recs:
            return
        n = len(self.recs)
        offs = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.fromiter(map(len, self.recs), dtype=np.int64, count=n), out=offs[1:])
        inputs = _Records(np.array(self.ch, dtype=np.int64), np.array(self.lt, dtype=np.uint64),
                          b"".join(self.recs), offs)
        self.ch, self.lt, self.recs, self.size = [], [], [], 0
        self._merge(inputs)

    def _merge(self, inputs: _Records) -> None:
        """Write input records and every tick before them, merged."""
        n = len(inputs)
        running = np.maximum.accumulate(inputs.lt)
        limit = int(running[-1])
        done = 0  # inputs written so far
        while self._ticks.next_t < limit:
            piece = self._ticks.take_before(limit)
            if piece is None:
                break
            first_after = np.searchsorted(running, piece.lt, side="right") - done  # per tick
            upto = done + int(first_after[-1])  # the inputs before this piece's last tick
            k = upto - done
            m = len(piece)
            order = np.empty(m + k, dtype=np.int64)
            order[np.arange(m) + first_after] = k + np.arange(m)
            order[np.arange(k) + np.searchsorted(first_after, np.arange(k), side="right")] = np.arange(k)
            if k == 0:
                self._add(piece)
            else:
                self._add(_interleave(self._pa, [_slice(inputs, done, upto), piece], order))
            done = upto
        if done < n:
            self._add(_slice(inputs, done, n))

    def ticks_before(self, limit: int | None) -> None:
        """Write every pending tick earlier than ``limit`` ns (None: all)."""
        self.flush()
        while True:
            piece = self._ticks.take_before(limit)
            if piece is None:
                return
            self._add(piece)

    def _add(self, r: _Records) -> None:
        self._out.add_records(r.ch, r.lt, r.data, r.offs)


def _slice(r: _Records, lo: int, hi: int) -> _Records:
    return _Records(r.ch[lo:hi], r.lt[lo:hi], r.data, r.offs[lo:hi + 1])


# ---------------------------------------------------------------------------------------------
# the input's ids


@dataclass
class _InputIds:
    profile: str
    library: str
    max_schema: int
    max_channel: int
    from_summary: bool


def _first_header(path: Path, src: str | None) -> tuple[str, str]:
    for ev in iter_mcap(path, source=src):
        if ev[0] == RECORD and type(ev[1]).__name__ == "Header":
            return ev[1].profile, ev[1].library
        break
    return "", ""


def _summary_ids(path: Path) -> tuple[int, int] | None:
    """The input's largest schema and channel id from its summary, if the summary lists them all."""
    try:
        with path.open("rb") as f:
            summary = read_summary(f, path.stat().st_size)
    except OSError:  # any trouble: fall back to reading the whole file
        return None
    if summary is None or not summary[0x0B]:
        return None
    schemas = {r.id for r in summary[0x03]}
    channels = {r.id for r in summary[0x04]}
    stats = summary[0x0B][0]
    if len(schemas) != stats.schema_count or len(channels) != stats.channel_count:
        return None
    if not set(stats.channel_message_counts) <= channels:
        return None
    return max(schemas, default=0), max(channels, default=0)


def _input_ids(path: Path, src: str | None, *, use_summary: bool = True, recover: bool = False) -> _InputIds:
    profile, library = _first_header(path, src)
    if use_summary:
        ids = _summary_ids(path)
        if ids is not None:
            return _InputIds(profile, library, ids[0], ids[1], True)
    max_schema = max_channel = 0
    for ev in iter_mcap(path, source=src, recover=Recovery() if recover else None):
        if ev[0] == MSG:
            if ev[1] > max_channel:
                max_channel = ev[1]
            continue
        kind = type(ev[1]).__name__
        if kind == "Schema":
            max_schema = max(max_schema, ev[1].id)
        elif kind == "Channel":
            max_channel = max(max_channel, ev[1].id)
            max_schema = max(max_schema, ev[1].schema_id)
    return _InputIds(profile, library, max_schema, max_channel, False)


class _SummaryWrong(Exception):
    """The input's summary did not list an id the data section uses: redo with a full first pass."""


# ---------------------------------------------------------------------------------------------
# the entry point


def write_augmented_mcap(out_path: Path, channels: Sequence[AddedChannel] | PipelineResult, *,
                         input_path: Path | None, command_line: Sequence[str], version: str,
                         run_metadata: Mapping[str, str] | None = None,
                         extra_metadata: Mapping[str, str] | None = None,
                         compression: str = "zstd", chunk_size: int = 1 << 20,
                         extra_records: Sequence[tuple[str, Mapping[str, str]]] = (),
                         source_channels: Sequence[SourceChannel] = (), recover: bool = False,
                         bulk: bool = True) -> int:
    """Write ``out_path``: the input MCAP's records unchanged plus the added channels.

    The input is streamed once (twice if its summary does not list every schema
    and channel id): schemas and channels keep their ids, names, encodings,
    metadata and data; messages keep channel id, sequence, log_time,
    publish_time and data bytes; attachments and metadata records are copied.
    Each :class:`AddedChannel` becomes a channel (message encoding ``json``, its
    JSON Schema, ids above the input's) with one message per tick at log_time =
    publish_time = the tick, sequence = tick index; the numbers are written as
    the shortest text that reads back to the same float64. A metadata record
    ``mcs_replay`` holds the version, the command line (JSON list), the
    ``run_metadata``, the added topics (``channels``, a JSON list), the input's
    profile and library, and ``extra_metadata``. The file is chunked, with
    message indexes, statistics, repeated schemas and channels,
    chunk/attachment/metadata indexes and summary offsets.

    Parameters
    ----------
    out_path : Path
        Where to write (the caller makes this atomic).
    channels : sequence of AddedChannel, or PipelineResult
        The channels to add, in order. A filter pipeline's result stands for its
        :func:`filter_output_channels` (the setpoints' paths ``input_path`` and
        ``extra_metadata["input"]`` taken off their selectors), with
        :func:`pipeline_metadata` first in ``run_metadata``.
    input_path : Path or None
        The input MCAP; None (e.g. for CSV or ULog input) writes only ``source_channels``, the
        added channels and the metadata.
    command_line : sequence of str
        The command line, stored in the ``mcs_replay`` metadata record.
    version : str
        The mcs-replay version, stored in the metadata record and the header's library.
    run_metadata : mapping of str to str, optional
        What produced the added channels (e.g. :func:`pipeline_metadata`), stored in the
        ``mcs_replay`` record after the command line.
    extra_metadata : mapping of str to str, optional
        More entries for the ``mcs_replay`` metadata record, last.
    compression : str
        Chunk compression: ``"zstd"`` (default), ``"lz4"`` or ``""`` (none).
    chunk_size : int
        Uncompressed bytes after which a chunk is closed (default 1 MiB).
    extra_records : sequence of (str, mapping)
        More metadata records, as (name, metadata).
    source_channels : sequence of SourceChannel
        Without ``input_path``: the input's own channels (e.g. a ULog's topics), written first
        (schema and channel ids from 1) with their messages merged by log time with the ticks.
    recover : bool
        If the input is damaged, copy its intact records (every one before the
        damage; see :func:`~mcs_replay.io.mcap_records.iter_mcap`) and add a metadata
        record ``mcs_replay.recovery`` saying where the damage is and what was
        lost; the output is a valid MCAP. Without it a damaged input is an error.
    bulk : bool
        Build, merge and frame the messages from arrays (default; needs pyarrow). False
        takes them one by one, the plain reference path: the file is the same, byte for byte.

    Returns
    -------
    int
        The number of messages written (input messages plus tick messages).

    Raises
    ------
    InputError
        If the input MCAP is truncated or corrupt (the message names the byte offset).
    OutputError
        If the output cannot be written, or an added channel is malformed or holds a
        non-finite value it may not (see :class:`AddedChannel`).
    """
    out_path = Path(out_path)
    src = None if input_path is None else str(input_path)
    if input_path is not None and source_channels:
        raise ValueError("source_channels are for a non-MCAP input: give input_path=None")
    if not isinstance(channels, Sequence):  # a PipelineResult
        logs = [str(x) for x in (input_path, (extra_metadata or {}).get("input")) if x is not None]
        run_metadata = {**pipeline_metadata(channels), **(run_metadata or {})}
        channels = filter_output_channels(channels, logs=logs)
    args = (out_path, channels, input_path, src, command_line, version, run_metadata or {},
            extra_metadata or {}, compression, chunk_size, extra_records, source_channels, recover, bulk)
    with paused_gc():
        ids = None if input_path is None else _input_ids(Path(input_path), src, recover=recover)
        try:
            return _write(ids, *args)
        except _SummaryWrong:
            assert input_path is not None
            return _write(_input_ids(Path(input_path), src, use_summary=False, recover=recover), *args)


def _write(ids: _InputIds | None, out_path: Path, channels: Sequence[AddedChannel], input_path: Path | None,
           src: str | None, command_line: Sequence[str], version: str, run_metadata: Mapping[str, str],
           extra_metadata: Mapping[str, str], compression: str, chunk_size: int,
           extra_records: Sequence[tuple[str, Mapping[str, str]]], source_channels: Sequence[SourceChannel],
           recover: bool, bulk: bool = True) -> int:
    from mcap.records import Attachment, Channel, Metadata, Schema

    src_schemas: dict[tuple[str, bytes, str], int] = {}
    for sc in source_channels:
        src_schemas.setdefault((sc.schema_name, sc.schema, sc.schema_encoding), len(src_schemas) + 1)
    src_channels = [(k + 1, sc) for k, sc in enumerate(source_channels)]
    if len(src_channels) >= 0xFFFF or len(src_schemas) >= 0xFFFF:
        raise OutputError("the input has too many channels: MCAP ids are 16-bit", source=str(out_path))
    schema_id = 1 + len(src_schemas) if ids is None else ids.max_schema + 1
    first_channel = 1 + len(src_channels) if ids is None else ids.max_channel + 1
    if schema_id > 0xFFFF:
        raise OutputError("the input uses every schema id: MCAP schema ids are 16-bit", source=str(out_path))
    new, new_schemas = _new_channels(channels, first_channel, schema_id)
    if schema_id + len(new_schemas) - 1 > 0xFFFF:
        raise OutputError("too many schemas: MCAP schema ids are 16-bit", source=str(out_path))
    meta = {"version": version, "command_line": json.dumps(list(command_line)),
            **{str(k): str(v) for k, v in run_metadata.items()},
            "channels": json.dumps([c.topic for c in new])}
    if ids is not None:
        meta["input_profile"] = ids.profile
        meta["input_library"] = ids.library
    meta.update({str(k): str(v) for k, v in extra_metadata.items()})
    try:
        f = out_path.open("wb")
    except OSError as e:
        raise OutputError(f"cannot write: {e.strerror}", source=str(out_path)) from None
    try:
        with f:
            out = _Out(f, compression=compression, chunk_size=chunk_size, threaded=bulk)
            try:
                out.start(ids.profile if ids is not None else "", f"mcs-replay/{version}")
                out.add_metadata(Metadata(name="mcs_replay", metadata=meta))
                for name, record in extra_records:
                    out.add_metadata(Metadata(name=name,
                                              metadata={str(k): str(v) for k, v in record.items()}))
                for name, (sid, data) in new_schemas.items():
                    out.add_schema(Schema(id=sid, name=name, encoding="jsonschema", data=data))
                for (name, data, encoding), sid in src_schemas.items():
                    out.add_schema(Schema(id=sid, name=name, encoding=encoding, data=data))
                for cid, sc in src_channels:
                    sid = src_schemas[(sc.schema_name, sc.schema, sc.schema_encoding)]
                    out.add_channel(Channel(id=cid, topic=sc.topic, message_encoding=sc.message_encoding,
                                            schema_id=sid,
                                            metadata=dict(sc.metadata)))
                for c in new:
                    out.add_channel(Channel(id=c.id, topic=c.topic, message_encoding="json",
                                            schema_id=c.schema_id, metadata=c.metadata))
                arrow = _arrow() if bulk else None
                merge = None if arrow is None else _BulkMerge(out, _BulkTicks(new, arrow), arrow[0])
                if merge is None:
                    add = out.add_message
                    ticks: Any = _Ticks(new, add)
                    flush = _nothing
                else:  # gathered, merged with the ticks and framed in bulk
                    add, flush = merge.add, merge.flush
                    ticks = _NoTicks
                if input_path is not None:
                    summary: dict[type, dict[int, Any]] = {Schema: {}, Channel: {}}
                    first_id = {Schema: schema_id, Channel: first_channel}
                    copy = {Schema: out.add_schema, Channel: out.add_channel}
                    recovery = Recovery() if recover else None
                    batches = merge is not None
                    for ev in iter_mcap(Path(input_path), source=src, recover=recovery, bulk=batches):
                        if ev[0] == MSGS:
                            chs = ev[2]
                            if int(chs.max()) >= first_channel:
                                _collision(ids, "channel", int(chs[int(np.argmax(chs >= first_channel))]))
                            merge.add_batch(chs, ev[3], ev[1], ev[4])  # type: ignore[union-attr]
                            continue
                        if ev[0] == MSG:
                            _, ch, lt, buf, a, b = ev
                            if lt > ticks.next_t:  # ticks before this message go first
                                ticks.before(lt)
                            if ch >= first_channel:
                                _collision(ids, "channel", ch)
                            add(ch, lt, buf[a:b])
                            continue
                        flush()
                        rec, in_summary = ev[1], ev[3]
                        kind = type(rec)
                        if kind is Schema or kind is Channel:
                            if rec.id >= first_id[kind]:
                                _collision(ids, kind.__name__.lower(), rec.id)
                            if in_summary:
                                summary[kind].setdefault(rec.id, rec)
                            else:
                                copy[kind](rec)
                        elif kind is Attachment:
                            out.add_attachment(rec)
                        elif kind is Metadata and not in_summary:
                            out.add_metadata(rec)
                    flush()
                    # schemas/channels only the input's summary had: keep them in the output's summary
                    for k, s in summary[Schema].items():
                        out.schemas.setdefault(k, s)
                    for k, c in summary[Channel].items():
                        out.channels.setdefault(k, c)
                    if recovery is not None and recovery.damaged:
                        out.add_metadata(Metadata(name="mcs_replay.recovery", metadata=recovery.metadata()))
                for lt, cid, rec in _source_records(src_channels):
                    if lt > ticks.next_t:
                        ticks.before(lt)
                    add(cid, lt, rec)
                if merge is None:
                    ticks.before(_NEVER + 1)  # the rest
                else:
                    merge.ticks_before(None)
                out.finish()
                return out.n_messages
            finally:
                out.close()
    except OSError as e:
        raise OutputError(f"cannot write: {e.strerror or e}", source=str(out_path)) from None


def _nothing() -> None:
    pass


class _NoTicks:
    """The bulk path's stand-in for :class:`_Ticks` in the input loop: its merge places the ticks."""

    next_t = _NEVER + 1


def _collision(ids: _InputIds | None, what: str, ident: int) -> None:
    if ids is not None and ids.from_summary:
        raise _SummaryWrong(what, ident)
    raise InputError(f"the input uses {what} id {ident}, which a first pass over it did not see "
                     "(did the file change while being read?)")
