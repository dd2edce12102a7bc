"""Benchmark: the client's peak memory and time for a sweep of 10, 100 and 1000 small logs on a Dask cluster.

Run: ``python tests/bench/bench_fleet_rss.py [ROUNDS]`` (not part of the test suite; it asserts nothing
and prints ratios measured side by side in one run).

The cluster (a scheduler and two one-thread workers) runs in a process of its own, so that what is
measured is the client alone: each sweep is a fresh ``python -m mcs_replay sweep ... --cluster ADDRESS
--table OUT.csv`` process, its peak RSS and CPU time from ``os.wait4``. The workers read the logs
themselves; the client hashes each log (the results dataset's key), sends its path and the job, and
streams the results into the dataset beside the table. The target (issue 14): the client's peak RSS for
1000 logs within 1.2x of that for 10. Rounds alternate the fleet sizes, so a change of the machine's load
hits all; per size the largest peak and the shortest wall time are shown.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SIZES = (10, 100, 1000)
GRID = ["-f", "mcs:ratio=0.02|0.06", "-f", "fd:tau=0.01"]

_CLUSTER = """
import sys
from distributed import LocalCluster
from mcs_replay.jobs.executor import WORKER_MALLOC_ENV
import dask
with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(WORKER_MALLOC_ENV)}):
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, protocol="tcp",
                           host="127.0.0.1", dashboard_address=None)
print(cluster.scheduler_address, flush=True)
sys.stdin.read()
cluster.close()
"""


def _logs(folder: Path, n: int) -> list[str]:
    """``n`` small CSV logs, each its own content: 20 s at 50 Hz, steps every 2 s."""
    import numpy as np

    out = []
    t = np.arange(1000) / 50.0
    for i in range(n):
        rng = np.random.default_rng(i)
        sp = np.repeat(rng.uniform(-0.5, 0.5, 10), 100)
        p = folder / f"log_{i:04d}.csv"
        np.savetxt(p, np.column_stack([t, sp]), delimiter=",", header="t,setpoint", comments="", fmt="%.6f")
        out.append(str(p))
    return out


def _sweep(logs: list[str], address: str, out: Path) -> tuple[float, float, float]:
    """(peak RSS MiB, wall s, CPU s) of one client process."""
    cmd = [sys.executable, "-m", "mcs_replay", "sweep", *logs, "-s", "setpoint", *GRID, "--cluster", address,
           "--table", str(out), "-q"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"the sweep failed ({proc.returncode}): {err}")
    return usage.ru_maxrss / 1024.0, wall, usage.ru_utime + usage.ru_stime


def main(rounds: int = 2) -> None:
    folder = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    fleet = _logs(folder, max(SIZES))
    cluster = subprocess.Popen([sys.executable, "-c", _CLUSTER], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
    try:
        address = (cluster.stdout.readline() if cluster.stdout else "").strip()
        if not address:
            raise SystemExit("the cluster did not start")
        _sweep(fleet[:10], address, folder / "warm.csv")  # the workers compile their kernels once
        peak = {n: 0.0 for n in SIZES}
        wall = {n: float("inf") for n in SIZES}
        cpu = {n: float("inf") for n in SIZES}
        for _ in range(rounds):
            for n in SIZES:
                r, w, c = _sweep(fleet[:n], address, folder / f"t{n}.csv")
                peak[n], wall[n], cpu[n] = max(peak[n], r), min(wall[n], w), min(cpu[n], c)
    finally:
        if cluster.stdin:
            cluster.stdin.close()
        cluster.wait(timeout=120)
    settings = 3
    print(f"client of a two-worker local Dask cluster, {settings} settings per log, {rounds} rounds "
          f"(peak: the largest, times: the shortest)")
    print(f"{'logs':>6} {'peak RSS MiB':>13} {'x of 10':>8} {'wall s':>8} {'client CPU s':>13} "
          f"{'CPU ms/log':>11}")
    for n in SIZES:
        print(f"{n:>6} {peak[n]:>13.1f} {peak[n] / peak[SIZES[0]]:>8.3f} {wall[n]:>8.2f} {cpu[n]:>13.2f} "
              f"{1000 * cpu[n] / n:>11.2f}")
    verdict = "holds" if peak[SIZES[-1]] <= 1.2 * peak[SIZES[0]] else "does NOT hold"
    print(f"target: peak RSS for {SIZES[-1]} logs within 1.2x of {SIZES[0]}: {verdict} "
          f"({peak[SIZES[-1]] / peak[SIZES[0]]:.3f}x)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
