"""The damage-tolerant MCAP record stream: framing, CRCs, recovery, decompression limits.

:func:`iter_mcap` is the one way this package reads an MCAP file: the signal
reader (:mod:`.mcap_reader`), ``info`` (:mod:`.mcap_info`) and the writer
(:mod:`.mcap_writer`, which copies the input's records) all stream through it.

One streaming pass per call. Top-level records are framed here against the
file's size (a length past the end of the file is reported, never allocated)
and parsed with the record classes of :mod:`mcap.records`; chunks are
decompressed a piece at a time, CRC-checked and split here, so that messages
on channels nobody asked for cost one ``struct.unpack_from`` and are never
turned into objects. (The seeking ``make_reader(...).iter_messages()`` of
mcap 1.6 fails with a bare ``KeyError`` on about a quarter of the conformance
files; this stream reads them all.) Every problem with the file becomes an
:class:`~mcs_replay.exceptions.InputError` naming the file and the byte
offset or record; with a :class:`Recovery` (``--recover``) the stream stops
at the first damage instead and says what was lost.
"""

from __future__ import annotations

import contextlib
import gc
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any

from ..exceptions import InputError, McsReplayError

__all__ = ["MAGIC", "MESSAGE_DATA_OFFSET", "MESSAGE_HEAD", "MSG", "MSGS", "OP_CHANNEL", "OP_CHUNK",
           "OP_FOOTER", "OP_MESSAGE", "OP_MESSAGE_INDEX", "OP_SCHEMA", "RECORD", "Recovery", "iter_mcap",
           "paused_gc", "read_summary"]

MSG = 0
"""Event kind of :func:`iter_mcap`: a message."""
RECORD = 1
"""Event kind of :func:`iter_mcap`: any other record."""
MSGS = 2
"""Event kind of :func:`iter_mcap` with ``bulk=True``: consecutive messages of a chunk, as arrays."""

MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes an MCAP file starts and ends with."""
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A message record's first 31 bytes: opcode, length, channel id, sequence, log time, publish time."""
MESSAGE_DATA_OFFSET = MESSAGE_HEAD.size
"""Where a message's data starts inside its record: right after :data:`MESSAGE_HEAD`."""
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
"""Opcodes of the records this package frames itself."""

_HDR = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time: bytes 9..23 of a message record
_MAX_CHUNK = 4 << 30  # uncompressed bytes of one chunk (mcap's own default record size limit)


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


_OP_NAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message", 0x06: "Chunk",
             0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment", 0x0A: "AttachmentIndex",
             0x0B: "Statistics", 0x0C: "Metadata", 0x0D: "MetadataIndex", 0x0E: "SummaryOffset",
             0x0F: "DataEnd"}
_CHUNK_FIXED = struct.Struct("<QQQII")  # start, end, uncompressed size, CRC, compression length
_PIECE = 1 << 20  # decompressed bytes per step: a chunk is never allocated at the size it claims
_BULK_AFTER = 1 << 18  # bulk: chunks are framed by the compiled loop once the file has shown this many bytes
_ONE_CALL = 64 << 20  # a chunk up to this size whose frame states the size it claims: one call, not pieces


def _record_name(op: int) -> str:
    return _OP_NAMES.get(op, f"unknown (opcode {op:#04x})")


class _Damage(Exception):
    """Raised inside :func:`iter_mcap`: the file is damaged at ``offset``; the message says how."""

    def __init__(self, message: str, offset: int, *, where: str | None = None, fatal: bool = False):
        super().__init__(message)
        self.message = message
        self.offset = offset
        self.where = where
        self.fatal = fatal  # even --recover cannot go on


@dataclass
class Recovery:
    """What :func:`iter_mcap` found when it stopped at damage instead of raising (``--recover``)."""

    error: InputError | None = None
    """The error a normal read would have raised; None while the file reads cleanly."""
    offset: int = 0
    """Byte offset of the first damaged record."""
    size: int = 0
    """The file's size, bytes."""
    messages: int = 0
    """Messages handed over (every one before the damage)."""
    last_log_time: int | None = None
    """The largest log time handed over, ns."""
    first_log_time: int | None = None
    """The smallest log time handed over, ns."""
    summary_messages: int | None = None
    """The message count the file's summary states, if the summary could be read and checked."""
    data_intact: bool = False
    """True if the damage is after the data section (summary, footer): no message was lost."""
    unchecked: int = 0
    """Messages handed over that no CRC of their own protects (outside chunks, or in chunks without a CRC).
    They are trusted only when the file is cut short (truncated), not when it is corrupt further on."""

    @property
    def damaged(self) -> bool:
        """True if the read stopped at damage."""
        return self.error is not None

    @property
    def messages_lost(self) -> int | None:
        """Messages the file held past the damage: 0 if the data section was intact, None if unknown."""
        if self.data_intact:
            return 0
        if self.summary_messages is None:
            return None
        return max(0, self.summary_messages - self.messages)

    def note(self) -> str:
        """One sentence for the user: where the damage is and what was lost."""
        assert self.error is not None
        what = self.error.message if self.error.where is None else f"{self.error.where}: {self.error.message}"
        last = "no message" if self.last_log_time is None else f"the last at log_time {self.last_log_time} ns"
        if self.first_log_time is not None and self.last_log_time is not None:
            last += f" (t = {(self.last_log_time - self.first_log_time) / 1e9:.6g} s)"
        if self.data_intact:
            lost = "no message lost (the damage is after the data section)"
        else:
            n = self.messages_lost
            lost = (f"{self.size - self.offset} bytes lost (byte {self.offset} to the end of the file), "
                    + ("the number of messages lost is unknown (no readable summary)" if n is None
                       else f"{n} of the summary's {self.summary_messages} messages lost"))
        if self.unchecked:
            last += f"; {self.unchecked} of them outside CRC-checked chunks"
        return f"recovered {self.messages} message(s), {last}; {lost}; the damage: {what}"

    def metadata(self) -> dict[str, str]:
        """The recovery as string entries for an output's metadata record."""
        n = self.messages_lost
        return {
            "recovered": "true",
            "recovery_note": self.note(),
            "recovery_damage_offset": str(self.offset),
            "recovery_bytes_lost": "0" if self.data_intact else str(self.size - self.offset),
            "recovery_messages_recovered": str(self.messages),
            "recovery_messages_lost": "unknown" if n is None else str(n),
            "recovery_last_log_time_ns": "" if self.last_log_time is None else str(self.last_log_time),
        }


def _decompress(chunk: Any, offset: int, source: str) -> bytes:
    """Return a chunk's records, decompressed and checked against its CRC.

    The output grows a piece (1 MiB) at a time and decompression stops as soon
    as it exceeds the size the chunk claims, so a chunk that lies about its size
    (a decompression bomb, or a corrupt size field) costs at most its real size
    plus a piece, never the claimed size. A chunk of at most 64 MiB whose zstd or
    LZ4 frame states the size the chunk claims is decompressed in one call (the
    same bytes; anything that call refuses goes through the pieces, which say why).
    """
    where = f"Chunk record at byte {offset}"
    comp = chunk.compression
    claim = chunk.uncompressed_size
    if claim > _MAX_CHUNK:
        raise InputError(f"the chunk claims {claim} bytes uncompressed, more than the "
                         f"{_MAX_CHUNK >> 30} GiB this reader accepts (corrupt?)", source=source, where=where)
    try:
        if comp == "":
            data = chunk.data
        elif comp == "zstd":
            import zstandard

            data = None
            if claim <= _ONE_CALL:  # the frame says the size the chunk says: decompressed in one call
                try:
                    if zstandard.get_frame_parameters(chunk.data).content_size == claim:
                        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=claim)
                except Exception:  # the piecewise read below says what is wrong
                    data = None
            if data is not None:
                return _checked(data, chunk, source, where)
            parts: list[bytes] = []
            got = 0
            for piece in zstandard.ZstdDecompressor().read_to_iter(chunk.data, read_size=_PIECE,
                                                                    write_size=_PIECE):
                parts.append(piece)
                got += len(piece)
                if got > claim:
                    break
            data = b"".join(parts)
            del parts
        elif comp == "lz4":
            import lz4.frame

            data = None
            if claim <= _ONE_CALL:
                try:
                    if lz4.frame.get_frame_info(chunk.data).get("content_size") == claim:
                        data = lz4.frame.decompress(chunk.data)
                except Exception:  # the piecewise read below says what is wrong
                    data = None
            if data is not None and len(data) == claim:
                return _checked(data, chunk, source, where)
            d = lz4.frame.LZ4FrameDecompressor()
            parts = [d.decompress(chunk.data, max_length=_PIECE)]
            got = len(parts[0])
            while not d.needs_input and not d.eof and got <= claim:
                parts.append(d.decompress(b"", max_length=_PIECE))
                got += len(parts[-1])
            if got <= claim and not d.eof:
                raise ValueError("the LZ4 frame ends early")
            data = b"".join(parts)
            del parts
        else:
            raise InputError(f"unsupported chunk compression {comp!r}", source=source, where=where)
    except McsReplayError:
        raise
    except Exception as e:  # decompressors raise their own types (ZstdError, RuntimeError, ...)
        raise InputError(f"cannot decompress the {comp} chunk: {e}", source=source, where=where) from None
    return _checked(data, chunk, source, where)


def _checked(data: bytes, chunk: Any, source: str, where: str) -> bytes:
    """A chunk's decompressed data, checked against the size and CRC its header states."""
    claim = chunk.uncompressed_size
    if len(data) != claim:
        got = f"more than {claim}" if len(data) > claim else str(len(data))
        raise InputError(f"the chunk decompresses to {got} bytes, its header says {claim} (corrupt)",
                         source=source, where=where)
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise InputError(f"CRC mismatch: the chunk's data has CRC {crc:#010x}, its header says "
                             f"{chunk.uncompressed_crc:#010x} (corrupt)", source=source, where=where)
    return data


_STRICT: list[Any] = []  # the strict stream class, built on first use (mcap is imported lazily)


def _strict_stream(data: bytes) -> Any:
    """A ReadDataStream over one record's bytes that raises instead of returning a short read."""
    if not _STRICT:
        from mcap.data_stream import ReadDataStream
        from mcap.exceptions import EndOfFile

        class _Strict(ReadDataStream):
            def read(self, length: int) -> bytes:
                out = super().read(length)
                if len(out) != length:
                    raise EndOfFile(f"a field needs {length} bytes, the record has {len(out)} left")
                return out

        _STRICT.append(_Strict)
    return _STRICT[0](BytesIO(data))


def _read_inner(cls: Any, data: bytes, start: int, end: int) -> Any:
    return cls.read(_strict_stream(data[start + 9 : end]))


def _parse_chunk(body: bytes) -> tuple[Any, int]:
    from mcap.records import Chunk

    t0, t1, usize, crc, clen = _CHUNK_FIXED.unpack_from(body, 0)
    pos = _CHUNK_FIXED.size
    if pos + clen + 8 > len(body):
        raise struct.error(f"its compression name ({clen} bytes) runs past the record's end")
    comp = body[pos : pos + clen].decode("utf-8")
    pos += clen
    (dlen,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    if pos + dlen > len(body):
        raise struct.error(f"its data ({dlen} bytes) runs past the record's end "
                           f"({len(body) - pos} bytes left)")
    return Chunk(compression=comp, data=body[pos : pos + dlen], message_end_time=t1, message_start_time=t0,
                 uncompressed_crc=crc, uncompressed_size=usize), pos + dlen


def _record_classes() -> dict[int, Any]:
    from mcap import records as r

    return {0x01: r.Header, 0x02: r.Footer, 0x03: r.Schema, 0x04: r.Channel, 0x08: r.ChunkIndex,
            0x09: r.Attachment, 0x0A: r.AttachmentIndex, 0x0B: r.Statistics, 0x0C: r.Metadata,
            0x0D: r.MetadataIndex, 0x0E: r.SummaryOffset, 0x0F: r.DataEnd}


def read_summary(f: Any, size: int, *, below: int = 1) -> dict[int, list[Any]] | None:
    """The Schema, Channel and Statistics records of an MCAP file's summary section, if it can be believed.

    Only a summary that a sound Footer (followed by the closing magic) points to,
    that starts at or after ``below`` (past a damage, say) and whose CRC matches
    (or is 0) is believed; any trouble gives None, never an error.

    Parameters
    ----------
    f : binary file
        The MCAP file, open for reading (seekable).
    size : int
        The file's size, bytes.
    below : int
        The smallest byte offset the summary may start at.

    Returns
    -------
    dict or None
        Opcode (``0x03`` Schema, ``0x04`` Channel, ``0x0B`` Statistics) -> the
        ``mcap.records`` objects of that kind, in file order.
    """
    from mcap.records import Channel, Schema, Statistics

    classes = {OP_SCHEMA: Schema, OP_CHANNEL: Channel, 0x0B: Statistics}
    try:
        if size < 8 + 9 + 20 + 8 + 8:
            return None
        f.seek(size - 8 - 29)
        tail = f.read(37)
        if tail[29:] != MAGIC:
            return None
        op, length, s_start, _s_off, s_crc = struct.unpack_from("<BQQQI", tail, 0)
        if op != OP_FOOTER or length != 20 or not below <= s_start < size - 37:
            return None
        f.seek(s_start)
        blob = f.read(size - 37 - s_start)
        if s_crc != 0 and zlib.crc32(tail[:25], zlib.crc32(blob)) != s_crc:
            return None
        out: dict[int, list[Any]] = {op: [] for op in classes}
        pos = 0
        while pos + 9 <= len(blob):
            op, length = _HDR.unpack_from(blob, pos)
            end = pos + 9 + length
            if end > len(blob):
                return None
            cls = classes.get(op)
            if cls is not None:
                out[op].append(_read_inner(cls, blob, pos, end))
            pos = end
    except (OSError, *_corrupt_errors()):
        return None
    return out


def _summary_message_count(f: Any, size: int, below: int) -> int | None:
    """The message count the file's Statistics record states, if :func:`read_summary` believes the summary."""
    summary = read_summary(f, size, below=below)
    if not summary or not summary[0x0B]:
        return None
    return int(summary[0x0B][0].message_count)


def _ends_with_magic(f: Any, size: int) -> bool:
    """True if the file ends with the MCAP magic (so it was not cut short)."""
    try:
        f.seek(max(0, size - 8))
        return f.read(8) == MAGIC and size >= 16
    except OSError:  # pragma: no cover
        return False


def iter_mcap(path: Path, *, source: str | None = None, recover: Recovery | None = None,
              bulk: bool = False) -> Iterator[tuple]:
    """Stream every record of an MCAP file, chunks opened, in file order.

    Every record is framed against the file's size before it is read (a length
    past the end of the file is reported, never allocated); chunks are
    decompressed a piece at a time and checked against their CRC; attachment,
    data section and summary CRCs are checked when they are not 0; a record's
    fields must fit in its length.

    Parameters
    ----------
    path : Path
        The MCAP file.
    source : str, optional
        How to name the file in errors (default ``str(path)``).
    recover : Recovery, optional
        Stop at the first damage instead of raising, and fill this in (where the
        damage is, what was handed over, what the summary says was lost). Every
        message yielded is from before the damage: a chunk's messages are yielded
        only once the whole chunk is decompressed, CRC-checked and framed. Damage
        before the first message, or a data-section CRC mismatch that cannot be
        pinned on one record (the file has records outside chunks that no CRC of
        their own protects), is raised all the same.
    bulk : bool
        Hand over the messages of a chunk as arrays (``MSGS`` events, framed by a
        compiled loop, :func:`~mcs_replay.io.mcap_scan.frame_records`) rather than one
        event each; the same messages, records, checks and errors. Only once the file
        has shown 256 KiB of chunk data: a small file is read without compiling anything.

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
        records are skipped (not parsed, not yielded). With ``bulk``, a run of
        consecutive message records of a chunk is one ``(MSGS, buf, channel_ids,
        log_times, offsets)``: arrays of shape (n,) int64 and uint64, and (n + 1,)
        int64, message ``k``'s whole record being ``buf[offsets[k]:offsets[k + 1]]``
        (top-level messages, and the messages of a chunk the compiled loop cannot
        frame, still come as ``MSG`` events).

    Raises
    ------
    InputError
        If the file cannot be opened, is not MCAP, is truncated, or is corrupt
        (bad magic, impossible record length, CRC mismatch, undecodable chunk);
        one line naming the byte offset and the record.
    """
    path = Path(path)
    src = str(path) if source is None else source
    try:
        f = path.open("rb")
        size = path.stat().st_size
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", source=src) from None
    with f:
        from .watch import watch_file

        watch_file(f, size)  # how far the reading is, for the progress display (io/watch.py)
        rec = recover
        if rec is not None:
            rec.size = size
        try:
            yield from _records(f, size, src, rec, bulk)
        except _Damage as d:
            err = InputError(d.message, source=src, where=d.where)
            if (rec is not None and rec.unchecked and not rec.data_intact and not d.fatal
                    and _ends_with_magic(f, size)):
                raise InputError(f"{d.message}; --recover cannot trust the {rec.unchecked} message(s) before "
                                 "it that no CRC protects: the file is not cut short, so the damage may begin"
                                 " earlier", source=src, where=d.where) from None
            if rec is None or rec.messages == 0 or d.fatal:
                raise err from None
            rec.error, rec.offset = err, d.offset
            if not rec.data_intact:
                rec.summary_messages = _summary_message_count(f, size, d.offset)


def _records(f: Any, size: int, src: str, rec: Recovery | None, bulk: bool = False) -> Iterator[tuple]:
    """The loop of :func:`iter_mcap`; damage is raised as :class:`_Damage`."""
    from mcap.records import DataEnd

    corrupt = _corrupt_errors()
    classes = _record_classes()
    hdr_unpack = _HDR.unpack_from
    msg_unpack = _MSG_HEAD.unpack_from
    crc32 = zlib.crc32
    read = f.read
    magic = read(8)
    if magic != MAGIC:
        if size < 8:
            msg = ("the file is empty (0 bytes)" if size == 0
                   else f"the file has only {size} bytes: not an MCAP file")
        else:
            msg = "not an MCAP file (bad magic bytes at byte 0)"
        raise _Damage(msg, 0)
    crc = crc32(magic)  # of the data section, up to the DataEnd record; then of the summary
    pos = 8
    in_summary = False
    first = True
    n_messages = n_chunks = 0  # of the data section, checked against the summary's Statistics
    unprotected: set[str] = set()  # records of the data section that no CRC of their own covers
    padded: list[int] = []  # data-section records longer than their fields (padding could hide records)
    seen = 0  # decompressed chunk bytes so far (bulk: small files are not worth compiling for)
    while True:
        head = read(9)
        if len(head) < 9:
            if not head:
                raise _Damage(f"the file ends at byte {size} without a Footer record (truncated)", pos)
            raise _Damage(f"the file ends at byte {size} inside the record that starts at byte {pos} "
                          "(truncated)", pos)
        op, length = hdr_unpack(head)
        name = _record_name(op)
        where = f"{name} record at byte {pos}"
        if length > size - pos - 9:
            if length > size:
                raise _Damage(f"the record at byte {pos} claims an impossible length ({name}, {length} "
                              f"bytes); the file has {size} bytes (corrupt or truncated)", pos)
            raise _Damage(f"the file ends at byte {size} inside the record that starts at byte {pos} "
                          f"({name}, {length} bytes: truncated, or its length is corrupt)", pos)
        if first and op != 0x01:
            raise _Damage(f"the first record is {name}, not a Header (corrupt)", pos, where=where)
        first = False
        body = read(length)
        if len(body) != length:  # pragma: no cover - the file shrank while being read
            raise _Damage(f"the file ends at byte {pos + 9 + len(body)} inside the record (truncated)", pos,
                          where=where)
        offset = pos
        pos += 9 + length
        if op == 0x0F and not in_summary:  # DataEnd: the data section's CRC covers every byte before it
            try:
                record = _read_inner(DataEnd, head + body, 0, 9 + length)
            except corrupt as e:
                raise _Damage(f"corrupt record: {type(e).__name__}: {e}", offset, where=where) from None
            if record.data_section_crc not in (0, crc):
                msg = (f"data section CRC mismatch (expected {record.data_section_crc:#010x}, computed "
                       f"{crc:#010x}) at the DataEnd record at byte {offset} (corrupt)")
                if rec is not None and not unprotected and not padded:
                    # every message was in a chunk whose own CRC matched, and no record's length hides
                    # others: the damage is in a chunk's time fields, a message index or the Header
                    stated = _summary_message_count(f, size, offset)
                    if stated is None or stated == rec.messages:
                        rec.data_intact = True
                    else:
                        msg += (f"; the summary counts {stated} messages, {rec.messages} were read: "
                                "--recover cannot tell which records are missing")
                elif rec is not None and unprotected:
                    msg += ("; --recover cannot tell which record is damaged: the data section has "
                            f"{', '.join(sorted(unprotected))} outside CRC-checked chunks")
                elif rec is not None:
                    msg += ("; --recover cannot tell which record is damaged: the record at byte "
                            f"{padded[0]} is longer than its fields (a corrupt length could hide records)")
                raise _Damage(msg, offset, fatal=rec is not None and not rec.data_intact)
            in_summary = True
            crc = 0
            if rec is not None:
                rec.data_intact = True  # from here on, damage costs no message
            yield (RECORD, record, offset, True)
            continue
        if op != 0x02:
            crc = crc32(body, crc32(head, crc))
        if op == OP_MESSAGE:
            if length < 22:
                raise _Damage(f"the message record is {length} bytes long, shorter than its fields (corrupt)",
                              offset, where=where)
            buf = head + body
            ch, _seq, lt = msg_unpack(buf, 9)
            n_messages += 1
            if rec is not None:
                unprotected.add("Message")
                rec.messages += 1
                rec.unchecked += 1
                if rec.last_log_time is None or lt > rec.last_log_time:
                    rec.last_log_time = lt
                if rec.first_log_time is None or lt < rec.first_log_time:
                    rec.first_log_time = lt
            yield (MSG, ch, lt, buf, 0, len(buf))
            continue
        if op == 0x07:  # MessageIndex: nothing here uses them (writers rebuild them)
            if rec is not None and not in_summary:
                if length < 6 or 6 + struct.unpack_from("<I", body, 2)[0] != length:
                    padded.append(offset)
            continue
        if op == 0x06:
            try:
                chunk, used = _parse_chunk(body)
            except corrupt as e:
                raise _Damage(f"corrupt chunk header: {type(e).__name__}: {e}", offset, where=where) from None
            if used != length and rec is not None and not in_summary:
                padded.append(offset)
            n_chunks += 1
            del body
            try:
                data = _decompress(chunk, offset, src)
            except InputError as e:
                raise _Damage(e.message, offset, where=e.where) from None
            batched = bulk and seen + len(data) >= _BULK_AFTER
            seen += len(data)
            contents = (_chunk_batches if batched else _chunk_contents)(data, offset, in_summary, where)
            if rec is None:
                yield (RECORD, chunk, offset, in_summary)
                n_messages += yield from contents
                continue
            # --recover: a chunk's messages are handed over only once the whole chunk is sound
            events = list(contents)
            times = [ev[2] for ev in events if ev[0] == MSG]
            batches = [ev[3] for ev in events if ev[0] == MSGS]
            count = len(times) + sum(b.shape[0] for b in batches)
            n_messages += count
            rec.messages += count
            if chunk.uncompressed_crc == 0:
                unprotected.add("a chunk without CRC")
                rec.unchecked += count
            if count:
                lo = min([*times, *(int(b.min()) for b in batches)])
                hi = max([*times, *(int(b.max()) for b in batches)])
                if rec.last_log_time is None or hi > rec.last_log_time:
                    rec.last_log_time = hi
                if rec.first_log_time is None or lo < rec.first_log_time:
                    rec.first_log_time = lo
            yield (RECORD, chunk, offset, in_summary)
            yield from events
            continue
        cls = classes.get(op)
        if cls is None:  # unknown opcode: skipped, as the specification says
            if rec is not None and not in_summary:
                unprotected.add(f"an {name} record")
            continue
        if op == 0x02:  # Footer: the summary CRC covers the summary and the footer's first fields
            crc = crc32(body[:16], crc32(head, crc))
        try:
            stream = _strict_stream(body)
            record = cls.read(stream)
        except corrupt as e:
            raise _Damage(f"corrupt record: {type(e).__name__}: {e}", offset, where=where) from None
        if stream.count != length and rec is not None and not in_summary:
            padded.append(offset)
        if op == 0x09:
            at = 32 + len(record.name.encode()) + len(record.media_type.encode()) + len(record.data)
            (acrc,) = struct.unpack_from("<I", body, at)
            if acrc != 0 and crc32(body[:at]) != acrc:
                raise _Damage(f"CRC mismatch of the attachment {record.name!r} (corrupt)", offset,
                              where=where)
            if acrc == 0 and rec is not None and not in_summary:
                unprotected.add("an Attachment without CRC")
        elif rec is not None and not in_summary and op in (0x03, 0x04, 0x0C):
            unprotected.add(name)
        if op == 0x02:
            if record.summary_crc != 0 and record.summary_crc != crc:
                raise _Damage(f"summary CRC mismatch (expected {record.summary_crc:#010x}, computed "
                              f"{crc:#010x}) at the Footer record at byte {offset} (corrupt)", offset)
            yield (RECORD, record, offset, True)
            tail = read(8)
            if len(tail) < 8:
                raise _Damage(f"the file ends at byte {size} before its closing magic (truncated)", pos)
            if tail != MAGIC:
                raise _Damage(f"the file does not end with the MCAP magic (bad magic bytes at byte {pos})",
                              pos)
            return
        if op == 0x0B and (record.message_count, record.chunk_count) != (n_messages, n_chunks):
            # a record whose opcode byte was damaged is skipped as an unknown record: without a
            # data-section CRC only the counts tell that a chunk or a message went missing
            raise _Damage(f"the summary counts {record.message_count} messages in {record.chunk_count} "
                          f"chunks; the data section holds {n_messages} in {n_chunks}: records are damaged "
                          "or missing", offset, where=f"statistics at byte {offset}", fatal=True)
        yield (RECORD, record, offset, in_summary)


def _chunk_contents(data: bytes, offset: int, in_summary: bool, where: str) -> Iterator[tuple]:
    """The events of :func:`iter_mcap` for one decompressed chunk's records; returns how many were messages.

    Damage is raised as :class:`_Damage` (of the chunk at ``offset``, named ``where``).
    """
    from mcap.records import Channel, Schema

    hdr_unpack = _HDR.unpack_from
    msg_unpack = _MSG_HEAD.unpack_from
    n = len(data)
    pos = count = 0
    try:  # this loop runs once per message: kept lean
        while pos < n:
            op, length = hdr_unpack(data, pos)
            end = pos + 9 + length
            if end > n:
                raise struct.error(f"record at {pos} runs past the chunk's end")
            if op == OP_MESSAGE:
                if length < 22:
                    raise struct.error(f"message record at {pos} is too short")
                ch, _seq, lt = msg_unpack(data, pos + 9)
                count += 1
                yield (MSG, ch, lt, data, pos, end)
            elif op == OP_SCHEMA:
                yield (RECORD, _read_inner(Schema, data, pos, end), offset, in_summary)
            elif op == OP_CHANNEL:
                yield (RECORD, _read_inner(Channel, data, pos, end), offset, in_summary)
            pos = end
    except _corrupt_errors() as e:
        raise _Damage(f"corrupt record at byte {pos} of the chunk's uncompressed data: "
                      f"{type(e).__name__}: {e}", offset, where=where) from None
    return count


def _chunk_batches(data: bytes, offset: int, in_summary: bool, where: str) -> Iterator[tuple]:
    """:func:`_chunk_contents` with the messages as ``MSGS`` arrays: the records framed by a compiled loop.

    A chunk the loop cannot frame (a record past the chunk's end, a short message)
    goes through :func:`_chunk_contents`, which says where and how.
    """
    import numpy as np
    from mcap.records import Channel, Schema

    from .mcap_scan import frame_records

    bad, ops, starts, ch, lt = frame_records(data)
    if bad >= 0:
        return (yield from _chunk_contents(data, offset, in_summary, where))
    is_msg = ops == OP_MESSAGE
    count = int(np.count_nonzero(is_msg))
    if count == ops.shape[0]:  # only messages: one batch
        if count:
            yield (MSGS, data, ch, lt, starts)
        return count
    others = np.flatnonzero(~is_msg).tolist()
    lo = 0
    for k in [*others, ops.shape[0]]:
        if k > lo:
            yield (MSGS, data, ch[lo:k], lt[lo:k], starts[lo:k + 1])
        if k == ops.shape[0]:
            break
        op, pos, end = int(ops[k]), int(starts[k]), int(starts[k + 1])
        if op in (OP_SCHEMA, OP_CHANNEL):
            try:
                record = _read_inner(Schema if op == OP_SCHEMA else Channel, data, pos, end)
            except _corrupt_errors() as e:
                raise _Damage(f"corrupt record at byte {pos} of the chunk's uncompressed data: "
                              f"{type(e).__name__}: {e}", offset, where=where) from None
            yield (RECORD, record, offset, in_summary)
        lo = k + 1
    return count
