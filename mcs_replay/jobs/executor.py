"""Where the work of ``sweep`` and ``tune`` runs: this process, local worker processes, or a Dask cluster.

One interface, :class:`Executor`, with three implementations:

- :class:`InlineExecutor` -- in this process, one piece after the other;
- :class:`ProcessExecutor` -- a local process pool (``--jobs N``): fork on Linux,
  so the workers start with the modules and compiled kernels already loaded;
- :class:`DaskExecutor` -- an existing Dask distributed cluster (``--cluster ADDRESS``,
  the optional extra ``pip install 'mcs-replay[cluster]'``), or one started for the run
  (``--cluster local[:N]``, :func:`start_local_cluster`).

:meth:`Executor.map` runs a top-level function over a list of argument tuples
(picklable) and returns the results in the list's order, calling ``on_done`` as each piece
finishes (in completion order: the progress bar moves as work comes back). The
first error a piece raises is re-raised in the caller, with its type and message
(an :class:`~mcs_replay.exceptions.McsReplayError` stays one); with ``keep_going`` an
input error comes back as a :class:`PieceFailed` in the piece's place instead.

No lost work: a piece whose worker dies is run again -- a ``--jobs`` pool is restarted
(:data:`POOL_RESTARTS`), Dask reruns it and retries unexpected errors (:data:`DASK_RETRIES`),
and shared data lost with its workers is sent again. The workers this module starts get
:data:`WORKER_MALLOC_ENV`. :func:`connect_cluster` fails in one line within its timeout
against whatever is not a Dask scheduler.

What travels is the work's description: ``sweep`` sends each piece's log as a path or URL and its options,
and the workers read their own logs (:mod:`mcs_replay.io.remote`), so the client's memory and time do not
grow with the fleet; :meth:`Executor.share` sends data every piece needs once.
"""

from __future__ import annotations

import re
import socket
import struct
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from ..exceptions import McsReplayError, McsReplayWarning, SpecError

__all__ = [
    "CONNECT_TIMEOUT_S",
    "CRASH_HOOK",
    "DASK_RETRIES",
    "IN_FLIGHT_PER_THREAD",
    "POOL_RESTARTS",
    "WORKER_MALLOC_ENV",
    "DaskExecutor",
    "Executor",
    "InlineExecutor",
    "PieceFailed",
    "ProcessExecutor",
    "apply_worker_malloc",
    "connect_cluster",
    "make_executor",
    "start_local_cluster",
]

CONNECT_TIMEOUT_S = 5.0
"""How long ``--cluster`` waits for the scheduler to answer (and for a first worker), s."""

DASK_RETRIES = 2
"""How many times Dask reruns a piece that failed with an unexpected error (``retries`` of each submit).

A piece whose worker died is rerun by the scheduler itself (up to its
``distributed.scheduler.allowed-failures``, 3 by default); an error of the input (a
:class:`~mcs_replay.exceptions.McsReplayError`) is not retried: it would fail the same way again. Pieces
whose shared data went with a worker are rerun as often, after the data is sent again."""

IN_FLIGHT_PER_THREAD = 4
"""How many pieces per worker thread a Dask map keeps submitted at once; the next goes out as one comes
back. The client and the scheduler hold a window of pieces, not the whole map: their memory does not grow
with the number of pieces (a sweep's fleet)."""

POOL_RESTARTS = 2
"""How many times a ``--jobs`` pool whose worker process died (killed, out of memory) is restarted, its
unfinished pieces resubmitted, before the run gives up."""

CRASH_HOOK = "MCS_REPLAY_TEST_CRASH_ONCE"
"""Test hook, an environment variable ``INDEX:MARKER``: the worker that starts piece ``INDEX`` of a map
exits at once (``os._exit``) if it can create the file ``MARKER`` -- so once, the first time.
Unset: nothing."""

WORKER_MALLOC_ENV: dict[str, str] = {"MALLOC_TRIM_THRESHOLD_": str(32 << 20),
                                     "MALLOC_MMAP_THRESHOLD_": str(32 << 20)}
"""glibc malloc settings of the workers this tool starts itself (``--cluster local``, ``--jobs``).

Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536`` (``distributed.nanny.pre-spawn-environ``):
setting it at all switches off glibc's dynamic mmap threshold, so every array above 128 KiB is mapped,
faulted in and unmapped again on each allocation. Here arrays up to 32 MiB (glibc's largest mmap
threshold) come from the heap and free memory above 32 MiB at its top goes back to the system
(``tests/bench/bench_malloc.py`` measures it). The ``--jobs`` workers are forked, too late for the
variables: they get the same through ``mallopt`` (:func:`apply_worker_malloc`). A variable set in the
environment wins over these."""

_MALLOPT = {"MALLOC_TRIM_THRESHOLD_": -1, "MALLOC_MMAP_THRESHOLD_": -3}  # glibc's M_TRIM_/M_MMAP_THRESHOLD

_applied_malloc: dict[str, int] = {}


def apply_worker_malloc() -> dict[str, int]:
    """Give this process :data:`WORKER_MALLOC_ENV` through glibc's ``mallopt`` (Linux; elsewhere nothing).

    A variable the environment sets is left as it is (glibc read it when the process started).

    Returns
    -------
    dict
        The settings applied, variable name -> bytes.
    """
    import ctypes
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return {}
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc
        return {}
    for name, value in WORKER_MALLOC_ENV.items():
        if name not in os.environ and mallopt(_MALLOPT[name], int(value)) == 1:
            _applied_malloc[name] = int(value)
    return dict(_applied_malloc)

_LOCAL = re.compile(r"^local(?::(?P<n>\d+))?$")

_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z][a-z0-9+.-]*)://)?(?P<host>\[[0-9a-fA-F:.]+\]|[^\s/:\[\]]+)"
                      r":(?P<port>\d{1,5})$")
_SCHEMES = ("tcp", "tls", "ws", "wss")


class PieceFailed:
    """A piece's :class:`~mcs_replay.exceptions.McsReplayError` as a value: what ``map(...,
    keep_going=True)`` returns in place of that piece's result (and how a worker hands the error back, so
    that Dask does not retry it).

    Parameters
    ----------
    error : McsReplayError
        What the piece raised.
    """

    def __init__(self, error: McsReplayError) -> None:
        self.error = error
        """What the piece raised."""


def _crash_hook(index: int) -> None:
    import os

    hook = os.environ.get(CRASH_HOOK)
    if not hook:
        return
    at, _, marker = hook.partition(":")
    if int(at) != index:
        return
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os._exit(70)  # the worker process dies mid-run, as a killed one does


def _run_piece(fn: Callable[..., Any], index: int, args: tuple[Any, ...]) -> Any:
    """``fn(*args)`` on a worker; an error of the input comes back as a :class:`PieceFailed` value."""
    _crash_hook(index)
    try:
        return fn(*args)
    except McsReplayError as e:
        return PieceFailed(e)


def _result(value: Any, keep_going: bool) -> Any:
    if isinstance(value, PieceFailed) and not keep_going:
        raise value.error
    return value


class Executor:
    """Runs pieces of work and collects their results (module docstring)."""

    workers: int = 1
    """How many pieces run at once (at least 1)."""

    description: str = "in this process"
    """Where the work runs, for the user."""

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]],
            on_done: Callable[[int], None] | None = None, keep_going: bool = False,
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Run ``fn(*args)`` for every argument tuple; return the results in order.

        Parameters
        ----------
        fn : callable
            A top-level (picklable) function.
        items : sequence of tuple
            Its arguments, one tuple per piece of work (picklable; may hold :meth:`share` handles).
        on_done : callable, optional
            Called with a piece's index as soon as its result is in (or its error, with ``keep_going``).
        keep_going : bool
            A piece that raises a :class:`~mcs_replay.exceptions.McsReplayError` gives a
            :class:`PieceFailed` in its place, and the others run on; False: the first such error is raised.
            Other errors are always raised.
        on_result : callable, optional
            Called with a piece's index and its result (or :class:`PieceFailed`) as soon as it is in, before
            ``on_done``, in this process: where a caller streams the results away (a sweep's results
            dataset), so that an interrupted map leaves every piece finished before.

        Returns
        -------
        list
            ``fn(*args)`` for every tuple, in order.
        """
        results = []
        for i, args in enumerate(items):
            value = _run_piece(fn, -1, args)
            results.append(_result(value, keep_going))
            if on_result is not None:
                on_result(i, value)
            if on_done is not None:
                on_done(i)
        return results

    def share(self, value: Any) -> Any:
        """A handle to ``value`` that ``map``'s argument tuples may hold instead of the value.

        On a cluster the value is sent to every worker once (not once per piece); locally it is the value.

        Parameters
        ----------
        value : Any
            Data every piece of work needs (picklable).

        Returns
        -------
        Any
            What to put in the argument tuples; the function receives the value.
        """
        return value

    def close(self) -> None:
        """Release the workers (a connection to a cluster is closed; the cluster keeps running)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InlineExecutor(Executor):
    """Everything in this process, one piece after the other."""


class ProcessExecutor(Executor):
    """A pool of local worker processes.

    Parameters
    ----------
    workers : int
        The pool's size (>= 2 to be worth it).
    """

    def __init__(self, workers: int) -> None:
        import multiprocessing
        import sys
        from concurrent.futures import ProcessPoolExecutor

        self.workers = int(workers)
        self.description = f"{self.workers} worker processes"
        # Linux: fork -- the workers start with this process's modules (and compiled kernels) already loaded,
        # and do not re-run the main module (``python -m mcs_replay`` has no ``__main__`` guard). Elsewhere:
        # spawn.
        method = "fork" if sys.platform.startswith("linux") else "spawn"
        self._new_pool = lambda: ProcessPoolExecutor(max_workers=self.workers,
                                                     mp_context=multiprocessing.get_context(method),
                                                     initializer=apply_worker_malloc)
        self._pool = self._new_pool()

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]],
            on_done: Callable[[int], None] | None = None, keep_going: bool = False,
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Run ``fn`` on every item in the pool, results in order; a worker's error is raised here.

        Parameters
        ----------
        fn, items, on_done, keep_going, on_result
            As :meth:`Executor.map`.
        """
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        results: list[Any] = [None] * len(items)
        pending = set(range(len(items)))
        restarts = 0

        def take(f: Any, i: int) -> None:
            results[i] = _result(f.result(), keep_going)  # re-raises a worker's error here
            pending.discard(i)
            if on_result is not None:
                on_result(i, results[i])
            if on_done is not None:
                on_done(i)

        while True:
            futures: dict[Any, int] = {}
            try:
                for i in sorted(pending):
                    futures[self._pool.submit(_run_piece, fn, i, items[i])] = i  # raises if the pool broke
                for f in as_completed(futures):
                    take(f, futures[f])
                return results
            except BrokenProcessPool:
                # a worker died: what finished before is kept, the rest runs again in a new pool
                for f, i in futures.items():
                    if i in pending and f.done() and not f.cancelled() and f.exception() is None:
                        take(f, i)
                if restarts == POOL_RESTARTS:
                    raise McsReplayError(f"a worker process died {restarts + 1} times (killed, or out of "
                                         f"memory?); {len(pending)} of {len(items)} pieces unfinished",
                                         where="--jobs") from None
                restarts += 1
                warnings.warn(McsReplayWarning(
                    f"a worker process died (killed, or out of memory?): restarted the pool, {len(pending)} "
                    f"unfinished piece{'s' if len(pending) != 1 else ''} run again"), stacklevel=2)
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = self._new_pool()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise

    def close(self) -> None:
        """Shut the pool down (pending pieces are cancelled)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """The workers of a Dask distributed cluster, through a :class:`distributed.Client`.

    Parameters
    ----------
    client : distributed.Client
        A connected client (:func:`connect_cluster`).
    """

    def __init__(self, client: Any) -> None:
        self.client = client
        self.cluster: Any = None
        """A cluster this executor started itself (:func:`start_local_cluster`), closed with it."""
        self._shared: dict[Any, list[Any]] = {}  # a share()'s original key -> [value, its current future]
        n = len(client.scheduler_info().get("workers", {}))
        threads = sum(client.nthreads().values()) or n
        self.workers = max(1, int(threads))
        self.description = f"the Dask cluster at {client.scheduler.address} ({n} workers, {threads} threads)"

    def map(self, fn: Callable[..., Any], items: Sequence[tuple[Any, ...]],
            on_done: Callable[[int], None] | None = None, keep_going: bool = False,
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Run ``fn`` (which the workers import from mcs_replay) on every item on the cluster, in order.

        A piece that fails unexpectedly is rerun by Dask (:data:`DASK_RETRIES`); one whose worker died
        by the scheduler. Pieces cancelled because a shared value was lost with its worker (scattered data
        cannot be recomputed; Dask keeps one replica of it once the pieces are placed) are run again, up to
        :data:`DASK_RETRIES` times, after the value is sent again. At most :data:`IN_FLIGHT_PER_THREAD`
        pieces per worker thread are submitted at a time.

        Parameters
        ----------
        fn, items, on_done, keep_going, on_result
            As :meth:`Executor.map`; a :meth:`share` handle in ``items`` arrives as its value.
        """
        from distributed import as_completed

        results: list[Any] = [None] * len(items)
        pending = set(range(len(items)))
        rounds = 0
        window = max(2, IN_FLIGHT_PER_THREAD * self.workers)
        while True:
            queue = iter(sorted(pending))
            futures: dict[Any, int] = {}  # the pieces in flight

            def submit_next(ac: Any = None) -> Any:
                i = next(queue, None)  # noqa: B023 - this round's queue
                if i is None:
                    return None
                f = self.client.submit(_run_piece, fn, i, self._current(items[i]), pure=False,
                                       retries=DASK_RETRIES)
                futures[f] = i  # noqa: B023
                if ac is not None:
                    ac.add(f)
                return f

            first = [f for f in (submit_next() for _ in range(window)) if f is not None]
            lost = []
            try:
                done = as_completed(first, loop=self.client.loop)
                for f in done:
                    i = futures.pop(f)
                    submit_next(done)  # the next piece goes out before this one's result is handled
                    if f.status == "cancelled":  # its shared data went with a worker
                        lost.append(i)
                        continue
                    value = f.result()
                    del f  # the result's last reference on the cluster goes: the worker frees it
                    results[i] = _result(value, keep_going)  # re-raises a worker's error, with its type
                    pending.discard(i)
                    if on_result is not None:
                        on_result(i, results[i])
                    if on_done is not None:
                        on_done(i)
            except BaseException:
                self.client.cancel(list(futures))
                raise
            if not lost:
                return results
            if rounds == DASK_RETRIES:
                raise McsReplayError(f"{len(lost)} of {len(items)} pieces lost their data with a worker "
                                     f"{rounds + 1} times; the cluster loses workers", where="--cluster")
            rounds += 1
            resent = self._reshare({a.key for i in lost for a in items[i] if self._is_share(a)})
            warnings.warn(McsReplayWarning(
                f"a Dask worker was lost with the data of {len(lost)} piece{'s' if len(lost) != 1 else ''}: "
                f"sent {resent} shared value{'s' if resent != 1 else ''} again and reran them"), stacklevel=2)

    def share(self, value: Any) -> Any:
        """Send ``value`` to every worker once; the argument tuples hold the returned future.

        The value is kept here too, to send it again if the workers holding it are lost.

        Parameters
        ----------
        value : Any
            Data every piece needs.

        Returns
        -------
        distributed.Future
            Dask hands the pieces the value in its place.
        """
        future = self.client.scatter(value, broadcast=True, hash=False)
        self._shared[future.key] = [value, future]
        return future

    def _is_share(self, arg: Any) -> bool:
        return getattr(arg, "key", None) in self._shared

    def _current(self, args: tuple[Any, ...]) -> tuple[Any, ...]:
        """``args`` with every :meth:`share` handle replaced by its current future (sent again if lost)."""
        if not self._shared:
            return args
        return tuple(self._shared[a.key][1] if self._is_share(a) else a for a in args)

    def _reshare(self, keys: set[Any]) -> int:
        """Send again those of the shared values ``keys`` (their handles' keys) that no worker holds."""
        resent = 0
        for key in keys:
            value, future = self._shared[key]
            if future.status == "finished" and self.client.who_has(future).get(future.key):
                continue
            self._shared[key][1] = self.client.scatter(value, broadcast=True, hash=False)
            resent += 1
        return resent

    def close(self) -> None:
        """Close the connection (the cluster keeps running, unless this tool started it)."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _worker_version() -> str:
    from .. import __version__

    return __version__


_HANDSHAKE_MAX = 1 << 20
"""A Dask scheduler's first message (its handshake: compression, Python and pickle versions) is a few
hundred bytes; a length above this is something else talking (an HTTP or SSH server's first bytes)."""


def _recv_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    """``n`` bytes from ``sock`` before ``deadline`` (``time.monotonic``); fewer if the peer closes."""
    chunks, got = [], 0
    while got < n:
        sock.settimeout(max(1e-3, deadline - time.monotonic()))
        chunk = sock.recv(n - got)  # socket.timeout (a TimeoutError) once the deadline passes
        if not chunk:
            break
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def _probe_scheduler(host: str, port: int, text: str, timeout: float, deadline: float) -> None:
    """Check that a Dask scheduler speaks at ``host:port`` before a :class:`distributed.Client` connects.

    Dask's own connect waits without a limit for the scheduler's handshake once TCP is up, and reads
    whatever comes first as a frame length (an HTTP server's ``HTTP/1.1`` is 3.5 EiB). A scheduler writes
    its handshake as soon as it accepts: here it is read with a deadline and its length checked, then
    the same handshake is written back (the protocol is symmetric) so the scheduler sees a well-formed
    connection that closes, not a failed handshake.

    Raises
    ------
    SpecError
        If nothing listens, the peer says nothing in time, or what it says is not a Dask handshake.
    """
    where = "--cluster"
    try:
        sock = socket.create_connection((host, port), timeout=max(1e-3, deadline - time.monotonic()))
    except OSError as e:
        reason = "nothing listens there" if isinstance(e, ConnectionRefusedError) else type(e).__name__
        raise SpecError(f"no Dask scheduler answers at {text} within {timeout:g} s ({reason})",
                        where=where) from None
    with sock:
        try:
            head = _recv_exactly(sock, 8, deadline)
            if len(head) < 8:
                raise SpecError(f"{text} closed the connection without a word: not a Dask scheduler",
                                where=where)
            (size,) = struct.unpack("Q", head)  # Dask's TCP framing: a native uint64 byte count, the bytes
            if not 0 < size <= _HANDSHAKE_MAX:
                raise SpecError(f"{text} answers, but not as a Dask scheduler (its first bytes: {head!r}...)",
                                where=where)
            body = _recv_exactly(sock, size, deadline)
            if len(body) < size:
                raise SpecError(f"{text} closed the connection mid-handshake: not a Dask scheduler",
                                where=where)
            sock.settimeout(max(1e-3, deadline - time.monotonic()))
            sock.sendall(head + body)
        except TimeoutError:
            raise SpecError(f"no Dask scheduler answers at {text} within {timeout:g} s (something accepts "
                            "connections there but does not speak Dask's protocol)", where=where) from None
        except OSError as e:
            raise SpecError(f"no Dask scheduler answers at {text} ({type(e).__name__}: {e})",
                            where=where) from None


def _client_within(client_class: Any, text: str, timeout: float, deadline: float) -> Any:
    """A :class:`distributed.Client` connected to ``text``, or a one-line error once ``deadline`` passes.

    The client is made in a daemon thread: whatever the peer does, this returns about ``timeout`` seconds
    after the start (a client still connecting then is left to its thread, and closed if it ever connects).
    """
    where = "--cluster"
    box: dict[str, Any] = {}
    lock = threading.Lock()

    def connect() -> None:
        try:
            result = ("client", client_class(text, timeout=timeout, set_as_default=False))
        except BaseException as e:  # handed to the caller
            result = ("error", e)
        with lock:
            box[result[0]] = result[1]
            late = box.get("late", False)
        if late and result[0] == "client":
            result[1].close()

    thread = threading.Thread(target=connect, name="mcs-replay-cluster-connect", daemon=True)
    thread.start()
    thread.join(max(0.0, deadline - time.monotonic()) + 2.0)  # Dask's own timeout first, this a backstop
    with lock:
        if not box:
            box["late"] = True
            raise SpecError(f"the Dask scheduler at {text} did not finish connecting within {timeout:g} s",
                            where=where)
    error = box.get("error")
    if error is None:
        return box["client"]
    if isinstance(error, (OSError, TimeoutError, ValueError, MemoryError)):
        raise SpecError(f"no Dask scheduler answers at {text} within {timeout:g} s ({type(error).__name__})",
                        where=where) from None
    raise error


def connect_cluster(address: str, timeout: float = CONNECT_TIMEOUT_S) -> DaskExecutor:
    """Connect to the Dask scheduler at ``address``; fail within about ``timeout`` seconds.

    Parameters
    ----------
    address : str
        ``[tcp://]HOST:PORT`` (also ``tls://``, ``ws://``, ``wss://``), e.g. ``tcp://10.0.0.5:8786``;
        or ``local[:N]``: start a cluster of N local worker processes for this run
        (:func:`start_local_cluster`).
    timeout : float
        Seconds to wait for the scheduler to answer, and again for a first worker.

    Returns
    -------
    DaskExecutor
        Connected; the cluster has at least one worker, each running this version of mcs-replay.

    Raises
    ------
    SpecError
        If Dask distributed is not installed, the address is malformed, nothing answers
        there in time, what answers is not a Dask scheduler (an HTTP server, a port that never
        says a word: checked before Dask's client, which would wait for ever), the cluster has no
        worker, or its workers run no or another mcs-replay.
    """
    where = "--cluster"
    try:
        from distributed import Client
    except ImportError:
        raise SpecError("--cluster needs Dask distributed: pip install 'mcs-replay[cluster]'",
                        where=where) from None
    from .. import __version__

    text = address.strip()
    local = _LOCAL.match(text)
    if local is not None:
        if local["n"] is not None and int(local["n"]) < 1:
            raise SpecError(f"{address!r}: a local cluster needs at least one worker", where=where)
        return start_local_cluster(int(local["n"]) if local["n"] else None)
    m = _ADDRESS.match(text)
    if m is None or (m["scheme"] or "tcp") not in _SCHEMES or not 0 < int(m["port"]) < 65536:
        raise SpecError(f"{address!r} is not a scheduler address (tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)",
                        where=where)
    if m["scheme"] is None:
        text = f"tcp://{text}"
    deadline = time.monotonic() + timeout
    if (m["scheme"] or "tcp") == "tcp":
        _probe_scheduler(m["host"].strip("[]"), int(m["port"]), text, timeout, deadline)
    client = _client_within(Client, text, timeout, deadline)
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError) as e:
            raise SpecError(f"the Dask cluster at {text} has no worker (start one: dask worker {text})",
                            where=where) from e
        try:
            versions = client.run(_worker_version)
        except Exception as e:
            raise SpecError(f"the workers of {text} cannot run mcs-replay (install mcs-replay {__version__} "
                            f"on every worker): {type(e).__name__}: {e}", where=where) from None
        other = sorted({v for v in versions.values() if v != __version__})
        if other:
            raise SpecError(f"the workers of {text} run mcs-replay {', '.join(other)}, this is "
                            f"{__version__}: install the same version everywhere", where=where)
        return DaskExecutor(client)
    except BaseException:
        client.close()
        raise


def start_local_cluster(workers: int | None = None) -> DaskExecutor:
    """Start a Dask cluster of local worker processes for this run (``--cluster local[:N]``).

    The workers run one thread each, with :data:`WORKER_MALLOC_ENV` in place of Dask's malloc setting.

    Parameters
    ----------
    workers : int, optional
        How many worker processes; default one per CPU.

    Returns
    -------
    DaskExecutor
        Connected; closing it stops the cluster.

    Raises
    ------
    SpecError
        If Dask distributed is not installed.
    """
    import os

    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise SpecError("--cluster needs Dask distributed: pip install 'mcs-replay[cluster]'",
                        where="--cluster") from None
    n = int(workers) if workers else max(1, os.cpu_count() or 1)
    environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", default={}), **WORKER_MALLOC_ENV}
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, protocol="tcp",
                               host="127.0.0.1", dashboard_address=None)
    try:
        client = Client(cluster, set_as_default=False)
        client.wait_for_workers(n)
        executor = DaskExecutor(client)
    except BaseException:
        cluster.close()
        raise
    executor.cluster = cluster
    executor.description = executor.description.replace("the Dask cluster at", "a local Dask cluster at")
    return executor


def make_executor(workers: int, cluster: str | None = None) -> Executor:
    """The executor of a job: the cluster if one is given, else a process pool of ``workers``, else inline.

    Parameters
    ----------
    workers : int
        Local worker processes (1: in this process). Ignored with ``cluster``.
    cluster : str, optional
        A Dask scheduler's address (:func:`connect_cluster`).

    Returns
    -------
    Executor
        Use it as a context manager (it is closed at the end).

    Raises
    ------
    McsReplayError
        If the cluster cannot be used (:func:`connect_cluster`).
    """
    if cluster is not None:
        return connect_cluster(cluster, CONNECT_TIMEOUT_S)  # read here: tests shorten it
    if workers > 1:
        return ProcessExecutor(workers)
    return InlineExecutor()

