"""Benchmark: ``filter`` on a 10^6-message MCAP against a plain read of all its messages with mcap.

Run: ``python tests/bench/bench_mcap.py [N]`` (default N = 1,000,000 messages). Prints the times
and their ratios, measured side by side in one run (the StreamReader read and the filter interleaved,
best of two each; target: the filter at most 0.3x mcap's StreamReader).
The file has a 100 Hz JSON setpoint channel and a 100 Hz JSON state channel, zstd chunks.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from mcs_replay.jobs.filter import FilterJob, run_filter_job
from mcs_replay.signals import parse_signal_spec
from mcs_replay.spec import parse_filter_specs
from mcs_replay.ticks import Window


def write_log(path: Path, n_messages: int) -> None:
    rng = np.random.default_rng(0)
    n = n_messages // 2
    t0 = 1_700_000_000_000_000_000
    sp = np.repeat(rng.uniform(-1, 1, n // 200 + 1), 200)[:n]
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        s1 = w.register_schema("Setpoint", "jsonschema", b'{"type":"object"}')
        s2 = w.register_schema("State", "jsonschema", b'{"type":"object"}')
        c1 = w.register_channel("/setpoint", "json", s1)
        c2 = w.register_channel("/state", "json", s2)
        for k in range(n):
            t = t0 + k * 10_000_000
            w.add_message(c1, log_time=t, publish_time=t, sequence=k,
                          data=json.dumps({"roll": float(sp[k])}).encode())
            w.add_message(c2, log_time=t + 5_000_000, publish_time=t + 5_000_000, sequence=k,
                          data=json.dumps({"roll": float(sp[k]) * 0.9}).encode())
        w.finish()


def main() -> None:
    n_messages = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "big.mcap"
        write_log(log, n_messages)
        size = log.stat().st_size

        def plain_read() -> int:
            count = 0
            with log.open("rb") as f:
                for _ in make_reader(f).iter_messages():
                    count += 1
            return count

        def stream_read() -> int:
            count = 0
            with log.open("rb") as f:
                for rec in StreamReader(f, validate_crcs=True).records:
                    count += type(rec).__name__ == "Message"
            return count

        job = FilterJob(log=log, setpoints=[parse_signal_spec("roll=/setpoint.roll")],
                        measured=[parse_signal_spec("roll=/state.roll")],
                        filters=parse_filter_specs(["mcs:ratio=0.06", "fd"]), out=Path(d) / "out.mcap")
        warm = replace(job, window=Window(end_s=1.0), out=Path(d) / "warm.mcap", measured=[])
        run_filter_job(warm)  # compile the kernels once
        t = time.perf_counter()
        count = plain_read()
        t_read = time.perf_counter() - t
        t_stream = t_filter = float("inf")
        for _ in range(2):  # interleaved, best of two each: the machines are shared and noisy
            t = time.perf_counter()
            stream_read()
            t_stream = min(t_stream, time.perf_counter() - t)
            t = time.perf_counter()
            report = run_filter_job(job)
            t_filter = min(t_filter, time.perf_counter() - t)
        out_size = (Path(d) / "out.mcap").stat().st_size
        print(f"{count:,} messages, {size / 1e6:.1f} MB in, {out_size / 1e6:.1f} MB out, "
              f"{len(report.result.grid):,} ticks x 2 filters added")
        print(f"  plain read (mcap make_reader().iter_messages()): {t_read:6.2f} s")
        print(f"  plain read (mcap StreamReader, every record, CRCs checked):  {t_stream:6.2f} s")
        print(f"  mcs-replay filter -o out.mcap (read, filter, copy every record, add channels): "
              f"{t_filter:6.2f} s   ratio {t_filter / t_read:.2f}x vs make_reader, "
              f"{t_filter / t_stream:.2f}x vs StreamReader (target <= 0.3x)")


if __name__ == "__main__":
    main()
