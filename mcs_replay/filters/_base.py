"""What every reference generator shares: its output, its parameters, its entry in the registry."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..exceptions import FilterParameterError

__all__ = ["FilterDef", "FilterOutput", "LinearForm", "Param", "as_input", "check_limit", "check_whole",
           "parse_float", "parse_int", "run_linear_form"]


class FilterOutput(NamedTuple):
    """What a reference generator gives per tick.

    Attributes
    ----------
    q : numpy.ndarray
        Shape (n,), float64: the reference position, in the setpoint's unit.
    qd : numpy.ndarray
        Shape (n,), float64: its first derivative, unit/s.
    qdd : numpy.ndarray
        Shape (n,), float64: its second derivative, unit/s².
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(frozen=True, eq=False)
class LinearForm:
    """A linear generator as a state-space recursion, for use inside a closed loop or a batch.

    For every tick ``k`` that reads the input::

        y[k] = C @ s + D * x[k]        # y = (q, q̇, q̈)
        s    = A @ s + B * x[k]

    starting from ``s = s0``. When ``reads_first`` is False (MCS: Algorithm 1
    outputs its initial state at tick 0 and reads its first setpoint at tick 1),
    tick 0 outputs ``y0`` and does not read ``x[0]``.
    """

    A: np.ndarray
    """Shape (m, m), the state transition."""
    B: np.ndarray
    """Shape (m,), the input column."""
    C: np.ndarray
    """Shape (3, m), the outputs' dependence on the state before the tick."""
    D: np.ndarray
    """Shape (3,), the outputs' direct dependence on the input."""
    s0: np.ndarray
    """Shape (m,), the state before the first tick that reads the input."""
    reads_first: bool = True
    """Whether tick 0 reads ``x[0]``."""
    y0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Shape (3,), tick 0's output when ``reads_first`` is False."""

    @property
    def order(self) -> int:
        """The number of states m."""
        return int(self.A.shape[0])

    def padded(self, m: int) -> LinearForm:
        """The same recursion with ``m`` states (extra states stay zero and feed nothing).

        Parameters
        ----------
        m : int
            The number of states, at least :attr:`order`.
        """
        k = self.order
        if m < k:
            raise ValueError(f"cannot pad an order-{k} form to {m} states")
        A = np.zeros((m, m))
        A[:k, :k] = self.A
        B, C, s0 = np.zeros(m), np.zeros((3, m)), np.zeros(m)
        B[:k], C[:, :k], s0[:k] = self.B, self.C, self.s0
        return LinearForm(A, B, C, self.D.copy(), s0, self.reads_first, self.y0.copy())


def run_linear_form(form: LinearForm, x: np.ndarray) -> FilterOutput:
    """Run a :class:`LinearForm` over ``x`` sample by sample (plain numpy; the specification).

    Parameters
    ----------
    form : LinearForm
        The recursion.
    x : numpy.ndarray
        Shape (n,), float64: the input at each tick.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.empty((3, x.shape[0]))
    s = form.s0.copy()
    for k in range(x.shape[0]):
        if k == 0 and not form.reads_first:
            y[:, 0] = form.y0
            continue
        y[:, k] = form.C @ s + form.D * x[k]
        s = form.A @ s + form.B * x[k]
    return FilterOutput(y[0], y[1], y[2])


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise FilterParameterError(f"{text!r} is not {what}") from None


def parse_int(text: str) -> int:
    """Parse a whole number (``10``, ``10.0``, ``1e1``; no expressions).

    Parameters
    ----------
    text : str
        The value as written in a filter spec.
    """
    v = _number(text, "a whole number")
    if not (math.isfinite(v) and v == int(v)):
        raise FilterParameterError(f"{text!r} is not a whole number")
    return int(v)


def parse_float(text: str) -> float:
    """Parse a decimal number (no expressions, no names).

    Parameters
    ----------
    text : str
        The value as written in a filter spec.

    Raises
    ------
    FilterParameterError
        If it is not a number, or not a finite one (``1e999``, ``inf``, ``nan``).
    """
    v = _number(text, "a number")
    if not math.isfinite(v):
        raise FilterParameterError(f"{text!r} is not a finite number")
    return v


def check_limit(name: str, value: Any, what: str, zero_ok: bool = False) -> float:
    """Return a generator's parameter as a float, if it is finite and > 0 (>= 0 with ``zero_ok``).

    Parameters
    ----------
    name : str
        The parameter's keyword, named in the message.
    value : Any
        The value as given (anything ``float`` takes).
    what : str
        What it must be, with its bound and unit: the message says ``{name} must be {what}, got {value}``.
    zero_ok : bool
        Whether 0 is allowed.

    Raises
    ------
    FilterParameterError
        If the value is not finite or out of bounds.
    """
    v = float(value)
    if not (math.isfinite(v) and (v >= 0.0 if zero_ok else v > 0.0)):
        raise FilterParameterError(f"{name} must be {what}, got {v!r}")
    return v


def check_whole(name: str, value: Any, minimum: int | None = None) -> int:
    """Return a generator's parameter as an int, if it is a whole number (>= ``minimum``).

    Parameters
    ----------
    name : str
        The parameter's keyword, named in the message.
    value : Any
        The value as given (``25``, ``25.0``).
    minimum : int, optional
        The least value allowed.

    Raises
    ------
    FilterParameterError
        ``{name} must be a whole number[ >= minimum], got {value}``.
    """
    what = "a whole number" if minimum is None else f"a whole number >= {minimum}"
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise FilterParameterError(f"{name} must be {what}, got {value!r}") from None
    if not (math.isfinite(f) and f == int(f) and (minimum is None or f >= minimum)):
        raise FilterParameterError(f"{name} must be {what}, got {value!r}")
    return int(f)


@dataclass(frozen=True)
class Param:
    """One parameter of a reference generator."""

    name: str
    """The keyword in the Python call and in spec strings."""
    doc: str
    """One line, with the unit."""
    default: float | None = None
    """The value used when the parameter is not given (None: no default)."""
    parse: Callable[[str], Any] = parse_float
    """Turns the text of a spec string into the value passed to the function."""
    per_tick: bool = False
    """The value counts ticks or is relative to the tick period h0 (MCS's ratio h0/h, a window of
    samples): the same value is a different filter at another tick rate."""
    instead_of: str | None = None
    """The parameter this one replaces when given (MCS's ``h``, s, instead of ``ratio``)."""


@dataclass(frozen=True)
class FilterDef:
    """A registered reference generator."""

    name: str
    """Its name in spec strings (``mcs``, ``bd``, ``fd``)."""
    func: Callable[..., FilterOutput]
    """The generator, ``func(x, h0, **params, q0=None) -> FilterOutput`` (the call of
    :mod:`mcs_replay.filters`)."""
    params: tuple[Param, ...]
    """The keyword parameters ``func`` takes besides ``x``, ``h0`` and ``q0``."""
    resolve: Callable[..., dict[str, float]]
    """``resolve(h0, **params) -> dict``: validates the parameters and returns every effective value (the
    metadata written beside the outputs)."""
    summary: str
    """One line for ``--help`` and the README."""
    reference: str
    """Where the method comes from."""
    linear: Callable[..., LinearForm] | None = None
    """``linear(h0, q0, **params) -> LinearForm`` for generators that are linear recursions (used inside
    closed loops and batches); None for the others."""
    param_names: frozenset[str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "param_names", frozenset(p.name for p in self.params))

    def per_tick(self, params: Mapping[str, Any]) -> list[str]:
        """The parameters of a setting that are counted in ticks (:attr:`Param.per_tick`), given or in
        effect by default (not replaced by an :attr:`Param.instead_of` given).

        A setting with none is the same filter at every tick rate (up to its discretization); one with
        some is a different filter on logs of different rates.

        Parameters
        ----------
        params : mapping
            The setting's parameters as given (a spec's ``params``).

        Returns
        -------
        list of str
            Their names, in declaration order; ``name (default)`` for one in effect by default.
        """
        replaced = {p.instead_of for p in self.params if p.instead_of and p.name in params}
        out = []
        for p in self.params:
            if not p.per_tick:
                continue
            if p.name in params:
                out.append(p.name)
            elif p.default is not None and p.name not in replaced:
                out.append(f"{p.name} (default)")
        return out

    def param(self, name: str) -> Param:
        """Return the parameter called ``name``.

        Parameters
        ----------
        name : str
            The parameter's keyword.

        Raises
        ------
        FilterParameterError
            If the filter has no such parameter; the message lists those it has.
        """
        for p in self.params:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.params) or "none"
        raise FilterParameterError(
            f"filter {self.name!r} has no parameter {name!r} (it takes: {known})"
        )

    def __call__(self, x: np.ndarray, h0: float, q0: float | None = None,
                 **params: Any) -> FilterOutput:
        """Run the filter; see ``func``.

        Parameters
        ----------
        x, h0, q0
            See :mod:`mcs_replay.filters`.
        **params
            The filter's parameters.
        """
        return self.func(x, h0, q0=q0, **params)

    def linear_form(self, h0: float, q0: float, params: Mapping[str, Any]) -> LinearForm:
        """The generator's state-space recursion for tick period ``h0``, starting at rest at ``q0``.

        Parameters
        ----------
        h0 : float
            The tick period, s.
        q0 : float
            The initial state.
        params : Mapping
            The parameters as given.

        Raises
        ------
        FilterParameterError
            If the generator is not a linear recursion.
        """
        if self.linear is None:
            raise FilterParameterError(f"filter {self.name!r} is not a linear recursion")
        return self.linear(h0, q0, **params)

    def describe(self, h0: float, params: Mapping[str, Any]) -> dict[str, float]:
        """Validate ``params`` for tick period ``h0`` and return every effective value.

        Parameters
        ----------
        h0 : float
            The tick period, s.
        params : Mapping
            The parameters as given.
        """
        return self.resolve(h0, **params)


def as_input(x: np.ndarray, h0: float, q0: float | None) -> tuple[np.ndarray, float, float]:
    """Check the arguments every generator shares and return them as float64.

    Parameters
    ----------
    x, h0, q0
        See :mod:`mcs_replay.filters`: the arguments as the generator got them.

    Returns
    -------
    tuple
        ``(x, h0, q0)``: ``x`` a contiguous float64 array, ``q0`` resolved (None -> ``x[0]``).

    Raises
    ------
    FilterParameterError
        If ``x`` is not one-dimensional or is empty, ``h0`` is not finite and > 0, or ``q0`` is not finite.
    """
    xa = np.ascontiguousarray(x, dtype=np.float64)
    if xa.ndim != 1:
        raise FilterParameterError(f"x must be one-dimensional, got shape {xa.shape}")
    if xa.shape[0] == 0:
        raise FilterParameterError("x is empty")
    h0f = float(h0)
    if not (np.isfinite(h0f) and h0f > 0.0):
        raise FilterParameterError(f"h0 must be a positive number of seconds, got {h0!r}")
    q0f = float(xa[0]) if q0 is None else float(q0)
    if not np.isfinite(q0f):
        raise FilterParameterError(f"q0 must be finite, got {q0!r}")
    return xa, h0f, q0f
