"""Each exportable generator as a small straight-line program: constants, states, one step.

A :class:`Program` is what the C and MicroPython writers (:mod:`.render`) print and what
:func:`evaluate` runs in Python, in double or in single precision, operation by operation as the
printed code runs it. Its step is the generator's compiled kernel (``_mcs_kernel``, ``_fd_kernel``,
``_cf2_kernel``, ``bd``) rewritten with its coefficients computed once for the rate, each division by
a constant turned into a multiplication by its reciprocal; a test holds the compiled C and the
MicroPython module equal to the kernel.

Expressions are written in the syntax C and Python share (names, decimal literals, ``+ - * /`` and
parentheses); the writers only rename the state variables (``s->q``, ``self.q``) and the constants.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..exceptions import SpecError
from ..filters import FilterOutput, get_filter
from ..filters._cf2 import _check as _cf2_check
from ..filters._cf2 import _hold as _cf2_hold
from ..filters._cf2 import cf2_transition
from ..filters._fd import _check as _fd_check
from ..filters._mcs import mcs_coefficients, resolve_ratio
from ..filters._sg import _check as _sg_check
from ..filters._sg import _window as _sg_window
from ..filters._sg import sg_coefficients
from ..spec import FilterSpec

__all__ = ["EXPORTABLE", "NOT_EXPORTABLE", "Const", "Program", "evaluate", "op_counts", "program_for"]


@dataclass(frozen=True)
class Const:
    """A coefficient computed once for the rate."""

    name: str
    """Its name in the code (upper case, without the prefix)."""
    value: float
    """Its value, in double precision."""
    doc: str
    """What it is, with the formula and the paper's equation where there is one."""


@dataclass(frozen=True)
class Program:
    """A generator at one rate as straight-line code."""

    filter: str
    """The generator's registry name."""
    spec: str
    """The spec as the user wrote it (or as ``--from`` read it)."""
    rate_hz: float
    """The control rate, Hz."""
    params: dict[str, float]
    """The effective parameters (:meth:`~mcs_replay.filters.FilterDef.describe`)."""
    summary: str
    """One line: what the generator is."""
    reference: str
    """Where the method comes from."""
    equations: tuple[str, ...]
    """Lines saying which equations of the source the code follows."""
    consts: tuple[Const, ...]
    """The coefficients."""
    states: tuple[tuple[str, str], ...]
    """``(name, initial value)``: the state, its initial value an expression of ``q0``."""
    step: tuple[tuple[str, str], ...]
    """``(target, expression)`` in order: a target that is a state updates it, any other is a
    temporary; the expression reads ``x``, constants, states and earlier temporaries."""
    outputs: tuple[str, str, str]
    """The names holding q, q̇, q̈ after the step."""
    notes: tuple[str, ...] = field(default=())
    """Anything else the header should say (gains of a run that are not exported, ...)."""

    @property
    def h0(self) -> float:
        """The tick period, s."""
        return 1.0 / self.rate_hz

    @property
    def state_names(self) -> tuple[str, ...]:
        """The states' names in order."""
        return tuple(n for n, _ in self.states)


NOT_EXPORTABLE: dict[str, str] = {
    "levant": "a sliding-mode differentiator (square roots and signs of its own error): not a fixed "
    "linear recursion",
    "ruckig": "a jerk-limited trajectory solved by the Ruckig library at every tick: not a fixed "
    "linear recursion",
}
"""Why a registered generator cannot be exported (one line each)."""


def _mcs(spec: FilterSpec, h0: float) -> dict[str, Any]:
    r = resolve_ratio(h0, spec.params.get("ratio"), spec.params.get("h"))
    a1, a2, b1, b2, c1, c2 = mcs_coefficients(r, h0)
    h = h0 / r
    consts = (
        Const("A1", a1, "λ1 = 3 r² - 2 r³, r = h0/h (Lemma 1, eqs. 14 and 16)"),
        Const("A2", a2, "λ2 = h0 (1 - r)(1 - 2 r), s (eq. 16)"),
        Const("B1", b1, "6 r (1 - r) / h, 1/s (eq. 18)"),
        Const("B2", b2, "1 - 6 r (1 - r) (eq. 18)"),
        Const("C1", c1, "(6 - 12 r) / h², 1/s² (eq. 21)"),
        Const("C2", c2, "-(6 - 12 r) / h, 1/s (eq. 21)"),
    )
    return dict(
        equations=(
            "Toksöz, Efe, Gazi, IEEE RA-L 8(1), 2023 (online Nov. 2022), doi:10.1109/LRA.2022.3224658:",
            "Algorithm 1 (lines 1-8) with the spline coefficients of eqs. (10)-(13) substituted into",
            f"eq. (15)/(16) for q, eq. (17)/(18) for q', eq. (20)/(21) for q''; h = h0/r = {h!r} s.",
            "With e = x[k] - q[k-1] and v = q'[k-1]:  q[k] = q[k-1] + A1 e + A2 v,",
            "q'[k] = B1 e + B2 v,  q''[k] = C1 e + C2 v  (tick 0: q = q0, q' = q'' = 0, Alg. 1's init).",
        ),
        consts=consts,
        states=(("q", "q0"), ("v", "0.0")),
        step=(
            ("e", "x - q"),
            ("qn", "q + A1 * e + A2 * v"),
            ("vn", "B1 * e + B2 * v"),
            ("acc", "C1 * e + C2 * v"),
            ("q", "qn"),
            ("v", "vn"),
        ),
        outputs=("q", "v", "acc"),
    )


def _bd(spec: FilterSpec, h0: float) -> dict[str, Any]:
    return dict(
        equations=(
            "q[k] = x[k], q'[k] = (x[k] - x[k-1]) / h0, q''[k] = (x[k] - 2 x[k-1] + x[k-2]) / h0²",
            "(at rest at q0 before tick 0).",
        ),
        consts=(
            Const("INV_H0", 1.0 / h0, "1 / h0, 1/s"),
            Const("INV_H0SQ", 1.0 / (h0 * h0), "1 / h0², 1/s²"),
        ),
        states=(("x1", "q0"), ("x2", "q0")),
        step=(
            ("d", "(x - x1) * INV_H0"),
            ("dd", "(x - 2.0 * x1 + x2) * INV_H0SQ"),
            ("qo", "x"),
            ("x2", "x1"),
            ("x1", "x"),
        ),
        outputs=("qo", "d", "dd"),
    )


def _fd(spec: FilterSpec, h0: float) -> dict[str, Any]:
    tau, tau2 = _fd_check(spec.params.get("tau", 0.02), spec.params.get("tau2", 0.99))
    return dict(
        equations=(
            "Toksöz et al., IEEE RA-L 2022, eq. (23)'s reference path: q = x, Q'(s) = s/(1 + τ1 s) X(s),",
            "Q''(s) = s²/(1 + τ2 s) X(s), by backward Euler s -> (1 - 1/z)/h0:",
            "q'[k] = (τ1 q'[k-1] + x[k] - x[k-1]) / (τ1 + h0),",
            "q''[k] = (τ2 q''[k-1] + (x[k] - 2 x[k-1] + x[k-2]) / h0) / (τ2 + h0).",
        ),
        consts=(
            Const("TAU1", tau, "τ1, s"),
            Const("TAU2", tau2, "τ2, s"),
            Const("G1", 1.0 / (tau + h0), "1 / (τ1 + h0), 1/s"),
            Const("G2", 1.0 / (tau2 + h0), "1 / (τ2 + h0), 1/s"),
            Const("INV_H0", 1.0 / h0, "1 / h0, 1/s"),
        ),
        states=(("x1", "q0"), ("x2", "q0"), ("d", "0.0"), ("dd", "0.0")),
        step=(
            ("d", "(TAU1 * d + (x - x1)) * G1"),
            ("dd", "(TAU2 * dd + (x - 2.0 * x1 + x2) * INV_H0) * G2"),
            ("qo", "x"),
            ("x2", "x1"),
            ("x1", "x"),
        ),
        outputs=("qo", "d", "dd"),
    )


def _cf2(spec: FilterSpec, h0: float) -> dict[str, Any]:
    wn, zeta = _cf2_check(spec.params.get("wn", 20.0), spec.params.get("zeta", 0.9))
    foh = _cf2_hold(spec.params.get("hold", 0)) == 1
    p = cf2_transition(wn, zeta, h0)
    consts = [
        Const("P11", p[0, 0], "Φ = exp(A h0), A = [[0, 1], [-ωn², -2ζωn]] (closed form)"),
        Const("P12", p[0, 1], "Φ12, s"),
        Const("P21", p[1, 0], "Φ21, 1/s"),
        Const("P22", p[1, 1], "Φ22"),
        Const("C1", -2.0 * zeta * wn, "-2 ζ ωn, 1/s"),
        Const("C2", wn * wn, "ωn², 1/s²"),
    ]
    eq = (
        "Farrell, Polycarpou, Sharma, Dong, IEEE TAC 54(6), 2009: q'' = -2ζωn q' - ωn² (q - x),",
        "discretized exactly: the deviation (q - forced response, q' - its slope) advances by Φ over",
        "the period ending at tick k; q'' is the continuous equation at the tick.",
    )
    if not foh:
        return dict(
            equations=(*eq, "Zero-order hold: the input over the period is x[k]."),
            consts=tuple(consts),
            states=(("pos", "q0"), ("vel", "0.0")),
            step=(
                ("e0", "pos - x"),
                ("e1", "vel"),
                ("f0", "P11 * e0 + P12 * e1"),
                ("f1", "P21 * e0 + P22 * e1"),
                ("pos", "x + f0"),
                ("vel", "f1"),
                ("acc", "C1 * vel - C2 * (pos - x)"),
            ),
            outputs=("pos", "vel", "acc"),
        )
    consts += [
        Const("LAG", 2.0 * zeta / wn, "2 ζ / ωn, s: the ramp lag"),
        Const("INV_H0", 1.0 / h0, "1 / h0, 1/s"),
    ]
    return dict(
        equations=(*eq, "First-order hold: the input over the period is the line from x[k-1] to x[k]."),
        consts=tuple(consts),
        states=(("pos", "q0"), ("vel", "0.0"), ("xp", "q0")),
        step=(
            ("r", "(x - xp) * INV_H0"),
            ("e0", "pos - xp + LAG * r"),
            ("e1", "vel - r"),
            ("f0", "P11 * e0 + P12 * e1"),
            ("f1", "P21 * e0 + P22 * e1"),
            ("pos", "x - LAG * r + f0"),
            ("vel", "r + f1"),
            ("acc", "C1 * vel - C2 * (pos - x)"),
            ("xp", "x"),
        ),
        outputs=("pos", "vel", "acc"),
    )


def _sg(spec: FilterSpec, h0: float) -> dict[str, Any]:
    window, order = _sg_check(_sg_window(h0, spec.params.get("window"), spec.params.get("span")),
                              spec.params.get("order", 2))
    if window < 2:
        raise SpecError("sg with window = 1 is the setpoint itself (q = x, q' = q'' = 0): nothing to export")
    W = sg_coefficients(window, order, h0)
    past = [f"x{j}" for j in range(1, window)]
    consts = []
    step = []
    for d, (out, unit) in enumerate((("qo", ""), ("d", ", 1/s"), ("dd", ", 1/s²"))):
        if d > order:
            step.append((out, "0.0"))
            continue
        terms = []
        for j in range(window):
            doc = f"weight of x[k-{j}] in derivative {d}{unit}"
            consts.append(Const(f"W{d}_{j}", float(W[d, j]), doc))
            terms.append(f"W{d}_{j} * {'x' if j == 0 else past[j - 1]}")
        step.append((out, " + ".join(terms)))
    step += [(past[j], past[j - 1]) for j in range(window - 2, 0, -1)] + [(past[0], "x")]
    return dict(
        equations=(
            "Savitzky-Golay, one-sided (end-point) least-squares fit of a degree-"
            f"{order} polynomial to the last {window} samples,",
            "evaluated at the newest: q[k] = sum_j W0_j x[k-j], q'[k] = sum_j W1_j x[k-j], "
            "q''[k] = sum_j W2_j x[k-j]",
            "(Gorry, Anal. Chem. 62(6), 1990; samples before tick 0 are q0); a finite impulse response.",
        ),
        consts=tuple(consts),
        states=tuple((n, "q0") for n in past),
        step=tuple(step),
        outputs=("qo", "d", "dd"),
    )


EXPORTABLE: dict[str, Callable[[FilterSpec, float], dict[str, Any]]] = {
    "mcs": _mcs,
    "bd": _bd,
    "fd": _fd,
    "cf2": _cf2,
    "sg": _sg,
}
"""The generators export writes, by name: the fixed recursions (and the FIR ``sg``)."""


def program_for(spec: FilterSpec, rate_hz: float, notes: tuple[str, ...] = ()) -> Program:
    """The program of one generator setting at one rate.

    Parameters
    ----------
    spec : FilterSpec
        The setting.
    rate_hz : float
        The control rate, Hz (finite, > 0).
    notes : tuple of str
        Lines for the header.

    Raises
    ------
    SpecError
        If the generator cannot be exported (the reason, one line) or the rate is not positive.
    FilterParameterError
        If a parameter is out of range (the generator's own message).
    """
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise SpecError(f"--rate must be a positive number of Hz, got {rate_hz!r}")
    fdef = get_filter(spec.name)
    make = EXPORTABLE.get(spec.name)
    if make is None:
        why = NOT_EXPORTABLE.get(spec.name, "not a fixed linear recursion")
        raise SpecError(
            f"cannot export {spec.name!r}: it is {why}", where=f"filter {spec.text or spec.name!r}"
        )
    h0 = 1.0 / rate_hz
    eff = fdef.describe(h0, spec.params)
    return Program(
        filter=spec.name,
        spec=spec.text or spec.name,
        rate_hz=float(rate_hz),
        params={k: float(v) for k, v in eff.items()},
        summary=fdef.summary,
        reference=fdef.reference,
        notes=notes,
        **make(spec, h0),
    )


def _names(expr: str) -> set[str]:
    return {n.id for n in ast.walk(ast.parse(expr, mode="eval")) if isinstance(n, ast.Name)}


def op_counts(prog: Program) -> dict[str, int]:
    """Multiplications, additions (subtractions included) and divisions of one step.

    Parameters
    ----------
    prog : Program
        The program.

    Returns
    -------
    dict
        ``mul``, ``add``, ``div``: counted on the step's expressions as written.
    """
    out = {"mul": 0, "add": 0, "div": 0}
    for _, expr in prog.step:
        for node in ast.walk(ast.parse(expr, mode="eval")):
            if isinstance(node, ast.BinOp):
                if isinstance(node.op, ast.Mult):
                    out["mul"] += 1
                elif isinstance(node.op, (ast.Add, ast.Sub)):
                    out["add"] += 1
                elif isinstance(node.op, ast.Div):
                    out["div"] += 1
    return out


def check_program(prog: Program) -> None:
    """Check that every name a step reads is defined before it (a writer's guard).

    Parameters
    ----------
    prog : Program
        The program.

    Raises
    ------
    AssertionError
        If a name is read before it is defined.
    """
    known = {"x"} | {c.name for c in prog.consts} | set(prog.state_names)
    for target, expr in prog.step:
        missing = _names(expr) - known
        assert not missing, f"{prog.filter}: {target} reads {sorted(missing)} before they are defined"
        known.add(target)
    for name in prog.outputs:
        assert name in known, name


def evaluate(prog: Program, x: np.ndarray, q0: float | None = None, single: bool = False) -> FilterOutput:
    """Run the program as the written code runs it: tick 0 is ``init(q0)``, each later tick a step.

    Parameters
    ----------
    prog : Program
        The program.
    x : numpy.ndarray
        Shape (n,), float64: the input at each tick.
    q0 : float, optional
        The initial state; default ``x[0]``.
    single : bool
        Every constant, input and operation in IEEE single precision (the ``--float single`` C code,
        each operation rounded to float as C99 does with ``FLT_EVAL_METHOD`` 0).

    Returns
    -------
    FilterOutput
        Shape (n,) each, float64 (the single-precision values widened).
    """
    num: Callable[[float], Any] = np.float32 if single else float
    x = np.asarray(x, dtype=np.float64)
    q0v = num(float(x[0]) if q0 is None else float(q0))
    env: dict[str, Any] = {c.name: num(c.value) for c in prog.consts}
    for name, init in prog.states:
        env[name] = q0v if init == "q0" else num(float(init))
    codes = [(t, compile(e, f"<{prog.filter}:{t}>", "eval")) for t, e in prog.step]
    n = x.shape[0]
    y = np.zeros((3, n))
    y[0, 0] = float(q0v)
    with np.errstate(all="ignore"):
        for k in range(1, n):
            env["x"] = num(float(x[k]))
            for target, code in codes:
                env[target] = eval(code, {"__builtins__": {}}, env)
            for i, name in enumerate(prog.outputs):
                y[i, k] = float(env[name])
    return FilterOutput(y[0], y[1], y[2])


def kernel_output(
    prog: Program, spec_params: Mapping[str, Any], x: np.ndarray, q0: float | None = None
) -> FilterOutput:
    """The Python kernel's output for the same setting (what the code must reproduce).

    Parameters
    ----------
    prog : Program
        The program (its generator and rate).
    spec_params : Mapping
        The spec's parameters as given.
    x : numpy.ndarray
        Shape (n,), float64: the input at each tick.
    q0 : float, optional
        The initial state; default ``x[0]``.

    Returns
    -------
    FilterOutput
        The registered generator's output.
    """
    return get_filter(prog.filter)(np.asarray(x, dtype=np.float64), prog.h0, q0=q0, **dict(spec_params))
