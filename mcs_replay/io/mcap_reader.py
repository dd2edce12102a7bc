"""Read selected signals out of an MCAP file's messages (JSON, ROS 2 CDR, protobuf).

One streaming pass over :func:`~mcs_replay.io.mcap_records.iter_mcap` (the
damage-tolerant record stream): only the channels a selector names are
decoded (:mod:`.decode`), the path into each message is walked by
:mod:`.message_path`, and every problem becomes one
:class:`~mcs_replay.exceptions.InputError` or
:class:`~mcs_replay.exceptions.SelectorError` naming the message. ``info`` on
an MCAP file is :mod:`.mcap_info`.
"""

from __future__ import annotations

import math
import operator
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InputError, SelectorError
from ..orientation import apply_transform, quaternion_from_value
from ..signals import Signal, SignalSpec
from . import DEFAULT_READ, LogFormat, LogSignals, ReadOptions, TimeSource
from .decode import (
    ChannelDecoder,
    Decoders,
    UndecodableChannel,
    decode_json,
    header_stamp_ns,
    is_json_constant,
    one_line,
)
from .mcap_records import MESSAGE_DATA_OFFSET, MSG, MSGS, Recovery, iter_mcap, paused_gc
from .message_path import (
    Accessor,
    extract,
    field_names,
    format_message_path,
    matching_topics,
    numeric_hint,
    orientation_paths,
    parse_accessors,
    parse_message_path,
    type_name,
)

__all__ = ["read_mcap_signals"]

_INT64_MAX = (1 << 63) - 1
_INT64_MIN = -(1 << 63)
_NO_TIME = 1 << 64  # above every uint64 log time
_MISSING = object()
_CDR_INTEGERS = frozenset({"byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
                           "uint64"})
_FAST_CDR = True  # ROS 2 selected fields by a compiled reader (False: every message decoded; for tests)
_BULK_JSON = True  # JSON messages of a chunk matched to a template and read together (False: one by one)
_BULK_READ = True  # a chunk's messages framed by a compiled loop, handed over as arrays (False: one by one)
_TEMPLATES = 4  # templates tried per JSON channel (layouts of its messages: other strings, keys, ...)
_TEMPLATE_TRIES = 16  # messages a JSON channel may fail to make a template from before it stops trying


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


def _plain_number(value: Any) -> float | None:
    """A finite float from a plain JSON/typed scalar (float, int, bool); None for anything else.

    The hot path's check; :func:`_as_number` also takes numpy scalars.
    """
    kind = type(value)
    if kind is float:
        return value if value - value == 0.0 else None  # finite
    if kind is int or kind is bool:
        try:
            x = float(value)
        except OverflowError:  # an integer literal beyond float64
            return None
        return x if math.isfinite(x) else None
    return None


def _non_finite(value: Any) -> bool:
    """Whether a value is a number that is not finite (``--skip-bad`` drops those): NaN or ±inf
    (floats, JSON ``NaN``/``Infinity`` tokens), JSON ``null``, an integer beyond float64."""
    if value is None or is_json_constant(value) or isinstance(value, float | np.floating):
        return True
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        try:
            float(value)
        except OverflowError:
            return True
    return False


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
    skipped: int = 0  # non-finite values dropped (skip_bad)
    first_skipped: tuple[int, int, str] | None = None  # (index on topic, log_time, what)

    def add(self, t: int, *values: float) -> None:
        """Keep one message's value (or w, x, y, z) stamped ``t``; count a step back in time."""
        tv = self.t
        if tv and t < tv[-1]:
            self.unsorted += 1
        tv.append(t)
        self.v.extend(values)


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
    fast: Any = None  # ROS 2: the compiled reader of the selected fields (decode.cdr_field_reader)
    layout: list[tuple[_Candidate, int, bool]] = field(default_factory=list)  # (target, where, quaternion)
    quaternions: list[int] = field(default_factory=list)  # where the quaternions' w, x, y, z are
    pending_buf: Any = None  # bulk: the buffer of the messages gathered, and where they are in it
    pending: list[int] = field(default_factory=list)  # lt, start, end, lt, start, end, ...
    mode: str = ""  # how a batch of its messages is read: "json" (templates), "cdr" (bulk fields), "": singly
    templates: list[Any] = field(default_factory=list)  # JSON: decode.JsonTemplate of its messages' layouts
    template_misses: int = 0  # JSON: messages no template could be made from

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


def read_mcap_signals(path: Path, specs: Sequence[SignalSpec],
                      options: ReadOptions = DEFAULT_READ) -> LogSignals:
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
    options : ReadOptions
        ``time_source``: ``LOG``, each sample at its message's MCAP log_time; ``HEADER``, at
        the message's own stamp (``header.stamp`` of ROS 2, ``timestamp`` of protobuf
        Foxglove messages; see :func:`mcs_replay.io.decode.header_stamp_ns`). ``recover``:
        read the intact part of a damaged file (see :func:`iter_mcap`) instead of raising; a
        note says where the damage is and what was lost. ``skip_bad``: drop non-finite values
        (``NaN``/``Infinity`` tokens, ``null``, integers beyond float64) instead of raising; a
        note counts them per signal.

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
    col = _Collector(list(specs), src, options.time_source, skip_bad=options.skip_bad)
    col.bulk = _FAST_CDR
    watch = col.watch  # filled in place as channels appear
    n_msgs, t_min, t_max = 0, _NO_TIME, -1
    rec = Recovery() if options.recover else None
    bulk = _BULK_READ
    with paused_gc():
        for ev in iter_mcap(path, source=src, recover=rec, bulk=bulk):
            if ev[0] == MSGS:
                lts = ev[3]
                first = n_msgs
                n_msgs += lts.shape[0]
                lo, hi = int(lts.min()), int(lts.max())
                if lo < t_min:
                    t_min = lo
                if hi > t_max:
                    if hi > _INT64_MAX:  # the first such message, as the loop below finds it
                        k = int(np.argmax(lts > _INT64_MAX))
                        col.batch(ev[1], ev[2][:k], lts[:k], ev[4][:k + 1])
                        col.too_late(int(ev[2][k]), int(lts[k]), first + k)
                    t_max = hi
                if watch:
                    col.batch(ev[1], ev[2], lts, ev[4])
            elif ev[0] == MSG:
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
                col.flush()
                col.record(ev[1])
        col.flush()
    col.n_msgs, col.t_min, col.t_max = n_msgs, t_min, t_max
    out = col.result(path)
    if rec is not None and rec.damaged:
        out.notes.append(f"damaged log (--recover): {rec.note()}")
    return out


class _Collector:
    """The state of one :func:`read_mcap_signals` pass."""

    def __init__(self, specs: list[SignalSpec], src: str, time_source: TimeSource = TimeSource.LOG, *,
                 skip_bad: bool = False, decoders: Decoders | None = None, fmt: LogFormat = LogFormat.MCAP):
        self.specs = specs
        self.src = src
        self.header_time = time_source is TimeSource.HEADER
        self.skip_bad = skip_bad
        # a quoted topic is fixed by the selector; a raw one is resolved against the channels seen
        self.quoted = [parse_message_path(s.selector) if s.selector.strip().startswith('"') else None
                       for s in specs]
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.cands: list[dict[str, _Candidate]] = [{} for _ in specs]
        # channel id -> its decoder and the candidates fed by its messages (each decoded once for all)
        self.watch: dict[int, _Feed] = {}
        self.problems: dict[int, str] = {}  # channel id -> why its messages cannot be decoded
        self.decoders = Decoders() if decoders is None else decoders  # a bag reader brings its own
        self.fmt = fmt
        self.bulk = False  # read_mcap_signals: ROS 2 messages of a chunk read together (it calls flush)
        self.bulk_feeds: list[_Feed] = []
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

    def batch(self, buf: Any, chs: np.ndarray, lts: np.ndarray, offs: np.ndarray) -> None:
        """Take a run of consecutive message records of ``buf`` (an ``MSGS`` event of ``iter_mcap``).

        Each watched channel's messages go to :meth:`_feed_batch` together, unless the order
        across channels matters (a topic on two channels): then one by one, in file order.
        """
        watch = self.watch
        if not watch or chs.shape[0] == 0:
            return
        if self._interleaved():
            idx = np.flatnonzero(np.isin(chs, np.fromiter(watch, dtype=np.int64)))
            for k, c, lt in zip(idx.tolist(), chs[idx].tolist(), lts[idx].tolist(), strict=True):
                feed = watch[c]
                feed.handle(lt, buf, int(offs[k]), int(offs[k + 1]), feed)
            return
        for cid, feed in list(watch.items()):
            sel = np.flatnonzero(chs == cid)
            if sel.shape[0]:
                self._feed_batch(feed, buf, lts[sel], offs[sel], offs[sel + 1])

    def _interleaved(self) -> bool:
        """Whether a selected topic is on more than one watched channel (their messages' order counts)."""
        topics = [f.topic for f in self.watch.values()]
        if len(set(topics)) != len(topics):
            return True
        return any(len(c.channels) > 1 for f in self.watch.values() for c in f.targets)

    def _feed_batch(self, feed: _Feed, buf: Any, lts: np.ndarray, starts: np.ndarray,
                    ends: np.ndarray) -> None:
        """The messages of one channel in a batch (record ``buf[starts[i]:ends[i]]``, log time ``lts[i]``)."""
        if feed.handle == self._first_message:
            feed.handle(int(lts[0]), buf, int(starts[0]), int(ends[0]), feed)
            if lts.shape[0] == 1:
                return
            lts, starts, ends = lts[1:], starts[1:], ends[1:]
        if feed.mode == "json":
            self._json_batch(feed, buf, lts, starts, ends)
        elif feed.mode == "cdr":
            if feed.pending:
                self._flush_feed(feed)
            self._cdr_arrays(feed, buf, lts, starts, ends)
        else:
            handle = feed.handle
            for lt, a, b in zip(lts.tolist(), starts.tolist(), ends.tolist(), strict=True):
                handle(lt, buf, a, b, feed)

    def _json_batch(self, feed: _Feed, buf: Any, lts: np.ndarray, starts: np.ndarray,
                    ends: np.ndarray) -> None:
        """JSON messages read in bulk: those that fit a template (:func:`~.decode.json_template`) of the
        channel's messages together, the others one by one through :meth:`_json_message` (in order)."""
        from .decode import json_template

        m = lts.shape[0]
        data_starts = starts + MESSAGE_DATA_OFFSET
        ok = np.zeros(m, dtype=bool)
        vals = np.zeros((m, len(feed.targets)), dtype=np.float64)
        left = np.arange(m)
        paths = [c.accessors for c in feed.targets]
        k = 0
        while left.shape[0] and len(buf) < (1 << 31):
            if k == len(feed.templates):
                if len(feed.templates) >= _TEMPLATES or feed.template_misses >= _TEMPLATE_TRIES:
                    break
                r = int(left[0])
                tpl = json_template(bytes(buf[int(data_starts[r]):int(ends[r])]), paths)  # type: ignore[arg-type]
                if tpl is None:
                    feed.template_misses += 1
                    break
                feed.templates.append(tpl)
            good, v = feed.templates[k].values(buf, data_starts[left], ends[left])
            hit = left[good]
            ok[hit] = True
            vals[hit] = v[good]
            left = left[~good]
            k += 1
            if k == len(feed.templates) and left.shape[0] * 4 < m:  # few misses: not worth another template
                break
        bad = [*np.flatnonzero(~ok).tolist(), m]
        i = 0
        layout = [(c, j, False) for j, c in enumerate(feed.targets)]
        for j in bad:  # runs read in bulk; each other message through the message by message path
            if j > i:
                self._add_run(feed, lts[i:j], vals[i:j], layout)
            if j < m:
                self._json_message(int(lts[j]), buf, int(starts[j]), int(ends[j]), feed)
            i = j + 1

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
        if t == 0:
            self._fail_all(feed, f"the message on channel {feed.topic} has a header stamp of 0 (its "
                                 "publisher never set it); use --time-source log", idx, lt)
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
        if plain and _BULK_JSON:
            feed.mode = "json"
        feed.handle(lt, buf, a, b, feed)
        if feed.typed and feed.decoder.field_reader is not None and _FAST_CDR:
            self._compile_fields(feed)

    def _compile_fields(self, feed: _Feed) -> None:
        """ROS 2: after the first message's strict walk, read the selected fields without decoding."""
        paths: list[tuple[Any, ...]] = []
        numbers: list[int] = []
        layout = []
        for cand in feed.targets:
            if cand.accessors is None:
                continue
            layout.append((cand, len(paths), cand.quaternion))
            if cand.quaternion:  # w, x, y, z as quaternion_from_value takes them: float() of each
                paths += [(*cand.accessors, k) for k in ("w", "x", "y", "z")]
                numbers += range(len(paths) - 4, len(paths))
            else:
                numbers.append(len(paths))
                paths.append(tuple(cand.accessors))
        if self.header_time:
            paths += [("header", "stamp", "sec"), ("header", "stamp", "nanosec")]
        if not layout:
            return
        reader = feed.decoder.field_reader(paths, numbers)  # type: ignore[misc]
        if reader is None:
            return
        types = reader.types
        for _cand, k, quaternion in layout:
            if quaternion and "bool" in types[k:k + 4]:
                return  # not a number to quaternion_from_value: the general path says so
        if self.header_time and not all(t in _CDR_INTEGERS for t in types[-2:]):
            return  # header_stamp_ns would look elsewhere: the general path
        feed.fast, feed.layout = reader, layout
        feed.quaternions = [k for _c, k, q in layout if q]
        feed.handle = self._cdr_message
        if self.bulk and not self.header_time and all(len(c.channels) == 1 for c, _k, _q in layout):
            feed.handle = self._cdr_gather
            feed.mode = "cdr"
            self.bulk_feeds.append(feed)

    def _cdr_gather(self, lt: int, buf: bytes, a: int, b: int, feed: _Feed) -> None:
        """Bulk ROS 2: keep where the message is; its buffer's messages are read together (:meth:`flush`)."""
        if buf is not feed.pending_buf:
            if feed.pending:
                self._flush_feed(feed)
            feed.pending_buf = buf
        feed.pending += (lt, a, b)

    def flush(self) -> None:
        """Read the messages gathered by the bulk ROS 2 feeds (before any other record, and at the end)."""
        for feed in self.bulk_feeds:
            if feed.pending:
                self._flush_feed(feed)

    def _flush_feed(self, feed: _Feed) -> None:
        pend = np.array(feed.pending, dtype=np.int64).reshape(-1, 3)
        buf = feed.pending_buf
        feed.pending = []
        feed.pending_buf = None
        self._cdr_arrays(feed, buf, pend[:, 0], pend[:, 1], pend[:, 2])

    def _cdr_arrays(self, feed: _Feed, buf: Any, lts: np.ndarray, rec_starts: np.ndarray,
                    ends: np.ndarray) -> None:
        """Bulk ROS 2: the messages (whole records ``buf[rec_starts[i]:ends[i]]``) of one buffer at once."""
        from .decode import cdr_bulk_values

        starts = rec_starts + MESSAGE_DATA_OFFSET
        ok, vals = cdr_bulk_values(feed.fast, buf, starts, ends)
        for k in feed.quaternions:  # a rotation, as _quaternion checks it (the same float64 operations)
            w, x, y, z = vals[:, k], vals[:, k + 1], vals[:, k + 2], vals[:, k + 3]
            with np.errstate(all="ignore"):
                n2 = w * w + x * x + y * y + z * z
                ok &= np.isfinite(n2) & (n2 > 1e-18)
        m = ok.shape[0]
        bad = [*np.flatnonzero(~ok).tolist(), m]
        i = 0
        for j in bad:  # runs of messages read in bulk, each bad one through the message by message path
            if j > i:
                self._add_run(feed, lts[i:j], vals[i:j], feed.layout)
            if j < m:
                self._cdr_message(int(lts[j]), buf, int(rec_starts[j]), int(ends[j]), feed)
            i = j + 1

    def _add_run(self, feed: _Feed, t: np.ndarray, vals: np.ndarray, layout: list) -> None:
        """Keep a run of messages read in bulk: ``vals[:, k]`` (``k:k + 4``: a quaternion) per candidate."""
        topic = feed.topic
        self.topic_index[topic] = self.topic_index.get(topic, 0) + t.shape[0]
        back = int(np.count_nonzero(t[1:] < t[:-1]))
        for cand, k, quaternion in layout:
            if cand.error is not None:
                continue
            tv = cand.t
            cand.unsorted += back + (1 if tv and int(t[0]) < tv[-1] else 0)
            tv.frombytes(t.astype(np.int64).tobytes())
            cols = vals[:, k:k + 4] if quaternion else vals[:, k]
            cand.v.frombytes(np.ascontiguousarray(cols, dtype=np.float64).tobytes())

    def _cdr_message(self, lt: int, buf: bytes, a: int, b: int, feed: _Feed) -> None:
        """:meth:`message` for ROS 2 messages whose selected fields a compiled reader takes: the same
        values, and any message it cannot take, or whose values or stamp are not usable, goes through
        :meth:`message`, which says what is wrong (or skips it)."""
        vals = feed.fast(buf, a + MESSAGE_DATA_OFFSET, b)
        if vals is None:
            return self.message(lt, buf, a, b, feed)
        t = lt
        if self.header_time:  # header_stamp_ns: header.stamp.{sec,nanosec} first; checked as _stamp does
            t = vals[-2] * 1_000_000_000 + vals[-1]
            if t == 0 or not _INT64_MIN <= t <= _INT64_MAX:
                return self.message(lt, buf, a, b, feed)
        for k in feed.quaternions:  # a rotation (as _quaternion checks), before any value is kept
            w, x, y, z = vals[k], vals[k + 1], vals[k + 2], vals[k + 3]
            n2 = w * w + x * x + y * y + z * z
            if not (n2 - n2 == 0.0 and n2 > 1e-18):
                return self.message(lt, buf, a, b, feed)
        topic = feed.topic
        self.topic_index[topic] = self.topic_index.get(topic, 0) + 1
        for cand, k, quaternion in feed.layout:
            if cand.error is not None:
                continue
            tv = cand.t
            if tv and t < tv[-1]:
                cand.unsorted += 1
            tv.append(t)
            if quaternion:
                cand.v.extend(vals[k:k + 4])
            else:
                cand.v.append(vals[k])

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
            # _plain_number and _Candidate.add, written out: this loop runs once per JSON message and
            # the two calls would cost 5 % of a whole read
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
                x = _plain_number(value)
                if x is not None:
                    cand.add(lt, x)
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
                x = _plain_number(value)
                if x is not None:
                    cand.add(t, x)
                    continue
            try:  # says precisely what is wrong with the path, if anything
                value = extract(msg, cand.accessors, topic=topic, topics=self.topics)  # type: ignore
            except SelectorError as e:
                cand.error = (e.message, idx, lt, True)
                continue
            x = _as_number(value)
            if x is not None:
                cand.add(t, x)
                continue
            if self.skip_bad and _non_finite(value):
                self._skip(cand, idx, lt, _describe(value))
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
        if self.skip_bad and not (math.isfinite(n2) and n2 > 1e-18):
            # a NaN, or PX4's all-zero "invalid" quaternion (px4_msgs over ROS 2): no rotation, skipped
            # like a NaN, as the ULog and CSV readers skip it (orientation.invalid_quaternions)
            zero = " (zero norm: PX4's invalid quaternion)" if math.isfinite(n2) else ""
            self._skip(cand, idx, lt, f"the quaternion ({w:g}, {x:g}, {y:g}, {z:g}){zero}")
            return
        if not (math.isfinite(n2) and n2 > 1e-18):
            cand.error = (f"the quaternion at {where} (w, x, y, z = {w:g}, {x:g}, {y:g}, {z:g}) has norm "
                          f"{math.sqrt(n2) if math.isfinite(n2) else n2:g}: not a rotation", idx, lt, False)
            return
        cand.add(t, w, x, y, z)

    @staticmethod
    def _skip(cand: _Candidate, idx: int, lt: int, what: str) -> None:
        """Count a non-finite value dropped by ``--skip-bad``."""
        cand.skipped += 1
        if cand.first_skipped is None:
            cand.first_skipped = (idx, lt, what)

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
                raise cls(f"{message} (signal {s.name}, selector {s.selector!r})", source=src,
                          where=f"message {idx} on {cand.topic} at log_time {lt} ns "
                                f"(t = {(lt - self.t_min) / 1e9:.6g} s)")
            t = np.frombuffer(cand.t, dtype=np.int64)  # views of the arrays read (no copy: a long log's
            v = np.frombuffer(cand.v, dtype=np.float64)  # samples are the reader's biggest memory)
            if cand.quaternion:
                v = v.reshape(-1, 4)
            if cand.skipped:
                idx, lt, what = cand.first_skipped  # type: ignore[misc]
                if t.size == 0:
                    raise InputError(f"every value on {cand.topic} is non-finite (--skip-bad dropped "
                                     f"{cand.skipped}); the first: {what}", source=src, where=where)
                notes.append(f"{s.name}: {cand.skipped} non-finite sample(s) dropped (--skip-bad); the "
                             f"first: message {idx} on {cand.topic} at t = {(lt - self.t_min) / 1e9:.6g} s "
                             f"is {what}")
            if t.size == 0:
                raise InputError(f"no message on {cand.topic}", source=src, where=where)
            if cand.unsorted:
                order = np.argsort(t, kind="mergesort")
                t, v = t[order], v[order]
                notes.append(f"{s.name}: {cand.unsorted} message(s) on {cand.topic} came out of {clock} "
                             f"order in the file; sorted by {key} (stable)")
            if s.transform is not None:
                v = apply_transform(s.transform, v)
            scale = float(s.scale)
            signals.append(Signal(name=s.name, t_ns=t, values=v if scale == 1.0 else v * scale,
                                  source=f"{path}:{s.selector}"))
        start, end = int(self.t_min), int(self.t_max)
        if self.header_time and signals:
            start = min(int(sg.t_ns[0]) for sg in signals)
            end = max(int(sg.t_ns[-1]) for sg in signals)
            notes.append(f"times from the messages' header stamps (--time-source header): "
                         f"{(start - self.t_min) / 1e9:+.6g} s from the first log_time")
        return LogSignals(path=path, format=self.fmt, start_ns=start, end_ns=end,
                          signals=tuple(signals), notes=notes)


