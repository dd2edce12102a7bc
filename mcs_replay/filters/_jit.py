"""The one place that imports numba: kernels are compiled on first use, not on import.

``jit_kernel(func)`` returns a callable that compiles ``func`` with
``numba.njit(cache=True, nogil=True)`` the first time it is called (once, whatever
the threads calling: a batch shared among threads may start with it), so that
importing a filter module (and so ``mcs-replay --help``) does not pay for numba.

Small jobs do not pay for numba at all: a kernel declared with ``plain_work`` (the filters' own
kernels) runs as plain Python -- the same function, the same float64 operations in the same order,
so the same results to the last bit (``tests/test_filters.py`` holds the two equal) -- while numba
is not loaded yet and the plain work of the process stays within :data:`PLAIN_BUDGET`. Importing
numba and loading even cached kernels costs about 0.5-1 s (numba imports scipy.linalg and
LLVM), compiling them on a first run after install several seconds; the plain kernels cost
~1-3 µs a sample. ``tests/bench/bench_startup.py`` measures both and the break-even.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["PLAIN_BUDGET", "jit_kernel", "plain_fits", "plain_work_left"]

PLAIN_BUDGET = int(os.environ.get("MCS_REPLAY_PLAIN_BUDGET", "200000"))
"""Work units (samples, or samples × sub-steps) a process runs through plain kernels before it loads
numba instead: ~0.2-0.6 s of plain Python, at or below the cost of importing numba and loading the
cached kernels (measured: ``tests/bench/bench_startup.py``). ``MCS_REPLAY_PLAIN_BUDGET=0`` always
compiles."""

_PLAIN_USED = [0]
_LOCK = threading.Lock()


def plain_work_left() -> int:
    """How many work units the plain kernels may still take in this process (0 once numba is loaded).

    Returns
    -------
    int
        :data:`PLAIN_BUDGET` less what plain kernels have run, or 0 once numba is imported.
    """
    if "numba" in sys.modules:
        return 0
    return max(0, PLAIN_BUDGET - _PLAIN_USED[0])


def plain_fits(work: int) -> bool:
    """Whether a job of ``work`` units can run plain; if it cannot, the budget is spent now, so that every
    kernel of the job is compiled (a job past the budget pays numba once, not plain work first and numba
    after).

    Parameters
    ----------
    work : int
        The job's work units, all its kernel calls together.

    Returns
    -------
    bool
        True if it fits in :func:`plain_work_left`.
    """
    with _LOCK:
        if "numba" not in sys.modules and _PLAIN_USED[0] + work <= PLAIN_BUDGET:
            return True
        _PLAIN_USED[0] = max(_PLAIN_USED[0], PLAIN_BUDGET)
        return False


def _take_plain(work: int) -> bool:
    """Whether a call of ``work`` units runs plain (and count it if so)."""
    with _LOCK:
        if "numba" in sys.modules or _PLAIN_USED[0] + work > PLAIN_BUDGET:
            return False
        _PLAIN_USED[0] += work
        return True


def jit_kernel(func: Callable[..., Any] | None = None, *,
               plain_work: Callable[..., int] | None = None) -> Any:
    """Wrap ``func`` so that it is compiled by numba on its first call.

    Parameters
    ----------
    func : callable
        A function numba's nopython mode can compile (``@jit_kernel`` or
        ``@jit_kernel(plain_work=...)``).
    plain_work : callable, optional
        Given the call's arguments, its work in units (e.g. ``x.shape[0]``): the call runs ``func``
        as plain Python while numba is not loaded and the process's plain work stays within
        :data:`PLAIN_BUDGET`. None: always compiled.

    Returns
    -------
    callable
        The kernel; ``.py_func`` is ``func``, ``.compiled()`` the numba dispatcher.
    """
    if func is None:
        return functools.partial(jit_kernel, plain_work=plain_work)
    compiled: list[Callable[..., Any]] = []
    lock = threading.Lock()

    def dispatcher() -> Callable[..., Any]:
        if not compiled:
            with lock:
                if not compiled:
                    from numba import njit

                    compiled.append(njit(cache=True, nogil=True)(func))
        return compiled[0]

    @functools.wraps(func)
    def call(*args: Any) -> Any:
        if not compiled and plain_work is not None and _take_plain(int(plain_work(*args))):
            return func(*args)
        return dispatcher()(*args)

    call.py_func = func  # type: ignore[attr-defined]
    call.compiled = dispatcher  # type: ignore[attr-defined]
    return call
