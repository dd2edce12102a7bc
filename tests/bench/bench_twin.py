"""Benchmark: the rate-loop twin -- fitting three axes of a 10-minute 250 Hz log, and replaying on it.

Run: ``python tests/bench/bench_twin.py`` (not part of the test suite; it prints the best of a few repeats).

Scenario: the synthetic PX4 flight of ``tests/twin_log.py`` (a known twin, pilot-like rate steps on every
axis, gyro noise), 600 s at 250 Hz, written as a ulog2csv folder; ``fit --plant quadrotor-rate`` through
the job (reading the folder, finding the flight, three axes); then the kernel replaying the three axes
with the ``px4`` and ``mcs`` runs.

Targets (issue 15): one fit of three axes on a 10-minute 250 Hz log in under 30 s; replay >= 2000x
real time (kernel).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import best_of

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from mcs_replay.jobs.twin import TwinFitJob, run_twin_fit_job
from mcs_replay.plants.rate_twin import AXES
from mcs_replay.sim.rate_twin_loop import paper_runs, simulate_rate_twin
from tests.twin_log import TRUE_TWIN, pilot_setpoints, write_twin_folder

DURATION = 600.0
RATE = 250.0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        folder = write_twin_folder(Path(tmp) / "long", duration_s=DURATION)
        print(f"wrote the {DURATION:g} s log in {time.perf_counter() - t:.1f} s")
        job = TwinFitJob(log=folder)
        result = None

        def fit() -> None:
            nonlocal result
            result = run_twin_fit_job(job)

        wall = best_of(fit, repeat=2)
        assert result is not None
        print(f"fit of 3 axes, {DURATION:g} s at {RATE:g} Hz: {wall:.1f} s wall (target < 30 s)")
        for a in result.axes:
            print(f"  {a.axis}: held-out R² {a.r2_holdout:.4f} (baseline {a.baseline_r2_holdout:.4f}), "
                  f"{a.nfev} simulations")
    n = int(DURATION * RATE)
    sp = pilot_setpoints(n, 1 / RATE, np.random.default_rng(0))
    setpoints = {f"{a}_rate": sp[:, j] for j, a in enumerate(AXES)}
    runs = paper_runs()
    simulate_rate_twin(setpoints, 1 / RATE, runs, params=TRUE_TWIN)  # compile
    wall = best_of(lambda: simulate_rate_twin(setpoints, 1 / RATE, runs, params=TRUE_TWIN), repeat=3)
    print(f"replay, 3 axes x {len(runs)} runs, {DURATION:g} s: {wall * 1e3:.1f} ms wall = "
          f"{DURATION / wall:,.0f}x real time for the batch, {DURATION * len(runs) / wall:,.0f}x per run "
          "(target >= 2000x)")


if __name__ == "__main__":
    main()
