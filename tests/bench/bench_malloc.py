"""Benchmark: glibc malloc settings of a worker process (``MALLOC_TRIM_THRESHOLD_``), side by side.

Run: ``python tests/bench/bench_malloc.py [ROUNDS]`` (not part of the test suite; it asserts nothing
about time and prints ratios measured in alternating rounds, best of each).

Dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (its config
``distributed.nanny.pre-spawn-environ``) so that freed memory goes back to the system at once. Setting
that variable at all also switches off glibc's dynamic mmap threshold: every array above 128 KiB is
then mmap'ed and unmapped on each allocation, and its pages are faulted in again, zeroed, each time.
A sweep allocates arrays of a log's length per setting and per metric, so that costs time.

Each variant is a fresh worker-like process (one numba thread, as a Dask worker with one thread or a
``--jobs`` process): it reads the logs, warms up (compiles or loads every kernel), then times the
same sweeps ``ROUNDS`` times. The variants take turns, so a change of the machine's load hits all.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
VARIANTS: dict[str, dict[str, str] | None] = {
    "glibc default (unset)": {},
    "Dask's default (65536)": {"MALLOC_TRIM_THRESHOLD_": "65536"},
    "--cluster local workers": None,  # filled in from mcs_replay.jobs.executor.WORKER_MALLOC_ENV
    "--jobs workers (mallopt)": {"BENCH_MALLOPT": "1"},  # the same, set after the start (as after a fork)
}


def child(rounds: int) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import tempfile

    import numpy as np
    from _timing import best_of

    from mcs_replay.jobs.sweep import SweepJob, run_sweep_job
    from mcs_replay.signals import parse_signal_spec

    # a long synthetic log: 10 min at 250 Hz (150 000 ticks, 1.2 MB per array), steps every 2 s and noise
    rng = np.random.default_rng(1)
    t = np.arange(150_000) / 250.0
    sp = np.repeat(rng.uniform(-0.5, 0.5, 300), 500) + 0.01 * rng.standard_normal(t.size)
    long_log = Path(tempfile.mkdtemp()) / "long_250hz.csv"
    np.savetxt(long_log, np.column_stack([t, sp]), delimiter=",", header="t,setpoint", comments="",
               fmt="%.6f")
    jobs = {
        "open loop (synthetic, 10 min at 250 Hz, 60 settings)": SweepJob(
            logs=[long_log], setpoints=[parse_signal_spec("setpoint")],
            grids=["mcs:ratio=0.01:0.5:30", "fd:tau=0.001:0.05:30"], jobs=1),
        "closed loop (helicopter, 200 Hz, 100 settings)": SweepJob(
            logs=[REPO / "samples" / "helicopter_telemetry.csv"], setpoints=[parse_signal_spec("setpoint")],
            grids=["mcs:ratio=0.01:0.5:50,kp=40|45"], plant="helicopter", jobs=1),
        "open loop (PX4 SITL takeoff, 3 axes, 120 settings)": SweepJob(
            logs=[REPO / "samples" / "px4_takeoff_sitl.ulg"],
            setpoints=[parse_signal_spec(f"{a}=vehicle_rates_setpoint.{a}")
                       for a in ("roll", "pitch", "yaw")],
            grids=["mcs:ratio=0.01:0.5:40", "fd:tau=0.001:0.05:40", "cf2:wn=5:50:20,zeta=0.7|1"], jobs=1),
    }
    if os.environ.get("BENCH_MALLOPT"):
        from mcs_replay.jobs.executor import apply_worker_malloc

        assert apply_worker_malloc()
    for job in jobs.values():
        run_sweep_job(job)  # warm-up
    print(json.dumps({name: best_of(lambda j=job: run_sweep_job(j), repeat=rounds)
                      for name, job in jobs.items()}))


def main() -> None:
    from mcs_replay.jobs.executor import WORKER_MALLOC_ENV

    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    VARIANTS["--cluster local workers"] = dict(WORKER_MALLOC_ENV)
    best: dict[str, dict[str, float]] = {}
    for _ in range(2):  # two passes over the variants, in turn; best of all
        for variant, extra in VARIANTS.items():
            env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
            env.update(extra or {}, NUMBA_NUM_THREADS="1", PYTHONPATH=str(REPO))
            out = subprocess.run([sys.executable, __file__, "--child", str(rounds)], env=env, check=True,
                                 capture_output=True, text=True).stdout
            times = json.loads(out.strip().splitlines()[-1])
            for job, t in times.items():
                best.setdefault(job, {})[variant] = min(t, best.get(job, {}).get(variant, float("inf")))
    print(f"CPUs: {os.cpu_count()}; each variant a fresh process with one numba thread; best of "
          f"{2 * rounds} sweeps")
    ours = " ".join(f"{k}={v}" for k, v in WORKER_MALLOC_ENV.items())
    print(f"the workers mcs-replay starts: {ours}")
    for job, times in best.items():
        base = times["glibc default (unset)"]
        print(f"{job}:")
        for variant, t in times.items():
            print(f"  {variant:25s} {t:7.3f} s   x{t / base:5.2f} of the glibc default")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        child(int(sys.argv[2]))
    else:
        main()
