"""Benchmark: one session read from JSON, ROS 2 (CDR) and protobuf MCAP, per selected message.

Run: ``python tests/bench/bench_decoders.py`` (not part of the test suite). The three bundled
samples hold the same joystick session (9000 messages, every one selected here): ``read_signals``
of a stick (or the commanded attitude) and the measured roll, best of five, side by side. JSON goes
through the reader's lean loop; ROS 2 messages are decoded by mcap-ros2-support's pure-Python CDR
reader and protobuf ones by the protobuf runtime, then walked by attribute; the ROS 2 and protobuf
rolls also convert a quaternion.
"""

from __future__ import annotations

import time
from pathlib import Path

from mcs_replay.io.readers import read_signals
from mcs_replay.signals import parse_signal_spec

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
CASES = {
    "json": ("joystick_session.mcap", ["/joy.axes[0]", "/attitude.roll"]),
    "ros2 (cdr)": ("joystick_session_ros2.mcap", ["/joy.axes[0]", "roll(/pose.pose.orientation)"]),
    "protobuf": ("attitude_session_protobuf.mcap",
                 ["roll(/attitude_setpoint.pose.orientation)", "roll(/attitude.pose.orientation)"]),
}


def main() -> None:
    """Print the time per selected message of each encoding, and its ratio to JSON."""
    per: dict[str, float] = {}
    for name, (file, selectors) in CASES.items():
        specs = [parse_signal_spec(s) for s in selectors]
        best = float("inf")
        for _ in range(5):
            t = time.perf_counter()
            log = read_signals(SAMPLES / file, specs)
            best = min(best, time.perf_counter() - t)
        n = sum(len(s) for s in log.signals)
        per[name] = best / n
        print(f"{name:11s} {best * 1e3:7.1f} ms for {n} selected messages: {per[name] * 1e6:6.2f} µs/message"
              f"  ({per[name] / per['json']:.1f}× JSON)")


if __name__ == "__main__":
    main()
