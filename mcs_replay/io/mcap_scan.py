"""Compiled scans for the bulk MCAP paths: a chunk's records framed, JSON messages matched to a template.

:func:`frame_records` walks a decompressed chunk's records (opcode, length,
and for a message its channel id and log time) in one compiled loop instead of
a ``struct.unpack_from`` per record; :func:`match_template` checks many JSON
messages against a :class:`~mcs_replay.io.decode.JsonTemplate` (the bytes of a
reference message with its number tokens cut out) and finds each number
token; :func:`gather_tokens` copies one column of tokens into one buffer, so
that Arrow converts them to float64 in one call. The kernels are compiled by
numba on first use (:func:`~mcs_replay.filters._jit.jit_kernel`, cached on
disk). Anything a kernel refuses goes to the record-by-record or
message-by-message code, which says what is wrong.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..filters._jit import jit_kernel

__all__ = ["frame_records", "gather_tokens", "match_template"]


def _u64(buf: Any, p: int) -> Any:
    v = np.uint64(0)
    for i in range(8):
        v |= np.uint64(buf[p + i]) << np.uint64(8 * i)
    return v


def _frame_kernel(buf: Any) -> Any:
    n = buf.shape[0]
    pos = 0
    count = 0
    while pos < n:
        if n - pos < 9:
            return pos, np.empty(0, np.uint8), np.empty(1, np.int64), np.empty(0, np.int64), \
                np.empty(0, np.uint64)
        length = np.uint64(0)
        for i in range(8):
            length |= np.uint64(buf[pos + 1 + i]) << np.uint64(8 * i)
        if length > np.uint64(n - pos - 9):
            return pos, np.empty(0, np.uint8), np.empty(1, np.int64), np.empty(0, np.int64), \
                np.empty(0, np.uint64)
        if buf[pos] == 5 and length < np.uint64(22):
            return pos, np.empty(0, np.uint8), np.empty(1, np.int64), np.empty(0, np.int64), \
                np.empty(0, np.uint64)
        count += 1
        pos += 9 + np.int64(length)
    ops = np.empty(count, np.uint8)
    starts = np.empty(count + 1, np.int64)
    ch = np.zeros(count, np.int64)
    lt = np.zeros(count, np.uint64)
    pos = 0
    for k in range(count):
        length = np.uint64(0)
        for i in range(8):
            length |= np.uint64(buf[pos + 1 + i]) << np.uint64(8 * i)
        op = buf[pos]
        ops[k] = op
        starts[k] = pos
        if op == 5:
            ch[k] = np.int64(buf[pos + 9]) | (np.int64(buf[pos + 10]) << 8)
            v = np.uint64(0)
            for i in range(8):
                v |= np.uint64(buf[pos + 15 + i]) << np.uint64(8 * i)
            lt[k] = v
        pos += 9 + np.int64(length)
    starts[count] = pos
    return -1, ops, starts, ch, lt


_frame = jit_kernel(_frame_kernel)


def frame_records(data: Any) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frame a decompressed chunk's records.

    Parameters
    ----------
    data : bytes-like
        The chunk's records.

    Returns
    -------
    bad : int
        -1 if every record fits (a message record has its 22 bytes of fields); else the byte
        offset of the first record that does not (the arrays are then empty).
    ops : numpy.ndarray
        Shape (n,), uint8: each record's opcode.
    starts : numpy.ndarray
        Shape (n + 1,), int64: where each record starts, bytes, then the end of the last.
    channel : numpy.ndarray
        Shape (n,), int64: a message's channel id (0 for other records).
    log_time : numpy.ndarray
        Shape (n,), uint64: a message's log time, ns (0 for other records).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    bad, ops, starts, ch, lt = _frame(buf)
    return int(bad), ops, starts, ch, lt


def _match_kernel(buf: Any, starts: Any, ends: Any, seg: Any, seg_offs: Any, want: Any) -> Any:
    m = starts.shape[0]
    n_holes = seg_offs.shape[0] - 2
    n_want = want.shape[0]
    ok = np.zeros(m, np.bool_)
    tok_s = np.zeros((m, n_want), np.int64)
    tok_e = np.zeros((m, n_want), np.int64)
    integer = np.zeros((m, n_want), np.bool_)
    col = np.full(n_holes + 1, -1, np.int64)
    for j in range(n_want):
        col[want[j]] = j
    for i in range(m):
        p = starts[i]
        end = ends[i]
        good = True
        for h in range(n_holes + 1):
            a = seg_offs[h]
            size = seg_offs[h + 1] - a
            if p + size > end:
                good = False
                break
            for k in range(size):
                if buf[p + k] != seg[a + k]:
                    good = False
                    break
            if not good:
                break
            p += size
            if h == n_holes:
                break
            # a JSON number: -?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][-+]?[0-9]+)?
            q = p
            if q < end and buf[q] == 45:
                q += 1
            if q >= end:
                good = False
                break
            c = buf[q]
            if c == 48:
                q += 1
            elif 49 <= c <= 57:
                q += 1
                while q < end and 48 <= buf[q] <= 57:
                    q += 1
            else:
                good = False
                break
            whole = True
            if q < end and buf[q] == 46:
                whole = False
                q += 1
                if q >= end or not 48 <= buf[q] <= 57:
                    good = False
                    break
                while q < end and 48 <= buf[q] <= 57:
                    q += 1
            if q < end and (buf[q] == 101 or buf[q] == 69):
                whole = False
                q += 1
                if q < end and (buf[q] == 43 or buf[q] == 45):
                    q += 1
                if q >= end or not 48 <= buf[q] <= 57:
                    good = False
                    break
                while q < end and 48 <= buf[q] <= 57:
                    q += 1
            j = col[h]
            if j >= 0:
                tok_s[i, j] = p
                tok_e[i, j] = q
                integer[i, j] = whole
            p = q
        ok[i] = good and p == end
    return ok, tok_s, tok_e, integer


_match = jit_kernel(_match_kernel)


def match_template(buf: Any, starts: np.ndarray, ends: np.ndarray, segments: np.ndarray,
                   seg_offs: np.ndarray, want: np.ndarray) -> tuple[np.ndarray, ...]:
    """Match JSON messages to a template: its segments, each two with one JSON number token between.

    Parameters
    ----------
    buf : bytes-like
        The buffer holding the messages.
    starts, ends : numpy.ndarray
        Shape (m,), int64: where each message's data starts and ends in ``buf``.
    segments : numpy.ndarray
        Shape (total,), uint8: the template's segments, concatenated.
    seg_offs : numpy.ndarray
        Shape (holes + 2,), int64: segment ``h`` is ``segments[seg_offs[h]:seg_offs[h + 1]]``.
    want : numpy.ndarray
        Shape (w,), int64: the holes whose tokens are wanted.

    Returns
    -------
    ok : numpy.ndarray
        Shape (m,), bool: the message is the segments with a number token in each hole, nothing else.
    tok_start, tok_end : numpy.ndarray
        Shape (m, w), int64: where each wanted token is in ``buf`` (where ``ok``).
    integer : numpy.ndarray
        Shape (m, w), bool: the token has no fraction and no exponent (JSON reads it as an integer).
    """
    b = np.frombuffer(buf, dtype=np.uint8)
    return _match(b, starts.astype(np.int64), ends.astype(np.int64), segments, seg_offs, want)


def _gather_kernel(buf: Any, s: Any, e: Any, ok: Any) -> Any:
    m = s.shape[0]
    offs = np.empty(m + 1, np.int32)
    total = 0
    for i in range(m):
        offs[i] = total
        total += (e[i] - s[i]) if ok[i] else 1
    offs[m] = total
    out = np.empty(total, np.uint8)
    for i in range(m):
        o = offs[i]
        if ok[i]:
            for k in range(e[i] - s[i]):
                out[o + k] = buf[s[i] + k]
        else:
            out[o] = 48  # "0": a placeholder, never used
    return offs, out


_gather = jit_kernel(_gather_kernel)


def gather_tokens(buf: Any, s: np.ndarray, e: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copy the tokens ``buf[s[i]:e[i]]`` (``"0"`` where not ``ok[i]``) into one buffer.

    Parameters
    ----------
    buf : bytes-like
        The buffer holding them.
    s, e : numpy.ndarray
        Shape (m,), int64: where each token starts and ends.
    ok : numpy.ndarray
        Shape (m,), bool: which are real.

    Returns
    -------
    offsets : numpy.ndarray
        Shape (m + 1,), int32: token ``i`` is ``data[offsets[i]:offsets[i + 1]]``.
    data : numpy.ndarray
        The tokens, uint8.
    """
    b = np.frombuffer(buf, dtype=np.uint8)
    return _gather(b, np.ascontiguousarray(s), np.ascontiguousarray(e), ok)
