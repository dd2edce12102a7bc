"""Decoders of MCAP message data, one per message encoding: JSON, ROS 2 (CDR) and protobuf.

The MCAP reader asks :class:`Decoders` for a :class:`ChannelDecoder` once per
channel a selector names, and then calls its ``decode`` on the data of that
channel's messages only. What ``decode`` returns is walked by
:mod:`mcs_replay.io.message_path`:

- ``json`` (schema ``jsonschema`` or none): dicts, lists, numbers, strings,
  None -- :func:`decode_json`, the standard library's scanner.
- ``cdr`` with a ``ros2msg`` schema (what rosbag2 writes): the message objects
  of ``mcap_ros2.decoder.DecoderFactory`` (attributes; lists for arrays,
  ``bytes`` for ``uint8[]``).
- ``protobuf`` with a ``protobuf`` schema (a FileDescriptorSet): the message
  objects of ``mcap_protobuf.decoder.DecoderFactory`` (fields; repeated fields
  are sequences).

A channel whose encoding is none of these, or whose schema does not parse, is
refused with :class:`UndecodableChannel`, naming the channel and the encoding.

For ROS 2 the MCAP reader mostly skips the decoder: :func:`cdr_field_reader`
compiles, from the schema, a reader of just the selected fields (the decoder's
walk without its objects) and :func:`cdr_bulk_values` reads the messages of a
chunk that share a layout at once; whatever these cannot take goes to the decoder.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from .message_path import lookup

__all__ = ["ChannelDecoder", "Decoders", "Encoding", "JsonTemplate", "UndecodableChannel", "cdr_field_reader",
           "decode_json", "header_stamp_ns", "is_json_constant", "json_template", "one_line"]


class Encoding(StrEnum):
    """The MCAP message encodings this tool decodes."""

    JSON = "json"
    CDR = "cdr"
    PROTOBUF = "protobuf"

    @property
    def schema_encodings(self) -> tuple[str, ...]:
        """The schema encodings its channels may have (``""``: no schema)."""
        return {"json": ("jsonschema", ""), "cdr": ("ros2msg",), "protobuf": ("protobuf",)}[self.value]

    @property
    def typed(self) -> bool:
        """Whether decoded messages are typed objects (fields fixed by the schema), not JSON values."""
        return self is not Encoding.JSON


class UndecodableChannel(Exception):
    """A channel whose messages this tool cannot decode; the message names the channel and the encoding."""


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


class _Hole:
    """What a number token decodes to when a template is made: its place among the message's numbers."""

    __slots__ = ("k",)

    def __init__(self, k: int):
        self.k = k


_NUMBER_OR_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"|(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)',
                               re.DOTALL)


@dataclass(frozen=True, eq=False)
class JsonTemplate:
    """A JSON message with its number tokens cut out: any message that is these segments with a number
    token in each hole decodes (:func:`decode_json`) to the same structure, the numbers read from the holes.

    Made by :func:`json_template`; :meth:`values` reads many messages at once.
    """

    segments: Any
    """Shape (total,), uint8: the bytes between the number tokens, concatenated."""
    seg_offs: Any
    """Shape (holes + 2,), int64: segment ``h`` is ``segments[seg_offs[h]:seg_offs[h + 1]]``."""
    holes: Any
    """Shape (paths,), int64: the hole each selected path reads."""

    def values(self, buf: Any, starts: Any, ends: Any) -> tuple[Any, Any]:
        """The selected numbers of the messages ``buf[starts[i]:ends[i]]`` that fit the template.

        Each is what the MCAP reader takes from :func:`decode_json`'s value: the
        float of a fraction or exponent token, the float of an integer token
        (``-0`` reads as the integer 0, so as ``0.0``).

        Parameters
        ----------
        buf : bytes-like
            The buffer holding the messages.
        starts, ends : numpy.ndarray
            Shape (m,), int64: where each message's data starts and ends.

        Returns
        -------
        ok : numpy.ndarray
            Shape (m,), bool: the message fits and every selected number is finite.
        values : numpy.ndarray
            Shape (m, paths), float64 (unspecified where not ``ok``).
        """
        import numpy as np
        import pyarrow as pa
        import pyarrow.compute as pc

        from .mcap_scan import gather_tokens, match_template

        want, col = np.unique(self.holes, return_inverse=True)
        ok, tok_s, tok_e, integer = match_template(buf, starts, ends, self.segments, self.seg_offs, want)
        m = ok.shape[0]
        cols = np.zeros((m, want.shape[0]), dtype=np.float64)
        for j in range(want.shape[0]):
            offs, data = gather_tokens(buf, tok_s[:, j], tok_e[:, j], ok)
            arr = pa.Array.from_buffers(pa.binary(), m, [None, pa.py_buffer(offs), pa.py_buffer(data)])
            v = pc.cast(arr, pa.float64()).to_numpy(zero_copy_only=False)
            v = np.where(integer[:, j] & (v == 0), 0.0, v)  # the integer -0 is 0
            ok &= np.isfinite(v)
            cols[:, j] = v
        return ok, cols[:, col.reshape(-1)]


def json_template(data: bytes, paths: Sequence[Sequence[str | int]]) -> JsonTemplate | None:
    """The template of a JSON message whose every selected path leads to a number token, or None.

    Parameters
    ----------
    data : bytes
        A message, as :func:`decode_json` takes it.
    paths : sequence of sequence of (str or int)
        Each selected path's accessors (keys and indices), from the message.

    Returns
    -------
    JsonTemplate or None
        None if the message does not decode, or a path does not end at a number token
        (a boolean, a string, an object, an absent key...): those go the general way.
    """
    import numpy as np

    tokens: list[str] = []

    def hole(token: str) -> _Hole:
        tokens.append(token)
        return _Hole(len(tokens) - 1)

    decoder = json.JSONDecoder(parse_float=hole, parse_int=hole, parse_constant=_Constant)
    try:
        text = data.decode("utf-8")
        try:
            obj, end = decoder.scan_once(text, 0)
        except StopIteration:
            obj = decoder.decode(text)
        else:
            if end != len(text) and text[end:].strip():
                return None
    except ValueError:
        return None
    holes = []
    for path in paths:
        value = obj
        try:
            for key in path:
                value = value[key]
        except (KeyError, IndexError, TypeError):
            return None
        if type(value) is not _Hole:
            return None
        holes.append(value.k)
    spans = [(m.start(1), m.end(1)) for m in _NUMBER_OR_STRING.finditer(data) if m.group(1) is not None]
    if [data[a:b].decode() for a, b in spans] != tokens:  # pragma: no cover - the scanner's numbers
        return None
    cuts = [0, *(x for span in spans for x in span), len(data)]
    segs = [data[cuts[2 * h]:cuts[2 * h + 1]] for h in range(len(spans) + 1)]
    offs = np.zeros(len(segs) + 1, dtype=np.int64)
    np.cumsum([len(s) for s in segs], out=offs[1:])
    return JsonTemplate(np.frombuffer(b"".join(segs), dtype=np.uint8).copy(), offs,
                        np.array(holes, dtype=np.int64))


def is_json_constant(value: Any) -> bool:
    """Whether ``value`` is what a ``NaN``/``Infinity`` token decoded to.

    Parameters
    ----------
    value : object
        A decoded JSON value.
    """
    return isinstance(value, _Constant)


@dataclass(frozen=True)
class ChannelDecoder:
    """How to decode the messages of one channel."""

    encoding: Encoding
    """The channel's message encoding."""
    schema_name: str | None
    """Its schema's name, if it has one."""
    decode: Callable[[bytes], Any]
    """``decode(data: bytes) -> message``; raises one of ``errors`` on data it cannot decode."""
    errors: tuple[type[BaseException], ...]
    """What ``decode`` raises on bad data."""
    field_reader: Callable[..., Any] | None = None
    """For ROS 2 CDR channels: ``field_reader(paths, numbers)`` is :func:`cdr_field_reader` of the channel's
    schema (a fast reader of those fields, or None); None for the other encodings."""

    @property
    def typed(self) -> bool:
        """Whether messages are typed objects (ROS 2, protobuf) rather than JSON values."""
        return self.encoding.typed

    def bad_data(self, error: BaseException) -> str:
        """Say, in one line, that a message's data did not decode.

        Parameters
        ----------
        error : BaseException
            What ``decode`` raised.
        """
        if self.encoding is Encoding.JSON:
            return f"the message is not valid JSON ({one_line(str(error))})"
        what = "ROS 2 CDR" if self.encoding is Encoding.CDR else "protobuf"
        return (f"the message does not decode as {what} {self.schema_name!r} "
                f"({type(error).__name__}: {one_line(str(error))})")


def one_line(text: str, limit: int = 200) -> str:
    """Collapse whitespace (newlines included) and shorten to ``limit`` characters.

    Parameters
    ----------
    text : str
        Any text, e.g. an exception's message or a protobuf message's repr.
    limit : int
        The longest result.
    """
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def _channel_name(channel: Any) -> str:
    return f"channel {channel.id} ({channel.topic})"


class Decoders:
    """The decoders of one reading pass: one per channel asked for, schemas parsed once each."""

    def __init__(self) -> None:
        self._ros2: Any = None
        self._protobuf: Any = None

    def for_channel(self, channel: Any, schema: Any | None) -> ChannelDecoder:
        """Return the decoder of a channel's messages.

        Parameters
        ----------
        channel : mcap.records.Channel
            The channel.
        schema : mcap.records.Schema or None
            Its schema (None when ``schema_id`` is 0 or not in the file).

        Raises
        ------
        UndecodableChannel
            If the encoding is not ``json``, ``cdr`` or ``protobuf``, the schema's encoding does
            not go with it, or the schema does not parse; the message names the channel, its
            encoding and (if any) its schema.
        """
        name = _channel_name(channel)
        try:
            enc = Encoding(channel.message_encoding)
        except ValueError:
            raise UndecodableChannel(
                f"{name} has message encoding {channel.message_encoding!r}; mcs-replay reads 'json', "
                "'cdr' (ROS 2, with a 'ros2msg' schema) and 'protobuf' channels") from None
        if enc is Encoding.JSON:
            if schema is not None and schema.encoding not in enc.schema_encodings:
                raise UndecodableChannel(
                    f"{name} is 'json' but its schema {schema.name!r} has encoding {schema.encoding!r} "
                    "(expected 'jsonschema' or none)")
            return ChannelDecoder(enc, None if schema is None else schema.name, decode_json, (ValueError,))
        if schema is None:
            missing = ("no schema" if channel.schema_id == 0
                       else f"schema id {channel.schema_id}, which is not in the file")
            raise UndecodableChannel(f"{name} has message encoding {enc.value!r} but {missing}; "
                                     f"its messages cannot be decoded without one")
        if schema.encoding not in enc.schema_encodings:
            raise UndecodableChannel(
                f"{name} has message encoding {enc.value!r} but its schema {schema.name!r} has encoding "
                f"{schema.encoding!r}; mcs-replay decodes {enc.value!r} with a {enc.schema_encodings[0]!r} "
                "schema only")
        said = io.StringIO()
        try:
            factory = self._factory(enc)
            # rosidl's parser prints its complaints on stderr: keep them for the message
            with contextlib.redirect_stderr(said), contextlib.redirect_stdout(said):
                decode = factory.decoder_for(enc.value, schema)
        except Exception as e:  # the schema parsers raise their own types
            printed = one_line(said.getvalue(), 120)
            raise UndecodableChannel(
                f"{name}: its {enc.value!r} messages cannot be decoded: the {schema.encoding!r} schema "
                f"{schema.name!r} does not parse ({type(e).__name__}: {one_line(str(e))}"
                + (f"; the parser said: {printed}" if printed else "") + ")") from None
        if decode is None:  # pragma: no cover - the encodings were checked above
            raise UndecodableChannel(f"{name}: no decoder for {enc.value!r} with schema {schema.name!r}")
        fields = None
        if enc is Encoding.CDR and channel.message_encoding == "cdr":
            name_, data_ = schema.name, schema.data

            def fields(paths: list[tuple[str | int, ...]], numbers: Collection[int] = ()) -> Any:
                try:
                    text = bytes(data_).decode("utf-8")
                except UnicodeDecodeError:
                    return None
                return cdr_field_reader(name_, text, paths, numbers)

        return ChannelDecoder(enc, schema.name, decode, (Exception,), fields)

    def _factory(self, enc: Encoding) -> Any:
        if enc is Encoding.CDR:
            if self._ros2 is None:
                from mcap_ros2.decoder import DecoderFactory

                self._ros2 = DecoderFactory()
            return self._ros2
        if self._protobuf is None:
            from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

            self._protobuf = ProtobufDecoderFactory()
        return self._protobuf


_MISSING = object()
_STAMPS: tuple[tuple[tuple[str, ...], str, str], ...] = (
    (("header", "stamp"), "sec", "nanosec"),   # ROS 2 std_msgs/Header (and its JSON form)
    (("header", "stamp"), "seconds", "nanos"),  # a protobuf header holding a google.protobuf.Timestamp
    (("timestamp",), "seconds", "nanos"),      # protobuf google.protobuf.Timestamp (Foxglove schemas)
    (("timestamp",), "sec", "nsec"),           # Foxglove's JSON time
    (("timestamp",), "sec", "nanosec"),        # a builtin_interfaces/Time named timestamp
)


def _integer(v: Any) -> int | None:
    if isinstance(v, bool) or not isinstance(v, int):
        return None
    return int(v)


def header_stamp_ns(message: Any) -> int | None:
    """The time a decoded message says it was stamped with, ns; None if it has no stamp.

    Looks for, in order: ``header.stamp.{sec,nanosec}`` (ROS 2 ``std_msgs/Header``,
    or a JSON object of that shape), ``header.stamp.{seconds,nanos}``, ``timestamp.{seconds,nanos}`` (protobuf
    ``google.protobuf.Timestamp``, as in Foxglove's schemas; an unset field
    counts as absent), ``timestamp.{sec,nsec}`` (Foxglove JSON) and
    ``timestamp.{sec,nanosec}``. Both parts must be integers.

    Parameters
    ----------
    message : object
        A decoded message (JSON value, ROS 2 or protobuf message).

    Returns
    -------
    int or None
        ``sec * 10**9 + nanosec``.
    """
    for path, sec_name, frac_name in _STAMPS:
        cur = message
        for i, name in enumerate(path):
            parent = cur
            cur = lookup(cur, name, _MISSING)
            if cur is _MISSING:
                break
            if i == len(path) - 1 and hasattr(parent, "HasField"):
                try:  # protobuf: an unset message field reads as its default (all zeros)
                    if not parent.HasField(name):
                        cur = _MISSING
                        break
                except ValueError:
                    pass
        if cur is _MISSING:
            continue
        sec = _integer(lookup(cur, sec_name, None))
        frac = _integer(lookup(cur, frac_name, None))
        if sec is not None and frac is not None:
            return sec * 1_000_000_000 + frac
    return None


# ---------------------------------------------------------------------------------------------
# ROS 2: the selected fields of a CDR message, read without building the message

_CDR_SCALARS: dict[str, tuple[str, int]] = {  # ros2msg primitive -> (struct code, size)
    "bool": ("B", 1), "byte": ("B", 1), "char": ("b", 1), "int8": ("b", 1), "uint8": ("B", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "float32": ("f", 4), "float64": ("d", 8),
}


class _NoPlan(Exception):
    """The selected fields cannot be read by a compiled plan: the general decoder reads them."""


class _Target:
    """The selected paths below one field: leaves (indices into the result) and children."""

    def __init__(self) -> None:
        self.leaves: list[int] = []
        self.fields: dict[str, _Target] = {}
        self.items: dict[int, _Target] = {}


class _Emitter:
    """Python source of a function ``read(buf, start, end)``: the CDR message ``buf[start:end]``.

    It walks the message as ``mcap_ros2``'s decoder does (the same alignment, the
    same reads; every read that would raise there makes it return None) and keeps
    only the selected values: primitives read with the same ``struct`` codes
    (``bool`` as ``!= 0``, ``uint8[]`` items as ints), so each value is the very
    object the decoder's message would hold. Offsets count from the start of the
    data, the 4-byte encapsulation header included (alignment is relative to the
    byte after it). Where the layout is fixed, offsets are constants; after a
    string or a sequence they are ``o`` (run time) plus constants, with one
    bounds check for each run of fixed fields.
    """

    def __init__(self, msgdefs: dict[str, Any], endian: str, numbers: set[int], probe: bool = False):
        self.probe = probe  # v[k] = the offset of path k; K = the (offset, size) of lengths and strings
        self.msgdefs = msgdefs
        self.e = endian
        self.numbers = numbers  # the paths whose values come as finite floats (or None for the message)
        self.types: dict[int, str] = {}  # path -> its primitive type
        self.lines: list[str] = []
        self.codes: set[str] = set()
        self.runtime = False  # the offset is o + delta (else the constant delta)
        self.delta = 4
        self.align_o = 8  # (o - 4) is a multiple of this (when runtime)
        self.need = 4  # the offset (delta) up to which the data must reach
        self.checked = 4
        self.depth = 0

    def emit(self, line: str) -> None:
        self.lines.append("    " * (self.depth + 3) + line)

    def at(self, delta: int) -> str:
        return f"o + {delta}" if self.runtime else str(delta)

    def ensure(self) -> None:
        """Return None unless the data reaches as far as the fields laid out so far."""
        if self.need > self.checked:
            self.emit(f"if {self.at(self.need)} > n: return None")
            self.checked = self.need

    def materialize(self) -> None:
        """Make ``o`` the current offset (before a run-time length moves it)."""
        self.ensure()
        if self.runtime:
            if self.delta:
                self.emit(f"o += {self.delta}")
            d, a = self.delta, self.align_o
        else:
            self.emit(f"o = {self.delta}")
            d, a = self.delta - 4, 8
        while a > 1 and d % a:
            a //= 2
        self.runtime, self.delta, self.need, self.checked, self.align_o = True, 0, 0, 0, a

    def moved(self) -> None:
        """``o`` was moved by a run-time amount: nothing is known of its alignment."""
        self.runtime, self.delta, self.need, self.checked, self.align_o = True, 0, 0, 0, 1

    def align(self, size: int) -> None:
        if size <= 1:
            return
        if not self.runtime:
            self.delta += -(self.delta - 4) % size
        elif size <= self.align_o:
            self.delta += -self.delta % size
        else:
            self.materialize()
            self.emit(f"o += -(o - 4) % {size}")
            self.align_o = size

    def fixed(self, size: int) -> int:
        """Lay out ``size`` bytes at the (aligned) offset; return its delta."""
        d = self.delta
        self.delta += size
        self.need = max(self.need, self.delta)
        return d

    def unpack(self, code: str) -> str:
        name = ("LE" if self.e == "<" else "BE") + code
        self.codes.add(code)
        return name

    def leaf(self, k: int, type_name: str, where: str) -> None:
        """Put the value of path ``k`` (a ``type_name`` at offset ``where``) in ``v[k]`` (probe: where)."""
        self.types[k] = type_name
        if self.probe:
            self.emit(f"v[{k}] = {where}")
            return
        code = _CDR_SCALARS[type_name][0]
        get = f"buf[start + {where}]" if code == "B" else f"{self.unpack(code)}(buf, start + {where})[0]"
        if type_name == "bool":
            get = f"({get} != 0)"
        if k not in self.numbers:
            self.emit(f"v[{k}] = {get}")
        elif type_name in ("float32", "float64"):  # as the reader's _plain_number: finite, else None
            self.emit(f"x = {get}")
            self.emit("if x - x != 0.0: return None")
            self.emit(f"v[{k}] = x")
        else:  # an integer or a bool: its float (every 64-bit integer has a finite one)
            self.emit(f"v[{k}] = float({get})")

    def uint32(self) -> str:
        self.align(4)
        d = self.fixed(4)
        self.ensure()
        var = f"L{len(self.lines)}"
        self.emit(f"{var} = {self.unpack('I')}(buf, start + {self.at(d)})[0]")
        if self.probe:
            self.emit(f"K.append(({self.at(d)}, 4))")
        return var

    def scalar(self, type_name: str, leaves: list[int]) -> None:
        size = _CDR_SCALARS[type_name][1]
        self.align(size)
        d = self.fixed(size)
        if leaves:
            self.ensure()
        for k in leaves:
            self.leaf(k, type_name, self.at(d))

    def string(self) -> None:
        length = self.uint32()
        self.materialize()
        if self.probe:
            self.emit(f"if {length} > 1: K.append((o, max(0, min({length} - 1, n - o))))")
        self.emit(f"if {length} <= 1: o += {length}")
        self.emit(f"else: buf[start + o:min(start + o + {length} - 1, end)].decode('utf-8'); o += {length}")
        self.moved()

    def _count(self, t: Any) -> int | str:
        if t.is_fixed_size_array() and t.array_size is not None:
            return int(t.array_size)
        return self.uint32()

    def primitive_array(self, t: Any, node: _Target | None) -> None:
        if node is not None and node.leaves:
            raise _NoPlan("an array is not a number")
        if t.type not in _CDR_SCALARS:
            if node is not None or t.type != "string":
                raise _NoPlan(f"{t.type}[]")
            count = self._count(t)
            self.materialize()
            self.emit(f"for _ in range({count}):")
            self.depth += 1
            self.string()
            self.depth -= 1
            self.moved()
            return
        size = _CDR_SCALARS[t.type][1]
        count = self._count(t)
        items = node.items if node is not None else {}
        if isinstance(count, int):  # a fixed-size array: a fixed block
            if any(i >= count for i in items):
                raise _NoPlan("an index past a fixed-size array")
            if t.type in ("byte", "uint8"):  # a slice of the data: never raises, may be short
                d = self.fixed(0)
                self.delta += count
                for i, sub in items.items():
                    self.need = max(self.need, d + i + 1)
                    self.ensure()
                    for k in sub.leaves:
                        self.leaf(k, t.type, self.at(d + i))
                return
            if count:
                self.align(size)
            d = self.fixed(count * size)
            if items:
                self.ensure()
            for i, sub in items.items():
                for k in sub.leaves:
                    self.leaf(k, t.type, self.at(d + i * size))
            return
        self.materialize()
        if t.type in ("byte", "uint8"):
            for i, sub in items.items():
                self.emit(f"if {i} >= {count} or o + {i} >= n: return None")
                for k in sub.leaves:
                    self.leaf(k, t.type, f"o + {i}")
            self.emit(f"o += {count}")
            self.moved()
            return
        if size > 1:
            self.emit(f"if {count}: o += -(o - 4) % {size}")
        self.emit(f"if o + {count} * {size} > n: return None")
        for i, sub in items.items():
            self.emit(f"if {i} >= {count}: return None")
            for k in sub.leaves:
                self.leaf(k, t.type, f"o + {i * size}")
        self.emit(f"o += {count} * {size}")
        self.moved()

    def message(self, msgdef: Any, node: _Target | None) -> None:
        if node is not None and node.leaves:
            raise _NoPlan("a message is not a number")
        names = {f.name for f in msgdef.fields}
        if node is not None and (set(node.fields) - names or node.items):
            raise _NoPlan("no such field")
        if not msgdef.fields:
            self.fixed(1)  # the uint8 an empty message is given
        for f in msgdef.fields:
            t = f.type
            sub = node.fields.get(f.name) if node is not None else None
            if t.is_primitive_type():
                if t.is_array:
                    self.primitive_array(t, sub)
                elif t.type == "string":
                    if sub is not None:
                        raise _NoPlan("a string is not a number")
                    self.string()
                elif t.type in _CDR_SCALARS:
                    if sub is not None and (sub.fields or sub.items):
                        raise _NoPlan("a number has no fields")
                    self.scalar(t.type, sub.leaves if sub is not None else [])
                else:
                    raise _NoPlan(t.type)  # wstring: the general decoder refuses it
                continue
            nested = self.msgdefs.get(f"{t.pkg_name}/{t.type}")
            if nested is None:
                raise _NoPlan(f"no definition of {t.pkg_name}/{t.type}")
            if not t.is_array:
                self.message(nested, sub)
                continue
            if sub is not None and (sub.leaves or sub.fields):
                raise _NoPlan("an array is not a message")
            count = self._count(t)
            items = sub.items if sub is not None else {}
            if isinstance(count, int) and count <= 16:  # unrolled
                if any(i >= count for i in items):
                    raise _NoPlan("an index past a fixed-size array")
                for i in range(count):
                    self.message(nested, items.get(i))
                continue
            self.materialize()
            for i in items:
                self.emit(f"if {i} >= {count}: return None")
            var = f"i{len(self.lines)}"
            self.emit(f"for {var} in range({count}):")
            self.depth += 1
            for i, item in items.items():
                self.emit(f"if {var} == {i}:")
                self.depth += 1
                self._body(nested, item)
                self.depth -= 1
            if items:
                self.emit("else:")
                self.depth += 1
            self._body(nested, None)
            if items:
                self.depth -= 1
            self.depth -= 1
            self.moved()

    def _body(self, msgdef: Any, node: _Target | None) -> None:
        """One element of a run-time loop: from an ``o`` of unknown alignment back to ``o``."""
        self.moved()
        before = len(self.lines)
        self.message(msgdef, node)
        self.materialize()
        if len(self.lines) == before:
            self.emit("pass")

    def finish(self) -> None:
        self.ensure()


def cdr_field_reader(schema_name: str, schema_text: str, paths: list[tuple[str | int, ...]],
                     numbers: Collection[int] = ()) -> Callable[[bytes, int, int], list | None] | None:
    """A compiled reader of selected fields of ROS 2 CDR messages, or None if the paths do not allow one.

    ``read(buf, start, end)`` reads the message ``buf[start:end]`` (the data of a
    message record, in place) and returns the value at each path, in order,
    exactly as ``mcap_ros2``'s decoder would hold them -- or None when that
    decoder would not decode the message (too short, bad UTF-8, an index past
    the end of a sequence, ...), so that the caller asks it and reports what it says.
    It walks the whole message (lengths of strings and sequences, alignment)
    without building it: a few ``struct`` reads instead of an object per field.

    Parameters
    ----------
    schema_name : str
        The schema's name (``geometry_msgs/msg/PoseStamped``).
    schema_text : str
        Its ``ros2msg`` text (the definitions of nested types concatenated, as rosbag2 writes them).
    paths : list of tuple of (str or int)
        The accessors of each selected field (names and non-negative indices), from the message.
    numbers : collection of int
        The paths (indices into ``paths``) whose values are wanted as the MCAP reader takes a
        number: a float64 (an integer or bool converted), and the message refused (None) if a
        float is not finite.

    The reader has attributes ``types``, each path's ``ros2msg`` primitive type, and
    ``probe(buf, start, end)``: for a little-endian message the reader takes, ``(offsets, keys)``:
    each path's byte offset in the data, and the ``(offset, size)`` of every length prefix and
    string it walked. A message of the same size, encapsulation and key bytes has its fields at the
    same offsets (what :func:`cdr_bulk_values` relies on); None if the reader would refuse it.

    Returns
    -------
    callable or None
        None if a path names a field the schema does not have, a non-number, a wstring,
        or a negative index.
    """
    import struct

    try:
        from mcap_ros2._dynamic import TimeDefinition, _for_each_msgdef
    except ImportError:  # pragma: no cover - another mcap-ros2-support layout: the general decoder
        return None
    msgdefs: dict[str, Any] = {"builtin_interfaces/Time": TimeDefinition,
                               "builtin_interfaces/Duration": TimeDefinition}

    def add(name: str, short: str, msgdef: Any) -> None:
        msgdefs[name] = msgdef
        msgdefs[short] = msgdef

    root = _Target()
    for k, path in enumerate(paths):
        node = root
        for a in path:
            if type(a) is int:
                if a < 0:
                    return None
                node = node.items.setdefault(a, _Target())
            elif type(a) is str:
                node = node.fields.setdefault(a, _Target())
            else:
                return None
        node.leaves.append(k)
    said = io.StringIO()
    sources = []
    codes: set[str] = set()
    try:
        with contextlib.redirect_stderr(said), contextlib.redirect_stdout(said):
            _for_each_msgdef(schema_name, schema_text, add)
        top = msgdefs.get(schema_name)
        if top is None or not paths or root.leaves:
            return None
        for endian, probe in (("<", False), (">", False), ("<", True)):
            em = _Emitter(msgdefs, endian, set(numbers), probe)
            em.message(top, root)
            em.finish()
            sources.append(em.lines)
            codes |= em.codes
            types = [em.types[k] for k in range(len(paths))]
    except _NoPlan:
        return None
    except Exception:  # the schema does not parse: the general decoder says why
        return None
    n_paths = len(paths)
    unpackers = {("LE" if e == "<" else "BE") + c: struct.Struct(e + c).unpack_from
                 for c in codes | {"I"} for e in "<>"}
    src = [f"def make({', '.join(sorted(unpackers))}, errors):"]
    for name, lines in (("le", sources[0]), ("be", sources[1]), ("probe", sources[2])):
        src += [f"    def {name}(buf, start, end):", "        n = end - start",
                f"        v = [None] * {n_paths}", "        K = []", "        try:"]
        src += lines or ["            pass"]
        src += ["        except errors:", "            return None",
                "        return (v, K) if " + str(name == "probe") + " else v"]
    src += ["    def read(buf, start, end):",
            "        if end - start < 4: return None",
            "        return le(buf, start, end) if buf[start + 1] & 1 else be(buf, start, end)",
            "    read.probe = probe",
            "    return read"]
    namespace: dict[str, Any] = {}
    exec(compile("\n".join(src), f"<cdr reader {schema_name}>", "exec"), namespace)
    read = namespace["make"](*(unpackers[k] for k in sorted(unpackers)),
                             (struct.error, UnicodeDecodeError, IndexError))
    read.types = types
    return read


_CDR_DTYPES = {"bool": "u1", "byte": "u1", "char": "i1", "int8": "i1", "uint8": "u1", "int16": "<i2",
               "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8",
               "float32": "<f4", "float64": "<f8"}


def cdr_bulk_values(reader: Any, buf: Any, starts: Any, ends: Any, *, references: int = 8) -> tuple[Any, Any]:
    """The selected fields of many little-endian CDR messages of one buffer at once, as floats.

    Each message ``buf[starts[i]:ends[i]]`` of the same size, encapsulation and
    key bytes (length prefixes and strings, see ``reader.probe``) as a reference
    message the compiled ``reader`` takes has its fields at the reference's
    offsets; they are gathered with numpy and converted as the reader's
    ``numbers`` paths are (floats as they are, integers and bools to float64).
    Up to ``references`` layouts are tried (e.g. a few different ``frame_id``).

    Parameters
    ----------
    reader : callable
        :func:`cdr_field_reader`'s result, every path in ``numbers``.
    buf : bytes-like
        The buffer holding the messages (a chunk's records).
    starts, ends : numpy.ndarray
        Shape (m,), int64: where each message's data starts and ends in ``buf``, bytes.
    references : int
        How many reference messages to probe.

    Returns
    -------
    ok : numpy.ndarray
        Shape (m,), bool: the messages read here, every value finite.
    values : numpy.ndarray
        Shape (m, number of paths), float64: their values (unspecified where not ``ok``).
    """
    import numpy as np

    b = np.frombuffer(buf, dtype=np.uint8)
    m = starts.shape[0]
    n_paths = len(reader.types)
    ok = np.zeros(m, dtype=bool)
    values = np.zeros((m, n_paths), dtype=np.float64)
    todo = np.ones(m, dtype=bool)
    size = ends - starts
    little = np.zeros(m, dtype=bool)
    has_head = size >= 4
    little[has_head] = (b[starts[has_head] + 1] & 1) == 1
    todo &= little
    for _ in range(references):
        left = np.flatnonzero(todo)
        if left.size == 0:
            break
        r = int(left[0])
        probed = reader.probe(buf, int(starts[r]), int(ends[r]))
        todo[r] = False
        if probed is None:
            continue
        offsets, keys = probed
        same = todo & (size == size[r])
        same[r] = True
        idx = np.flatnonzero(same)
        if keys:
            kpos = np.concatenate([np.arange(o, o + k, dtype=np.int64) for o, k in keys])
            if kpos.size:
                rows = b[starts[idx][:, None] + kpos[None, :]]
                idx = idx[np.all(rows == b[starts[r] + kpos][None, :], axis=1)]
        todo[idx] = False
        good = np.ones(idx.shape[0], dtype=bool)
        for k, (off, type_name) in enumerate(zip(offsets, reader.types, strict=True)):
            dt = np.dtype(_CDR_DTYPES[type_name])
            pos = starts[idx] + off
            raw = b[pos[:, None] + np.arange(dt.itemsize)[None, :]].copy().view(dt).ravel()
            if type_name == "bool":
                col = (raw != 0).astype(np.float64)
            else:
                col = raw.astype(np.float64)
                if dt.kind == "f":
                    good &= np.isfinite(col)
            values[idx, k] = col
        ok[idx[good]] = True
    return ok, values
