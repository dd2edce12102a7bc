"""Benchmark: start-up and first run -- ``filter`` on a 300 kB CSV, whole process, and the first run after
``pip install``.

Run: ``python tests/bench/bench_startup.py [--against REF] [--repeat N] [--no-install]``. Prints figures
measured side by side in one run (best of N, the commands alternating; the machines are shared and
noisy); asserts nothing about time.

1. ``filter`` on a 300 kB, 200 Hz helicopter CSV (11 500 rows) with ``-f mcs -f fd -o out.csv``, whole
   process: wall time and peak RSS (target <= 1.2 s, <= 200 MiB). Anchors in the same run: Python alone,
   and Python importing what every command needs (numpy, typer with its pydantic, rich) -- the floor.
   With ``--against REF`` the same command of that git revision's package (``git archive``), alternating.
2. The plain kernels against numba: importing numba and loading the cached MCS kernel, in a fresh
   process, against the plain kernel's cost per sample -- the break-even that
   :data:`mcs_replay.filters._jit.PLAIN_BUDGET` is chosen below.
3. The first run after install: ``pip install --no-deps --target`` of this checkout into an empty folder
   (the dependencies are this Python's), then ``filter`` on ``samples/helicopter_telemetry.csv`` (2450
   rows: the plain kernels, nothing to compile), the same on a CSV past the plain budget (numba compiles
   the two kernels it uses, and caches them), and that again (loaded from the cache) (target <= 3 s);
   then ``replay`` of the sample with the helicopter (its closed loop compiled), and again; then the four
   filter kernels compiled, and loaded from the cache, each timed.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RATE = 200.0
ROWS = 10_000
"""300 kB of CSV."""
BIG_ROWS = 120_000
"""Past the plain budget with two generators (2.4e5 samples)."""
ARGS = ["-s", "setpoint", "-m", "angle", "-f", "mcs", "-f", "fd", "-q"]


def write_csv(path: Path, rows: int) -> None:
    """A helicopter log like samples/helicopter_telemetry.csv: held setpoint steps, a noisy angle."""
    import numpy as np

    rng = np.random.default_rng(0)
    t = np.arange(rows) / RATE
    sp = np.repeat(rng.uniform(0.2, 0.6, rows // 490 + 1), 490)[:rows]
    angle = sp + rng.normal(0, 0.01, rows)
    with path.open("w") as f:
        f.write("t,setpoint,angle,u\n")
        f.writelines(f"{a:.3f},{b:.6g},{c:.10g},1\n" for a, b, c in zip(t, sp, angle, strict=True))


_MEASURE = ("import os, resource, subprocess, sys, time; t = time.perf_counter(); "
            "p = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE); "
            "w = time.perf_counter() - t; sys.stderr.write(p.stderr.decode()); "
            "print(p.returncode, w, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
"""Runs a command and prints its exit status, wall time and peak RSS (KiB): a small process forks it, so
that the peak is the command's (a fork of this bench would count the bench's own memory)."""


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall time, s, and peak RSS, MiB, of one process."""
    proc = subprocess.run([sys.executable, "-c", _MEASURE, *cmd], env=env, capture_output=True, text=True,
                          cwd=tempfile.gettempdir())  # not the checkout: `-m` puts the cwd first on sys.path
    code, wall, rss = proc.stdout.split()
    if int(code) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({code}): {proc.stderr}")
    return float(wall), int(rss) / 1024.0


def env_with(path: Path | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if path is not None:
        env["PYTHONPATH"] = str(path)
    return env


def export(ref: str, into: Path) -> Path:
    """The package of git revision ``ref`` (its mcs_replay folder) under ``into``."""
    data = subprocess.run(["git", "-C", str(REPO), "archive", ref, "mcs_replay"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def best(cases: dict[str, list[str]], envs: dict[str, dict[str, str]], repeat: int) -> dict[str, tuple]:
    """Each case run ``repeat`` times, the cases alternating; the best wall time and its RSS."""
    out: dict[str, tuple[float, float]] = {}
    for _ in range(repeat):
        for name, cmd in cases.items():
            wall, rss = run(cmd, envs[name])
            if name not in out or wall < out[name][0]:
                out[name] = (wall, rss)
    return out


def whole_process(tmp: Path, against: str | None, repeat: int) -> None:
    csv = tmp / "heli_300k.csv"
    write_csv(csv, ROWS)
    print(f"1. filter {csv.stat().st_size / 1e3:.0f} kB CSV ({ROWS} rows) -f mcs -f fd -o out.csv, "
          f"whole process, best of {repeat}")
    py = sys.executable
    cases = {"python -c pass": [py, "-c", "pass"],
             "import numpy, typer (+pydantic), rich.table": [
                 py, "-c", "import numpy, typer, pydantic, rich.console, rich.table"],
             "this checkout": [py, "-m", "mcs_replay", "filter", str(csv), *ARGS, "-o", str(tmp / "a.csv")]}
    envs = {k: env_with(REPO) for k in cases}
    if against:
        old = export(against, tmp / "against")
        cases[f"{against}"] = [py, "-m", "mcs_replay", "filter", str(csv), *ARGS, "-o", str(tmp / "b.csv")]
        envs[f"{against}"] = env_with(old)
        for name in ("this checkout", against):  # compile the .pyc files and the numba cache first
            run(cases[name], envs[name])
    else:
        run(cases["this checkout"], envs["this checkout"])
    res = best(cases, envs, repeat)
    for name, (wall, rss) in res.items():
        print(f"   {name:46s} {wall:6.2f} s  {rss:6.0f} MiB")
    if against:
        (a, ra), (b, rb) = res["this checkout"], res[against]
        print(f"   this checkout / {against}: {a / b:.2f}x the time, {ra / rb:.2f}x the memory")
        same = (tmp / "a.csv").read_bytes() == (tmp / "b.csv").read_bytes()
        print(f"   the two out.csv files are the same bytes: {same}")


def break_even(repeat: int) -> None:
    print("2. the plain kernels against numba, fresh processes, best of", repeat)
    numba_load = ("import time, numpy as np; from mcs_replay.filters import _mcs; x = np.ones(10); "
                  "t = time.perf_counter(); k = _mcs._mcs_kernel.compiled(); "
                  "k(x, 0.0, *_mcs.mcs_coefficients(0.2, 0.005), np.empty(10), np.empty(10), np.empty(10)); "
                  "print(time.perf_counter() - t)")
    plain = ("import time, numpy as np; from mcs_replay.filters import _mcs, _fd; n = 100_000; "
             "x = np.cumsum(np.random.default_rng(0).normal(size=n)); o = [np.empty(n) for _ in range(3)]; "
             "t = time.perf_counter(); "
             "_mcs._mcs_kernel.py_func(x, 0.0, *_mcs.mcs_coefficients(0.2, 0.005), *o); "
             "a = time.perf_counter() - t; t = time.perf_counter(); "
             "_fd._fd_kernel.py_func(x, 0.0, 0.005, 0.02, 0.99, o[0], o[1]); "
             "print(a / n, (time.perf_counter() - t) / n)")
    env = env_with(REPO)
    subprocess.run([sys.executable, "-c", numba_load], env=env, check=True, capture_output=True)  # the cache
    loads, mcs, fd = [], [], []
    for _ in range(repeat):
        loads.append(float(subprocess.run([sys.executable, "-c", numba_load], env=env, check=True,
                                          capture_output=True, text=True).stdout))
        a, b = subprocess.run([sys.executable, "-c", plain], env=env, check=True, capture_output=True,
                              text=True).stdout.split()
        mcs.append(float(a))
        fd.append(float(b))
    load, per = min(loads), max(min(mcs), min(fd))
    from mcs_replay.filters._jit import PLAIN_BUDGET

    print(f"   import numba + load the cached MCS kernel: {load:.2f} s; plain kernel: "
          f"mcs {min(mcs) * 1e9:.0f} ns, fd {min(fd) * 1e9:.0f} ns a sample")
    print(f"   break-even: {load / per:,.0f} samples (one kernel); PLAIN_BUDGET = {PLAIN_BUDGET:,} "
          f"({PLAIN_BUDGET / (load / per):.2f}x the break-even, {PLAIN_BUDGET * per:.2f} s of plain work)")


def first_run(tmp: Path) -> None:
    print("3. the first run after install (pip install --no-deps --target EMPTY .; nothing cached)")
    site = tmp / "site"
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site),
                    str(REPO)], check=True, capture_output=True)
    print(f"   pip install: {time.perf_counter() - t:.1f} s")
    env = env_with(site)
    env.pop("NUMBA_CACHE_DIR", None)
    big = tmp / "heli_big.csv"
    write_csv(big, BIG_ROWS)  # past the plain budget: numba compiles the kernels the job uses
    sample = REPO / "samples" / "helicopter_telemetry.csv"
    small = tmp / "heli_300k.csv"
    if not small.exists():
        write_csv(small, ROWS)
    steps = [(f"first run, the 300 kB CSV ({ROWS} rows: plain kernels, nothing compiled)", small),
             ("again", small),
             (f"first run past the plain budget ({BIG_ROWS} rows: numba compiles mcs, fd)", big),
             ("again (numba's cache)", big)]
    for label, csv in steps:
        wall, rss = run([sys.executable, "-m", "mcs_replay", "filter", str(csv), *ARGS, "-o",
                         str(tmp / "first.csv")], env)
        print(f"   {label:70s} {wall:6.2f} s  {rss:6.0f} MiB")
    replay = [sys.executable, "-m", "mcs_replay", "replay", str(sample), "-s", "setpoint", "-m", "angle",
              "--plant", "helicopter", "--table", str(tmp / "replay.csv"), "-q"]
    for label in ("first replay of the sample CSV (numba compiles the helicopter loop)", "again"):
        wall, rss = run(replay, env)
        print(f"   {label:70s} {wall:6.2f} s  {rss:6.0f} MiB")
    kernels = ("import time, numpy as np; from mcs_replay.filters import _mcs, _fd, _cf2, _levant; "
               "x = np.ones(10); o = [np.empty(10) for _ in range(3)]; t0 = time.perf_counter(); "
               "import numba; t = time.perf_counter(); "
               "_mcs._mcs_kernel.compiled()(x, 0.0, *_mcs.mcs_coefficients(0.2, 0.005), *o); "
               "a = time.perf_counter(); "
               "_fd._fd_kernel.compiled()(x, 0.0, 0.005, 0.02, 0.99, o[0], o[1]); b = time.perf_counter(); "
               "_cf2.cf2(x, 0.005); _levant.levant(x, 0.005); c = time.perf_counter(); "
               "print(t - t0, a - t, b - a, c - b)")
    for label in ("compiled", "loaded from numba's cache"):
        t = subprocess.run([sys.executable, "-c", kernels], env={**env, "MCS_REPLAY_PLAIN_BUDGET": "0"},
                           check=True, capture_output=True, text=True, cwd=tmp).stdout.split()
        print(f"   the kernels {label}: import numba {float(t[0]):.2f} s, then mcs {float(t[1]):.2f} s, "
              f"fd {float(t[2]):.2f} s, cf2 + levant {float(t[3]):.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", help="a git revision whose package runs the same command, alternating")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-install", action="store_true", help="skip the first-run part (pip install)")
    ap.add_argument("--only-install", action="store_true", help="only the first-run part")
    a = ap.parse_args()
    sys.path.insert(0, str(REPO))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not a.only_install:
            whole_process(tmp, a.against, a.repeat)
            break_even(a.repeat)
        if not a.no_install:
            first_run(tmp)


if __name__ == "__main__":
    main()
