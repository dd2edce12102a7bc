"""From the bench to the vehicle: a generator setting written as firmware code, with its test vectors.

``mcs-replay export`` writes one setting of a fixed recursion (mcs, bd, fd, cf2) at one control rate
as a C99 header (``static inline`` init and step, no allocation, no libm, ``double`` or ``float``) or
as a MicroPython module (a class with ``step(x) -> (q, qd, qdd)``), its coefficients computed here
once for the rate. :mod:`.programs` holds each generator as straight-line code (the compiled kernel's
own operations); :mod:`.render` prints it; :mod:`.vectors` writes a log's test vectors, measures the
single-precision error on the sample logs and times the compiled step; :mod:`.sources` reads the
setting from a sweep table, a tune result or a session. An edge of the package, like a writer: the
numeric core never imports it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ..exceptions import SpecError
from ..spec import FilterSpec
from .programs import EXPORTABLE, NOT_EXPORTABLE, Program, evaluate, op_counts, program_for
from .render import Precision, check_prefix, class_name, render_c, render_micropython

__all__ = [
    "EXPORTABLE",
    "LANGS",
    "NOT_EXPORTABLE",
    "Exported",
    "Precision",
    "Program",
    "class_name",
    "evaluate",
    "export_code",
    "op_counts",
    "program_for",
]

LANGS = ("c", "micropython")
"""The languages ``export`` writes."""


@dataclass(frozen=True, eq=False)
class Exported:
    """A generated file."""

    text: str
    """The file's text."""
    program: Program
    """The generator at its rate."""
    prefix: str
    """The name of the type and functions (C) or the module stem (MicroPython)."""
    bound: Mapping[str, float] | None
    """With ``--float single``: the stated bound per output (``q``, ``qd``, ``qdd``)."""


def export_code(
    spec: FilterSpec,
    rate_hz: float,
    lang: str,
    *,
    prefix: str | None = None,
    single: bool = False,
    native: bool = False,
    command: str = "",
    notes: tuple[str, ...] = (),
    bench: bool = True,
) -> Exported:
    """Write one generator setting at one rate as C or MicroPython.

    Parameters
    ----------
    spec : FilterSpec
        The setting.
    rate_hz : float
        The control rate, Hz.
    lang : {"c", "micropython"}
        The language.
    prefix : str, optional
        The C prefix or the module's stem; default the generator's name.
    single : bool
        C only: ``float`` throughout; the header states the worst error measured on the sample logs.
    native : bool
        MicroPython only: ``@micropython.native`` on ``step``.
    command : str
        The command line, for the header.
    notes : tuple of str
        Extra header lines (where the setting came from).
    bench : bool
        C only: compile and time the step where a C compiler is found.

    Raises
    ------
    SpecError
        If the generator cannot be exported, the language is unknown, or an option does not apply to it.
    """
    if lang not in LANGS:
        raise SpecError(f"--lang must be c or micropython, got {lang!r}")
    if single and lang != "c":
        raise SpecError("--float single is for C (a MicroPython port's float width is fixed by its build)")
    if native and lang != "micropython":
        raise SpecError("--native is for MicroPython")
    prog = program_for(spec, rate_hz, notes)
    prefix = check_prefix(prefix or spec.name)
    command = command or f"mcs-replay export {spec.text or spec.name} --rate {rate_hz:g} --lang {lang}"
    if lang == "micropython":
        return Exported(render_micropython(prog, prefix, command, native=native), prog, prefix, None)
    bound = None
    precision = Precision()
    if single:
        from .vectors import SAMPLE_SETPOINTS, sample_vectors, single_bound

        bound = single_bound(prog, sample_vectors(prog, spec.params))
        precision = Precision(True, bound, tuple(f"{f} {s}" for f, s in SAMPLE_SETPOINTS))
    text = render_c(prog, prefix, command, precision, None if bench else "not measured (--no-bench)")
    if bench:
        from .vectors import time_c_step

        measured = time_c_step(text, prefix, single)
        if measured is not None:
            text = render_c(prog, prefix, command, precision, measured)
    return Exported(text, prog, prefix, bound)

