"""Test vectors from a log, the single-precision bound measured on the sample logs, the C step timed.

A vectors file is one CSV row per tick of the causal grid at the export rate: ``tick, t_s, x, q, qd,
qdd``, the outputs the Python kernel gives with ``q0 = x[0]``, every number written with 17 significant
digits (it reads back to the same double). The firmware's own check: ``init(x[0])``, then ``step(x_k)``
for every later row, compared with ``q, qd, qdd`` to 1e-12 of each column's peak.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._resources import data_dir
from ..exceptions import InputError
from ..filters import FilterOutput
from ..io import DEFAULT_READ, ReadOptions
from ..signals import SignalSpec
from ..ticks import Window
from .programs import Program, evaluate, kernel_output

__all__ = [
    "SAMPLE_SETPOINTS",
    "Vectors",
    "log_vectors",
    "peak_relative_error",
    "read_vectors",
    "sample_vectors",
    "single_bound",
    "time_c_step",
    "write_vectors",
]

SAMPLE_SETPOINTS: tuple[tuple[str, str], ...] = (
    ("helicopter_telemetry.csv", "setpoint"),
    ("px4_quad_hops.ulg", "vehicle_rates_setpoint.roll"),
    ("px4_manual_flight.ulg", "vehicle_rates_setpoint.roll"),
    ("joystick_session.mcap", "/joy.axes[0]"),
)
"""The sample logs (``samples/``) and setpoints the single-precision bound is measured on and the tests
run the exported code on: the paper's helicopter setpoint (synthetic), a real PX4 quadrotor's roll-rate
setpoint and a real fixed wing's roll-rate setpoint, a joystick axis (synthetic)."""


@dataclass(frozen=True, eq=False)
class Vectors:
    """A setpoint on the tick grid and the kernel's outputs."""

    t_s: np.ndarray
    """Shape (n,), float64: s from the log's start."""
    x: np.ndarray
    """Shape (n,), float64: the setpoint, its unit."""
    out: FilterOutput
    """The Python kernel's q (unit), q̇ (unit/s), q̈ (unit/s²), shape (n,) each."""
    source: str
    """``file selector``."""


def log_vectors(
    prog: Program,
    spec_params: Mapping[str, Any],
    log: Path,
    setpoint: SignalSpec,
    read: ReadOptions = DEFAULT_READ,
    window: Window | None = None,
) -> Vectors:
    """Sample a log's setpoint on the causal grid at the program's rate and run the kernel on it.

    Parameters
    ----------
    prog : Program
        The exported generator.
    spec_params : Mapping
        Its parameters as given.
    log : Path
        The log.
    setpoint : SignalSpec
        The ``-s`` argument.
    read : ReadOptions
        How to read the log.
    window : Window, optional
        ``--start``/``--end``; the rate is always the program's.

    Raises
    ------
    McsReplayError
        What reading and sampling refuse, naming the log.
    """
    from ..jobs.sampling import sample_log

    w = Window(
        rate_hz=prog.rate_hz,
        start_s=window.start_s if window else None,
        end_s=window.end_s if window else None,
    )
    sampled = sample_log(log, [setpoint], read=read, window=w, min_ticks=2)
    (x,) = sampled.setpoints.values()
    x = np.asarray(x, dtype=np.float64)
    t_s = (sampled.grid.t_ns - sampled.grid.origin_ns) / 1e9
    return Vectors(t_s, x, kernel_output(prog, spec_params, x), f"{log.name} {setpoint.selector}")


def sample_vectors(prog: Program, spec_params: Mapping[str, Any]) -> list[Vectors]:
    """The vectors of every :data:`SAMPLE_SETPOINTS` log at the program's rate.

    Parameters
    ----------
    prog : Program
        The exported generator.
    spec_params : Mapping
        Its parameters as given.
    """
    from ..signals import parse_signal_spec

    root = data_dir("samples")
    return [
        log_vectors(prog, spec_params, root / name, parse_signal_spec(sel)) for name, sel in SAMPLE_SETPOINTS
    ]


def peak_relative_error(got: Sequence[np.ndarray], want: FilterOutput) -> dict[str, float]:
    """Per output, the worst |got - want| over the ticks divided by the peak |want| (1 where it is 0).

    Parameters
    ----------
    got : sequence of numpy.ndarray
        q, q̇, q̈, shape (n,) each.
    want : FilterOutput
        The reference.

    Returns
    -------
    dict
        ``q``, ``qd``, ``qdd``: dimensionless.
    """
    out = {}
    for name, g, w in zip(("q", "qd", "qdd"), got, want, strict=True):
        w = np.asarray(w)
        peak = float(np.max(np.abs(w))) or 1.0
        out[name] = float(np.max(np.abs(np.asarray(g, dtype=np.float64) - w))) / peak
    return out


def single_bound(prog: Program, vectors: Sequence[Vectors]) -> dict[str, float]:
    """The worst single-precision error on the vectors, rounded up to two significant digits.

    The single-precision code is run as :func:`~.programs.evaluate` runs it (each operation rounded
    to float), which is what the compiled ``--float single`` header computes.

    Parameters
    ----------
    prog : Program
        The exported generator.
    vectors : sequence of Vectors
        The logs to measure on.

    Returns
    -------
    dict
        ``q``, ``qd``, ``qdd``: the bound on |single - double| / peak |double|.
    """
    worst = {"q": 0.0, "qd": 0.0, "qdd": 0.0}
    for v in vectors:
        got = evaluate(prog, v.x, single=True)
        for k, e in peak_relative_error(got, v.out).items():
            worst[k] = max(worst[k], e)
    return {k: _round_up(e) for k, e in worst.items()}


def _round_up(v: float) -> float:
    if v <= 0.0 or not np.isfinite(v):
        return float(v)
    e = int(np.floor(np.log10(v))) - 1
    return float(np.ceil(v / 10.0**e) * 10.0**e)


def write_vectors(path: Path, vec: Vectors) -> None:
    """Write a vectors CSV (module docstring), atomically.

    Parameters
    ----------
    path : Path
        ``FILE.csv``.
    vec : Vectors
        The vectors.
    """
    from ..io.atomic import atomic_output

    with atomic_output(path) as tmp, open(tmp, "w", newline="\n") as f:
        f.write("tick,t_s,x,q,qd,qdd\n")
        q, qd, qdd = vec.out
        for k in range(vec.x.shape[0]):
            f.write(f"{k},{vec.t_s[k]:.17g},{vec.x[k]:.17g},{q[k]:.17g},{qd[k]:.17g},{qdd[k]:.17g}\n")


def read_vectors(path: Path) -> Vectors:
    """Read a vectors CSV back.

    Parameters
    ----------
    path : Path
        A file :func:`write_vectors` wrote.

    Raises
    ------
    InputError
        If it is not one.
    """
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as e:
        raise InputError(f"not a vectors file: {e}", source=str(path)) from None
    if data.shape[1] != 6:
        raise InputError(f"a vectors file has 6 columns, this one {data.shape[1]}", source=str(path))
    return Vectors(data[:, 1], data[:, 2], FilterOutput(data[:, 3], data[:, 4], data[:, 5]), path.name)


_BENCH = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "{header}"
int main(void)
{{
    static {real} xs[4096];
    unsigned int r = 12345u;
    for (int i = 0; i < 4096; ++i) {{
        r = r * 1103515245u + 12345u;
        xs[i] = ({real})((r >> 8) % 1000) / ({real})1000;
    }}
    {prefix}_state s;
    {real} q = 0, qd = 0, qdd = 0;
    volatile {real} sink = 0;
    double best = 1e300;
    const long n = {steps}L;
    for (int rep = 0; rep < 5; ++rep) {{
        {prefix}_init(&s, xs[0]);
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (long k = 1; k < n; ++k) {{
            {prefix}_step(&s, xs[k & 4095], &q, &qd, &qdd);
            sink = q + qd + qdd;
        }}
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double ns = (double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec);
        ns /= (double)(n - 1);
        if (ns < best) best = ns;
    }}
    (void)sink;
    printf("%.3g\n", best);
    return 0;
}}
"""


def find_cc() -> str | None:
    """The C compiler: ``$CC``, else ``cc`` or ``gcc`` on the PATH; None if there is none."""
    cc = os.environ.get("CC")
    if cc and shutil.which(cc):
        return shutil.which(cc)
    return shutil.which("cc") or shutil.which("gcc")


def time_c_step(header: str, prefix: str, single: bool, steps: int = 2_000_000) -> str | None:
    """Compile the header into a loop of ``steps`` ticks and time it (best of 5).

    Parameters
    ----------
    header : str
        The header's text.
    prefix : str
        Its prefix.
    single : bool
        ``float`` (else ``double``).
    steps : int
        Ticks per run.

    Returns
    -------
    str or None
        ``"N ns per step (COMPILER -O2, this machine; the step with a store of its three outputs)"``;
        None without a C compiler or when it fails.
    """
    cc = find_cc()
    if cc is None:
        return None
    real = "float" if single else "double"
    with tempfile.TemporaryDirectory(prefix="mcs-replay-export-") as d:
        (Path(d) / "gen.h").write_text(header)
        (Path(d) / "bench.c").write_text(_BENCH.format(header="gen.h", real=real, prefix=prefix, steps=steps))
        exe = Path(d) / "bench"
        try:
            subprocess.run(
                [cc, "-std=c99", "-O2", "-o", str(exe), str(Path(d) / "bench.c")],
                check=True,
                capture_output=True,
                timeout=120,
            )
            out = subprocess.run([str(exe)], check=True, capture_output=True, text=True, timeout=120).stdout
            ns = float(out.strip())
        except (OSError, subprocess.SubprocessError, ValueError):
            return None
    name = Path(cc).name
    return f"{ns:g} ns per step ({name} -std=c99 -O2 on the machine that exported this file)"
