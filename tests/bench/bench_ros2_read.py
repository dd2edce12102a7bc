"""Benchmark: reading selected fields of ROS 2 (CDR) messages, per message.

Run: ``python tests/bench/bench_ros2_read.py [N]`` (default N = 200,000 messages). Prints figures
measured side by side in one run (best of three); asserts nothing about time.

The log: the bundled ROS 2 joystick session's ``/joy`` (sensor_msgs/msg/Joy) and ``/pose``
(geometry_msgs/msg/PoseStamped) messages, repeated (times shifted) to N messages, zstd chunks.
``read_signals`` of ``/joy.axes[0]`` and ``roll(/pose.pose.orientation)`` (every message selected):

- the general path: every message decoded by mcap-ros2-support's pure-Python decoder, then walked;
- the compiled field reader (the default; :func:`mcs_replay.io.decode.cdr_field_reader`), the
  messages of a chunk read together (:func:`mcs_replay.io.decode.cdr_bulk_values`): the selected
  fields read in place, the same values bit for bit (checked here too).

For the choice, the decoders that were candidates, on the same messages (decode + attribute walk
only, no reader around them): mcap-ros2-support, mcap-ros2-support-fast and rosbags' CDR
deserializer, when installed. Target: <= 3 us per message through ``read_signals``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import _timing
import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from mcs_replay.io import mcap_reader
from mcs_replay.io.readers import read_signals
from mcs_replay.signals import parse_signal_spec

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "joystick_session_ros2.mcap"
SELECTORS = ["/joy.axes[0]", "roll(/pose.pose.orientation)"]


def write_log(path: Path, n: int) -> dict[str, tuple[object, list[bytes]]]:
    """The sample's messages repeated to ``n``; returns per topic (schema, datas) of the sample."""
    with SAMPLE.open("rb") as f:
        reader = make_reader(f)
        msgs = [(s, c, m) for s, c, m in reader.iter_messages()]
    span = msgs[-1][2].log_time - msgs[0][2].log_time + 10_000_000
    per: dict[str, tuple[object, list[bytes]]] = {}
    with path.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ids: dict[int, int] = {}
        for s, c, _m in msgs:
            if c.id not in ids:
                sid = w.register_schema(s.name, s.encoding, s.data)
                ids[c.id] = w.register_channel(c.topic, c.message_encoding, sid)
                per[c.topic] = (s, [])
        k = 0
        while k < n:
            rep, (_s, c, m) = divmod(k, len(msgs))[0], msgs[k % len(msgs)]
            t = m.log_time + rep * span
            w.add_message(ids[c.id], log_time=t, data=m.data, publish_time=t, sequence=k)
            if rep == 0:
                per[c.topic][1].append(m.data)
            k += 1
        w.finish()
    return per


def read(path: Path, fast: bool) -> tuple[float, list]:
    mcap_reader._FAST_CDR = fast
    specs = [parse_signal_spec(s) for s in SELECTORS]
    out: list = []

    def once() -> None:
        out[:] = list(read_signals(path, specs).signals)

    try:
        return _timing.best_of(once), out
    finally:
        mcap_reader._FAST_CDR = True


def decoders(per: dict[str, tuple[object, list[bytes]]]) -> None:
    walks = {"/joy": lambda m: m.axes[0], "/pose": lambda m: m.pose.orientation.w}
    n = sum(len(d) for _s, d in per.values())
    factories = []
    from mcap_ros2.decoder import DecoderFactory as General

    factories.append(("mcap-ros2-support", lambda s: General().decoder_for("cdr", s)))
    try:
        from mcap_ros2_support_fast.decoder import DecoderFactory as Fast

        factories.append(("mcap-ros2-support-fast", lambda s: Fast().decoder_for("cdr", s)))
    except ImportError:
        print("  mcap-ros2-support-fast: not installed - skipped")
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        def rosbags_decoder(s):  # the concatenated definitions, registered in an empty store
            store = get_typestore(Stores.EMPTY)
            parts = s.data.decode().split("=" * 80 + "\n")
            types = dict(get_types_from_msg(parts[0], s.name))
            for p in parts[1:]:
                head, _, body = p.partition("\n")
                name = head.replace("MSG: ", "").strip()
                name = name if "/msg/" in name else name.replace("/", "/msg/")
                types.update(get_types_from_msg(body, name))
            store.register(types)
            return lambda data: store.deserialize_cdr(data, s.name)

        factories.append(("rosbags", rosbags_decoder))
    except ImportError:
        print("  rosbags: not installed - skipped")
    from mcs_replay.io.decode import cdr_field_reader

    def compiled(s):
        path = {"sensor_msgs/msg/Joy": [("axes", 0)], "geometry_msgs/msg/PoseStamped":
                [("pose", "orientation", "w")]}[s.name]
        reader = cdr_field_reader(s.name, s.data.decode(), path)
        return lambda data: reader(data, 0, len(data))

    for name, make in factories:
        decs = {topic: make(s) for topic, (s, _d) in per.items()}

        def run(decs=decs) -> None:
            for topic, (_s, datas) in per.items():
                dec, walk = decs[topic], walks[topic]
                for d in datas:
                    walk(dec(d))

        t = _timing.best_of(run)
        print(f"  {name + ':':25s} {t / n * 1e6:6.2f} us/message (decode + walk)")
    decs = {topic: compiled(s) for topic, (s, _d) in per.items()}

    def run_compiled() -> None:
        for topic, (_s, datas) in per.items():
            dec = decs[topic]
            for d in datas:
                dec(d)

    t = _timing.best_of(run_compiled)
    print(f"  {'compiled field reader:':25s} {t / n * 1e6:6.2f} us/message (the selected field only)")


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "ros2.mcap"
        per = write_log(log, n)
        print(f"1. read_signals of {', '.join(SELECTORS)} from {n} ROS 2 messages")
        t_gen, general = read(log, False)
        t_fast, fast = read(log, True)
        m = sum(len(s) for s in fast)
        same = all(np.array_equal(a.t_ns, b.t_ns) and np.array_equal(a.values.view(np.uint64),
                                                                      b.values.view(np.uint64))
                   for a, b in zip(general, fast, strict=True))
        print(f"  general decoder:       {t_gen:6.3f} s  {t_gen / m * 1e6:6.2f} us/message")
        per_msg = t_fast / m * 1e6
        print(f"  compiled field reader: {t_fast:6.3f} s  {per_msg:6.2f} us/message  -> "
              f"{t_gen / t_fast:.1f}x faster  [target <= 3 us: {'ok' if per_msg <= 3 else 'MISSED'}]; "
              f"same values, bit for bit: {same}")
        print("2. the decoders alone, on the sample's 9000 messages")
        decoders(per)



if __name__ == "__main__":
    main()
