"""Benchmark: the exported C step beside the Python kernel it reproduces, per tick.

Run: ``python tests/bench/bench_export.py [RATE_HZ]`` (default 250; not part of the test suite). For
each exportable generator (default parameters, and MCS at ratio 0.06) it prints the ns per step of
the exported C header compiled with ``-std=c99 -O2`` (double and float, the best of 5 runs of 2·10⁶
steps, as ``export`` states it in the header), the ns per sample of the compiled Python kernel on
10⁶ samples (best of 3; its input check and output arrays included), and their ratio, measured side
by side in the same minute. It asserts nothing: the machines are shared.
"""

from __future__ import annotations

import sys

import numpy as np
from _timing import best_of

from mcs_replay.export import export_code
from mcs_replay.export.render import Precision, render_c
from mcs_replay.export.vectors import find_cc, time_c_step
from mcs_replay.filters import get_filter
from mcs_replay.spec import parse_filter_spec

SPECS = ("mcs:ratio=0.06", "bd", "fd", "cf2", "cf2:hold=1", "sg")


def main(rate_hz: float = 250.0) -> None:
    if find_cc() is None:
        print("no C compiler found ($CC, cc, gcc): nothing to compare")
        return
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(0.0, 0.01, 1_000_000))
    h0 = 1.0 / rate_hz
    print(f"{'spec':<16} {'C double':>10} {'C float':>10} {'kernel':>10} {'kernel/C':>9}   (ns per tick)")
    for text in SPECS:
        spec = parse_filter_spec(text)
        fdef = get_filter(spec.name)
        fdef(x[:100], h0, **spec.params)  # compile the kernel once
        kernel_ns = best_of(lambda fdef=fdef, spec=spec: fdef(x, h0, **spec.params)) / x.shape[0] * 1e9
        e = export_code(spec, rate_hz, "c", bench=False)
        unstated = Precision(True, {"q": 0.0, "qd": 0.0, "qdd": 0.0}, ())  # the bound is not what is timed
        single = render_c(e.program, e.prefix, "bench", unstated)
        cd, cf = time_c_step(e.text, e.prefix, False), time_c_step(single, e.prefix, True)
        nd = float(cd.split()[0]) if cd else float("nan")
        nf = float(cf.split()[0]) if cf else float("nan")
        print(f"{text:<16} {nd:>10.3g} {nf:>10.3g} {kernel_ns:>10.3g} {kernel_ns / nd:>9.2f}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 250.0)
