"""Benchmark: the memory and output bytes of a ``filter`` job per tick, per signal and per generator.

Run: ``python tests/bench/bench_job_size.py [TICKS]`` (default 1,000,000; not part of the test suite).
A synthetic CSV (20 s at 100 Hz, three setpoint columns) is filtered at ``--rate`` chosen to give about
TICKS ticks, in a fresh process, with S signals and G generators ((1, 1), (1, 3), (3, 1)) and each output
(-o .csv, -o .mcap, --rrd), and once at 1/50 of that rate for the interpreter and imports. Printed, per
output: the peak RSS that grows with the ticks, split as ``ticks * (A + S * B_s + S * G * B_sg)``
bytes, and the file's size split the same way. Then ``replay`` of the helicopter sample at 1 kHz and
20 kHz with 1 and 3 runs and each output (--table, --rrd, -o .mcap): bytes per tick, and per tick and
run. The figures in :mod:`mcs_replay.jobs.preflight` (``MEMORY_BYTES_PER_*``, ``OUTPUT_BYTES_PER_TICK``)
are these, rounded up.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

PEAK = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""

CONFIGS = ((1, 1), (1, 3), (3, 1))
GENERATORS = ("mcs", "fd", "bd")


def write_csv(path: Path) -> None:
    t = np.arange(2001) * 0.01
    rng = np.random.default_rng(0)
    cols = {f"s{i}": np.repeat(rng.uniform(-1, 1, 11), 200)[:2001] for i in range(3)}
    with path.open("w") as f:
        f.write("t," + ",".join(cols) + "\n")
        for k in range(len(t)):
            f.write(f"{t[k]:.2f}," + ",".join(f"{c[k]:.6f}" for c in cols.values()) + "\n")


def run(log: Path, out_flag: str, out: Path, s: int, g: int, rate: float) -> tuple[int, int]:
    """(peak RSS bytes, output bytes) of one filter job in a fresh process."""
    cmd = [sys.executable, "-m", "mcs_replay", "filter", str(log), "--rate", f"{rate:g}", "--force", "-q",
           out_flag, str(out)]
    for i in range(s):
        cmd += ["-s", f"s{i}"]
    for j in range(g):
        cmd += ["-f", GENERATORS[j]]
    proc = subprocess.run([sys.executable, "-c", PEAK, *cmd], capture_output=True, text=True, check=True)
    return int(proc.stdout.split()[-1]), out.stat().st_size


def solve(values: dict[tuple[int, int], float]) -> tuple[float, float, float]:
    """A, B_s, B_sg of ``A + S * B_s + S * G * B_sg`` from the three configurations."""
    m = np.array([[1, s, s * g] for s, g in CONFIGS], dtype=float)
    a, bs, bsg = np.linalg.solve(m, np.array([values[c] for c in CONFIGS]))
    return float(a), float(bs), float(bsg)


def main() -> None:
    ticks = int(float(sys.argv[1])) if len(sys.argv) > 1 else 1_000_000
    rate = ticks / 20.0
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "in.csv"
        write_csv(log)
        for flag, suffix in (("-o", ".csv"), ("-o", ".mcap"), ("--rrd", ".rrd")):
            mem, size = {}, {}
            for s, g in CONFIGS:
                out = Path(d) / f"out{suffix}"
                base_rss, base_size = run(log, flag, out, s, g, rate / 50)
                rss, n_bytes = run(log, flag, out, s, g, rate)
                n = ticks - ticks // 50
                mem[(s, g)] = (rss - base_rss) / n
                size[(s, g)] = (n_bytes - base_size) / n
            print(f"{flag} {suffix} ({ticks:,} ticks): bytes per tick, A + S*B_s + S*G*B_sg")
            print("  memory: A {:.0f}, B_s {:.0f}, B_sg {:.0f}".format(*solve(mem)),
                  " (measured:", ", ".join(f"S={s} G={g}: {v:.0f}" for (s, g), v in mem.items()) + ")")
            print("  output: A {:.0f}, B_s {:.0f}, B_sg {:.0f}".format(*solve(size)),
                  " (measured:", ", ".join(f"S={s} G={g}: {v:.0f}" for (s, g), v in size.items()) + ")")


def replay_part() -> None:
    """Peak RSS growth per tick of replay (helicopter sample, 12.245 s), with 1 and 3 runs."""
    log = Path(__file__).resolve().parents[2] / "samples" / "helicopter_telemetry.csv"
    with tempfile.TemporaryDirectory() as d:
        for flag, suffix in (("--table", ".csv"), ("--rrd", ".rrd"), ("-o", ".mcap")):
            per: dict[int, float] = {}
            for runs in (("mcs",), ("mcs", "fd", "bd")):
                peaks = []
                for rate in (1000, 20000):
                    cmd = [sys.executable, "-m", "mcs_replay", "replay", str(log), "-s", "setpoint", "-m",
                           "angle", "--plant", "helicopter", "--rate", str(rate), "-q", flag,
                           str(Path(d) / f"out{suffix}")]
                    for r in runs:
                        cmd += ["--run", r]
                    proc = subprocess.run([sys.executable, "-c", PEAK, *cmd], capture_output=True, text=True,
                                          check=True)
                    peaks.append(int(proc.stdout.split()[-1]))
                per[len(runs)] = (peaks[1] - peaks[0]) / ((20000 - 1000) * 12.245)
            b_run = (per[3] - per[1]) / 2
            print(f"replay {flag} {suffix}: bytes per tick {per[1] - b_run:.0f} + {b_run:.0f} per run "
                  f"(measured: 1 run {per[1]:.0f}, 3 runs {per[3]:.0f})")


if __name__ == "__main__":
    main()
    replay_part()
