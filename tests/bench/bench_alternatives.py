"""Benchmark: the cost of selector alternatives (``-m 'roll=A|B'``) against naming the one the log has.

Run: ``python tests/bench/bench_alternatives.py [LOG.ulg]`` (not part of the test suite; it prints times
and ratios measured side by side in one run). Default log: the shared 69 s ``sample.ulg`` of 2019
(unzipped into a temporary folder), which has ``vehicle_attitude.rollspeed`` and no
``vehicle_angular_velocity``, else ``samples/px4_manual_flight.ulg``.

When the log has every first alternative the signals are read once, as without alternatives; when it
lacks the first of one spec's alternatives, the reader reads again with the next (one more read each);
with several specs of alternatives it tries each alone (the general, slower path).
"""

from __future__ import annotations

import sys
import tempfile
import zipfile
from functools import partial
from pathlib import Path

import _timing

from mcs_replay.io.readers import read_signals
from mcs_replay.signals import parse_signal_spec

ROOT = Path(__file__).resolve().parents[2]
best_of = partial(_timing.best_of, repeat=5)


def main(path: Path) -> None:
    sp = parse_signal_spec("roll=vehicle_rates_setpoint.roll")
    have = read_signals(path, [sp, parse_signal_spec(
        "roll=vehicle_angular_velocity.xyz[0]|vehicle_attitude.rollspeed")]).selectors()[1]
    old, new = "vehicle_attitude.rollspeed", "vehicle_angular_velocity.xyz[0]"
    other = old if have != old else new
    direct = [sp, parse_signal_spec(f"roll={have}")]
    first = [sp, parse_signal_spec(f"roll={have}|{other}")]
    second = [sp, parse_signal_spec(f"roll={other}|{have}")]
    t_direct = best_of(lambda: read_signals(path, direct))
    t_first = best_of(lambda: read_signals(path, first))
    t_second = best_of(lambda: read_signals(path, second))
    print(f"{path.name}: {path.stat().st_size / 1e6:.2f} MB; the log has {have}, not {other}")
    print(f"-m roll={have:<40} {t_direct * 1e3:8.1f} ms")
    print(f"-m roll={have}|{other}".ljust(49) + f" {t_first * 1e3:8.1f} ms   ({t_first / t_direct:.2f}x)")
    print(f"-m roll={other}|{have}".ljust(49) + f" {t_second * 1e3:8.1f} ms   ({t_second / t_direct:.2f}x)")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        shared = ROOT.parent / "shared" / "data" / "real" / "ulog" / "sample.ulg.zip"
        if shared.exists():
            with tempfile.TemporaryDirectory() as d, zipfile.ZipFile(shared) as z:
                z.extractall(d)
                main(Path(d) / "sample.ulg")
        else:
            main(ROOT / "samples" / "px4_manual_flight.ulg")
