"""Many settings of linear generators over one setpoint at once: the batched kernel of ``sweep``.

Every generator with a :class:`~mcs_replay.filters.LinearForm` is the same
recursion with different matrices, so K settings run as one loop over the
ticks whose innermost loop runs over the settings: blocks of :data:`LANES`
settings keep their coefficients, states and accumulators side by side in
memory, and the compiler turns the loop over a block's settings into vector
instructions. Forms of order 1-2 (mcs, bd, cf2 with the zero-order hold) run
in an order-2 kernel, orders 3-4 (fd, cf2 with the first-order hold) in an
order-4 one. :func:`batch_stats` computes the open-loop
figures of every setting as it goes (sums of squares and peaks) and stores at
most the position q, so that memory traffic stays at the input plus K
accumulators per tick; :func:`run_batch` stores every output.
:func:`run_batch_reference` is the specification (a loop over
:func:`~mcs_replay.filters.run_linear_form`); tests hold the kernel to it.

:func:`noise_gains` gives, in closed form, how much white noise on the input
each output passes (the H2 norm of the form's impulse response).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..exceptions import FilterParameterError
from ._base import FilterOutput, LinearForm, run_linear_form
from ._jit import jit_kernel

__all__ = [
    "MAX_BATCH_ORDER",
    "BatchStats",
    "StackedForms",
    "batch_stats",
    "noise_gains",
    "output_stats",
    "ramp_lag",
    "run_batch",
    "run_batch_reference",
    "stack_forms",
]

MAX_BATCH_ORDER = 4
"""The most states a form may have to run in the batched kernel (mcs, bd, cf2 and fd have 2 to 4);
longer ones (a Savitzky–Golay window) run one by one."""

_STORE_NONE, _STORE_Q, _STORE_ALL = 0, 1, 2


@dataclass(frozen=True, eq=False)
class StackedForms:
    """K linear forms padded to one order m, laid out settings-last for the batched kernel.

    Attributes
    ----------
    A : numpy.ndarray
        Shape (m, m, K): the state transitions.
    B : numpy.ndarray
        Shape (m, K): the input columns.
    C : numpy.ndarray
        Shape (3, m, K): the outputs' dependence on the state.
    D : numpy.ndarray
        Shape (3, K): the outputs' direct dependence on the input.
    s0 : numpy.ndarray
        Shape (m, K): the initial states.
    y0 : numpy.ndarray
        Shape (3, K): tick 0's output of forms that do not read ``x[0]``.
    reads_first : numpy.ndarray
        Shape (K,), bool: whether tick 0 reads ``x[0]``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    s0: np.ndarray
    y0: np.ndarray
    reads_first: np.ndarray

    @property
    def order(self) -> int:
        """The common number of states m."""
        return int(self.A.shape[0])

    def __len__(self) -> int:
        return int(self.A.shape[2])


def stack_forms(forms: Sequence[LinearForm]) -> StackedForms:
    """Pad ``forms`` to their largest order and lay them out for the batched kernel.

    Parameters
    ----------
    forms : sequence of LinearForm
        At least one.

    Returns
    -------
    StackedForms
        C-contiguous float64 arrays, settings on the last axis.

    Raises
    ------
    FilterParameterError
        If ``forms`` is empty.
    """
    if not forms:
        raise FilterParameterError("no linear form to run")
    m = max(1, max(f.order for f in forms))
    padded = [f.padded(m) for f in forms]

    def last(arrays: list[np.ndarray]) -> np.ndarray:
        return np.ascontiguousarray(np.moveaxis(np.stack(arrays), 0, -1), dtype=np.float64)

    return StackedForms(
        A=last([f.A for f in padded]), B=last([f.B for f in padded]), C=last([f.C for f in padded]),
        D=last([f.D for f in padded]), s0=last([f.s0 for f in padded]), y0=last([f.y0 for f in padded]),
        reads_first=np.array([f.reads_first for f in padded], dtype=np.bool_))


class BatchStats(NamedTuple):
    """The open-loop figures of K settings over one setpoint, each of shape (K,).

    Attributes
    ----------
    rms_error : numpy.ndarray
        RMS over the ticks of q - x, unit of x.
    rms_qd, peak_qd : numpy.ndarray
        RMS and largest magnitude of q̇, unit/s.
    rms_qdd, peak_qdd : numpy.ndarray
        RMS and largest magnitude of q̈, unit/s².
    rms_jerk : numpy.ndarray
        RMS over ticks 1..n-1 of (q̈[k] - q̈[k-1]) / h0, unit/s³ (NaN for one tick).
    q : numpy.ndarray or None
        Shape (K, n): q at each tick, when asked for.
    qd : numpy.ndarray or None
        Shape (K, n): q̇ at each tick, unit/s, when asked for.
    """

    rms_error: np.ndarray
    rms_qd: np.ndarray
    peak_qd: np.ndarray
    rms_qdd: np.ndarray
    peak_qdd: np.ndarray
    rms_jerk: np.ndarray
    q: np.ndarray | None
    qd: np.ndarray | None = None


# The kernels work on blocks of LANES settings. A block's coefficients, states and accumulators sit in one
# row of a 2-D array, field after field, each field LANES wide: every address is the block's start plus a
# compile-time constant, so the compiler sees that the fields do not overlap and turns the loop over the
# lanes into vector instructions (with separate arrays it has to prove at run time that they do not alias,
# gives up past a few arrays, and runs the loop one setting at a time, ~3x slower).
LANES = 16
"""Settings per block of the kernels (the last block is padded with idle settings)."""

# order-2 block layout: A (4), B (2), C (6), D (3), state (2), last q̈, accumulators (6), last q and q̇
_A2, _B2, _C2, _D2, _S2, _P2, _ACC2, _Y2 = 0, 4, 6, 12, 15, 17, 18, 24
_F2 = 26
# order-4 block layout: A (16), B (4), C (12), D (3), state (4), last q̈, accumulators (6), last q and q̇
_A4, _B4, _C4, _D4, _S4, _P4, _ACC4, _Y4 = 0, 16, 20, 32, 35, 39, 40, 46
_F4 = 48
_ORDERS = {2: (_A2, _B2, _C2, _D2, _S2, _P2, _ACC2, _F2), 4: (_A4, _B4, _C4, _D4, _S4, _P4, _ACC4, _F4)}


@jit_kernel
def _kernel_2(x, inv_h0, P, store, out):  # pragma: no cover - compiled
    W = LANES
    n = x.shape[0]
    for b in range(P.shape[0]):
        for k in range(1, n):
            xk = x[k]
            for j in range(W):
                s0 = P[b, (_S2 + 0) * W + j]
                s1 = P[b, (_S2 + 1) * W + j]
                q = (P[b, (_C2 + 0) * W + j] * s0 + P[b, (_C2 + 1) * W + j] * s1
                     + P[b, (_D2 + 0) * W + j] * xk)
                qd = (P[b, (_C2 + 2) * W + j] * s0 + P[b, (_C2 + 3) * W + j] * s1
                      + P[b, (_D2 + 1) * W + j] * xk)
                qdd = (P[b, (_C2 + 4) * W + j] * s0 + P[b, (_C2 + 5) * W + j] * s1
                       + P[b, (_D2 + 2) * W + j] * xk)
                P[b, (_S2 + 0) * W + j] = (P[b, (_A2 + 0) * W + j] * s0 + P[b, (_A2 + 1) * W + j] * s1
                                           + P[b, (_B2 + 0) * W + j] * xk)
                P[b, (_S2 + 1) * W + j] = (P[b, (_A2 + 2) * W + j] * s0 + P[b, (_A2 + 3) * W + j] * s1
                                           + P[b, (_B2 + 1) * W + j] * xk)
                e = q - xk
                jerk = (qdd - P[b, _P2 * W + j]) * inv_h0
                P[b, _P2 * W + j] = qdd
                P[b, (_ACC2 + 0) * W + j] += e * e
                P[b, (_ACC2 + 1) * W + j] += qd * qd
                P[b, (_ACC2 + 2) * W + j] = max(P[b, (_ACC2 + 2) * W + j], abs(qd))
                P[b, (_ACC2 + 3) * W + j] += qdd * qdd
                P[b, (_ACC2 + 4) * W + j] = max(P[b, (_ACC2 + 4) * W + j], abs(qdd))
                P[b, (_ACC2 + 5) * W + j] += jerk * jerk
                P[b, _Y2 * W + j] = q
                P[b, (_Y2 + 1) * W + j] = qd
            # the stores to `out` get loops of their own: in the loop above they would stop its vectorization
            if store == 1:
                for j in range(W):
                    out[b * W + j, k] = P[b, _Y2 * W + j]
            elif store == 2:
                for j in range(W):
                    out[3 * (b * W + j), k] = P[b, _Y2 * W + j]
                    out[3 * (b * W + j) + 1, k] = P[b, (_Y2 + 1) * W + j]
                    out[3 * (b * W + j) + 2, k] = P[b, _P2 * W + j]


@jit_kernel
def _kernel_4(x, inv_h0, P, store, out):  # pragma: no cover - compiled
    W = LANES
    n = x.shape[0]
    for b in range(P.shape[0]):
        for k in range(1, n):
            xk = x[k]
            for j in range(W):
                s0 = P[b, (_S4 + 0) * W + j]
                s1 = P[b, (_S4 + 1) * W + j]
                s2 = P[b, (_S4 + 2) * W + j]
                s3 = P[b, (_S4 + 3) * W + j]
                q = (P[b, (_C4 + 0) * W + j] * s0 + P[b, (_C4 + 1) * W + j] * s1
                     + P[b, (_C4 + 2) * W + j] * s2 + P[b, (_C4 + 3) * W + j] * s3
                     + P[b, (_D4 + 0) * W + j] * xk)
                qd = (P[b, (_C4 + 4) * W + j] * s0 + P[b, (_C4 + 5) * W + j] * s1
                      + P[b, (_C4 + 6) * W + j] * s2 + P[b, (_C4 + 7) * W + j] * s3
                      + P[b, (_D4 + 1) * W + j] * xk)
                qdd = (P[b, (_C4 + 8) * W + j] * s0 + P[b, (_C4 + 9) * W + j] * s1
                       + P[b, (_C4 + 10) * W + j] * s2 + P[b, (_C4 + 11) * W + j] * s3
                       + P[b, (_D4 + 2) * W + j] * xk)
                for r in range(4):
                    P[b, (_S4 + r) * W + j] = (
                        P[b, (_A4 + 4 * r) * W + j] * s0 + P[b, (_A4 + 4 * r + 1) * W + j] * s1
                        + P[b, (_A4 + 4 * r + 2) * W + j] * s2 + P[b, (_A4 + 4 * r + 3) * W + j] * s3
                        + P[b, (_B4 + r) * W + j] * xk)
                e = q - xk
                jerk = (qdd - P[b, _P4 * W + j]) * inv_h0
                P[b, _P4 * W + j] = qdd
                P[b, (_ACC4 + 0) * W + j] += e * e
                P[b, (_ACC4 + 1) * W + j] += qd * qd
                P[b, (_ACC4 + 2) * W + j] = max(P[b, (_ACC4 + 2) * W + j], abs(qd))
                P[b, (_ACC4 + 3) * W + j] += qdd * qdd
                P[b, (_ACC4 + 4) * W + j] = max(P[b, (_ACC4 + 4) * W + j], abs(qdd))
                P[b, (_ACC4 + 5) * W + j] += jerk * jerk
                P[b, _Y4 * W + j] = q
                P[b, (_Y4 + 1) * W + j] = qd
            # the stores to `out` get loops of their own: in the loop above they would stop its vectorization
            if store == 1:
                for j in range(W):
                    out[b * W + j, k] = P[b, _Y4 * W + j]
            elif store == 2:
                for j in range(W):
                    out[3 * (b * W + j), k] = P[b, _Y4 * W + j]
                    out[3 * (b * W + j) + 1, k] = P[b, (_Y4 + 1) * W + j]
                    out[3 * (b * W + j) + 2, k] = P[b, _P4 * W + j]


def _run(x: np.ndarray, h0: float, forms: Sequence[LinearForm],
         store: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Tick 0 in numpy, ticks 1..n-1 in a kernel; returns the accumulators (6, K) and the stored outputs."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 1 or x.shape[0] == 0:
        raise FilterParameterError(f"x must be a non-empty 1-D array, got shape {x.shape}")
    if not (np.isfinite(h0) and h0 > 0.0):
        raise FilterParameterError(f"h0 must be a positive number of seconds, got {h0!r}")
    if not forms:
        raise FilterParameterError("no linear form to run")
    order = max(f.order for f in forms)
    if order > MAX_BATCH_ORDER:
        raise FilterParameterError(f"a form of order {order} is more than the batched kernel's "
                                   f"{MAX_BATCH_ORDER} states; run it on its own")
    m = 2 if order <= 2 else 4
    a_off, b_off, c_off, d_off, s_off, p_off, acc_off, width = _ORDERS[m]
    n, K = x.shape[0], len(forms)
    nb = -(-K // LANES)
    lanes = nb * LANES
    st = stack_forms([f.padded(m) for f in forms])
    s = st.s0
    x0 = x[0]
    y = np.einsum("rmk,mk->rk", st.C, s) + st.D * x0
    stepped = np.einsum("imk,mk->ik", st.A, s) + st.B * x0
    y = np.where(st.reads_first[None, :], y, st.y0)
    s = np.where(st.reads_first[None, :], stepped, s)
    e = y[0] - x0
    fields = np.zeros((width, lanes))  # field-major; idle lanes stay zero
    fields[a_off:a_off + m * m, :K] = st.A.reshape(m * m, K)
    fields[b_off:b_off + m, :K] = st.B
    fields[c_off:c_off + 3 * m, :K] = st.C.reshape(3 * m, K)
    fields[d_off:d_off + 3, :K] = st.D
    fields[s_off:s_off + m, :K] = s
    fields[p_off, :K] = y[2]
    fields[acc_off:acc_off + 6, :K] = [e * e, y[1] * y[1], np.abs(y[1]), y[2] * y[2], np.abs(y[2]),
                                       np.zeros(K)]
    # (width, nb, LANES) -> (nb, width, LANES): one row per block
    P = np.ascontiguousarray(fields.reshape(width, nb, LANES).transpose(1, 0, 2).reshape(nb, width * LANES))
    out = None
    c = 1 if store == _STORE_Q else 3
    if store != _STORE_NONE:
        out = np.empty((lanes, c, n))  # setting, output, tick: a setting's outputs stream to its rows
        out[:K, :, 0] = y[:c].T
        out[K:, :, 0] = 0.0
    kernel = _kernel_2 if m == 2 else _kernel_4
    kernel(x, 1.0 / h0, P, store, out.reshape(lanes * c, n) if out is not None else np.empty((1, 1)))
    acc = P.reshape(nb, width, LANES)[:, acc_off:acc_off + 6, :].transpose(1, 0, 2).reshape(6, lanes)[:, :K]
    if out is not None:
        out = out[:K]
    return np.ascontiguousarray(acc), out


def run_batch(x: np.ndarray, forms: Sequence[LinearForm]) -> np.ndarray:
    """Run K linear forms over one input in one batched pass, keeping every output.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,), float64: the input at each tick.
    forms : sequence of LinearForm
        The K settings (any orders; padded to the largest).

    Returns
    -------
    numpy.ndarray
        Shape (K, 3, n): q, q̇, q̈ of each setting, as :func:`run_linear_form` gives them.

    Raises
    ------
    FilterParameterError
        If ``forms`` is empty or ``x`` is not a non-empty 1-D array.
    """
    _, out = _run(x, 1.0, forms, _STORE_ALL)
    assert out is not None
    return out


def run_batch_reference(x: np.ndarray, forms: Sequence[LinearForm]) -> np.ndarray:
    """The specification of :func:`run_batch`: :func:`run_linear_form` once per form.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,), float64: the input at each tick.
    forms : sequence of LinearForm
        The K settings.

    Returns
    -------
    numpy.ndarray
        Shape (K, 3, n).
    """
    return np.stack([np.stack(run_linear_form(f, x)) for f in forms])


def batch_stats(x: np.ndarray, h0: float, forms: Sequence[LinearForm], *, keep_q: bool = False,
                keep_qd: bool = False) -> BatchStats:
    """Run K linear forms over one input and return their open-loop figures, computed as the kernel goes.

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,), float64: the setpoint at each tick.
    h0 : float
        The tick period, s (for the jerk).
    forms : sequence of LinearForm
        The K settings.
    keep_q : bool
        Also return q at every tick (K·n floats: chunk the settings for long inputs).
    keep_qd : bool
        Also return q and q̇ at every tick (the kernel then stores q̈ too: 3·K·n floats).

    Returns
    -------
    BatchStats
        The figures of :func:`output_stats`, each shape (K,), and q if asked for.

    Raises
    ------
    FilterParameterError
        If ``forms`` is empty, ``x`` is not a non-empty 1-D array or ``h0`` is not positive.
    """
    store = _STORE_ALL if keep_qd else _STORE_Q if keep_q else _STORE_NONE
    acc, out = _run(x, float(h0), forms, store)
    st = _finish(acc, np.asarray(x).shape[0], None if out is None else out[:, 0, :])
    return st._replace(qd=out[:, 1, :]) if keep_qd and out is not None else st


def _finish(acc: np.ndarray, n: int, q: np.ndarray | None) -> BatchStats:
    jerk = np.sqrt(acc[5] / (n - 1)) if n > 1 else np.full(acc.shape[1], np.nan)
    return BatchStats(rms_error=np.sqrt(acc[0] / n), rms_qd=np.sqrt(acc[1] / n), peak_qd=acc[2].copy(),
                      rms_qdd=np.sqrt(acc[3] / n), peak_qdd=acc[4].copy(), rms_jerk=jerk, q=q)


def output_stats(x: np.ndarray, h0: float, out: FilterOutput) -> dict[str, float]:
    """The figures :func:`batch_stats` computes, for one generator's stored output (plain numpy).

    Parameters
    ----------
    x : numpy.ndarray
        Shape (n,): the setpoint at each tick.
    h0 : float
        The tick period, s.
    out : FilterOutput
        q, q̇, q̈ at each tick, shape (n,) each.

    Returns
    -------
    dict
        ``rms_error`` (RMS of q - x, unit), ``rms_qd``, ``peak_qd`` (unit/s),
        ``rms_qdd``, ``peak_qdd`` (unit/s²), ``rms_jerk`` (RMS of the
        difference of q̈ divided by h0, unit/s³; NaN for a single tick).
    """
    x = np.asarray(x, dtype=np.float64)
    q, qd, qdd = (np.asarray(a, dtype=np.float64) for a in out)
    jerk = np.diff(qdd) / h0

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")

    return {"rms_error": rms(q - x), "rms_qd": rms(qd), "peak_qd": float(np.max(np.abs(qd))),
            "rms_qdd": rms(qdd), "peak_qdd": float(np.max(np.abs(qdd))), "rms_jerk": rms(jerk)}


def _spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def noise_gains(form: LinearForm, *, max_doublings: int = 64) -> np.ndarray:
    """How much white noise on the input each output passes: the H2 norm of the impulse response.

    For an input of independent samples of standard deviation σ (one per tick)
    the outputs settle to standard deviations ``σ·g``, with
    ``g_r = sqrt(Σ_k h_r[k]²)`` over the impulse response ``h[0] = D``,
    ``h[k] = C A^(k-1) B``. That is ``g_r² = D_r² + C_r P C_rᵀ`` with ``P`` the
    solution of the discrete Lyapunov equation ``P = A P Aᵀ + B Bᵀ``, found by
    doubling (Smith's method: exact after log2(m) steps for a finite impulse
    response).

    Parameters
    ----------
    form : LinearForm
        The generator.
    max_doublings : int
        The most doubling steps (2^64 terms of the impulse response).

    Returns
    -------
    numpy.ndarray
        Shape (3,): the gains of q (unit per unit), q̇ (1/s: unit/s per unit of
        input noise) and q̈ (1/s²); ``inf`` if the form is not stable.
    """
    A, B, C, D = form.A, form.B, form.C, form.D
    if A.size and _spectral_radius(A) >= 1.0 - 1e-12:
        return np.full(3, np.inf)
    P = np.outer(B, B)
    Ak = A.copy()
    for _ in range(max_doublings):
        if not Ak.size:
            break
        P = P + Ak @ P @ Ak.T
        Ak = Ak @ Ak
        if np.max(np.abs(Ak)) < 1e-18:
            break
    return np.sqrt(D * D + np.einsum("ri,ij,rj->r", C, P, C))


def ramp_lag(form: LinearForm) -> float:
    """The steady lag of q behind a ramp input, in ticks: the first moment of q's impulse response.

    Parameters
    ----------
    form : LinearForm
        The generator (its q must have unit gain at rest).

    Returns
    -------
    float
        ``Σ_k k h_q[k] = C_q (I - A)^-2 B``, ticks; ``inf`` if the form is not stable.
    """
    A = form.A
    if A.size == 0:
        return 0.0
    if _spectral_radius(A) >= 1.0 - 1e-12:
        return float("inf")
    inv = np.linalg.inv(np.eye(A.shape[0]) - A)
    return float(form.C[0] @ inv @ inv @ form.B)
