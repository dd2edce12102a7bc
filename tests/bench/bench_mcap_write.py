"""Benchmark: writing the added channels of an augmented MCAP, and ``replay``'s marginal speed with outputs.

Run: ``python tests/bench/bench_mcap_write.py [MINUTES]`` (default 10). Prints figures measured side by
side in one run (best of a few repeats; the machines are shared and noisy); asserts nothing about time.

1. ``replay`` of a MINUTES-long, 200 Hz helicopter CSV (2 runs) with ``-o OUT.mcap --rrd OUT.rrd``;
   its added channels (8 channels, one message per tick each) are read back into arrays and written
   again through :func:`~mcs_replay.io.mcap_writer.write_augmented_mcap`, the message-by-message path
   (``bulk=False``, the plain reference) against the bulk path (the default), per message written
   (target <= 0.5 us). Both files must be the same bytes.
2. What the payloads alone cost, per message, for the choice of encoding: the JSON text (Arrow's
   shortest round-trip cast, each run of equal values once, and the join), a binary encoding (every
   field a little-endian float64, as a ROS 2 CDR or a packed struct would hold it: numpy only), and
   foxglove-sdk's Rust MCAP writer (``Channel.log`` of ready payloads, one Python call a message)
   when it is installed.
3. ``replay`` whole process on the 1-minute and the MINUTES-long log; the marginal speed
   (MINUTES - 1) min / (wall(MINUTES) - wall(1 min)), so start-up cancels (target >= 500x real time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _timing
import numpy as np

from mcs_replay.io.mcap_writer import AddedChannel, write_augmented_mcap

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RATE = 200.0


def write_csv(path: Path, minutes: float) -> None:
    """A helicopter log like samples/helicopter_telemetry.csv: held setpoint steps, a noisy angle."""
    n = int(minutes * 60 * RATE)
    rng = np.random.default_rng(0)
    t = np.arange(n) / RATE
    sp = np.repeat(rng.uniform(0.2, 0.6, n // 490 + 1), 490)[:n]
    angle = sp + rng.normal(0, 0.01, n)
    with path.open("w") as f:
        f.write("t,setpoint,angle,u\n")
        f.writelines(f"{a:.3f},{b:.6g},{c:.10g},1\n" for a, b, c in zip(t, sp, angle, strict=True))


def replay(csv: Path, out: Path) -> float:
    """Wall time, s, of one ``replay`` process writing ``out``.mcap and ``out``.rrd."""
    cmd = [sys.executable, "-m", "mcs_replay", "replay", str(csv), "-s", "setpoint", "-m", "angle",
           "--plant", "helicopter", "-o", str(out.with_suffix(".mcap")),
           "--rrd", str(out.with_suffix(".rrd")), "-q"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def added_channels(path: Path) -> list[AddedChannel]:
    """The ``/mcs_replay/...`` channels of an augmented MCAP, back as arrays."""
    from mcap.reader import make_reader

    cols: dict[int, dict] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            if not ch.topic.startswith("/mcs_replay/"):
                continue
            c = cols.setdefault(ch.id, {"t": [], "rows": []})
            c["t"].append(m.log_time)
            c["rows"].append(json.loads(m.data))
    out = []
    for cid, c in cols.items():
        ch = summary.channels[cid]
        schema = summary.schemas[ch.schema_id]
        fields = tuple(c["rows"][0])
        arrays = tuple(np.array([np.nan if r[k] is None else r[k] for r in c["rows"]], dtype=np.float64)
                       for k in fields)
        out.append(AddedChannel(ch.topic, schema.name, schema.data, np.array(c["t"], dtype=np.int64), fields,
                                arrays, dict(ch.metadata), nullable=True))
    return out


def payload_costs(channels: list[AddedChannel], d: Path) -> None:
    import pyarrow as pa
    import pyarrow.compute as pc

    from mcs_replay.io.mcap_writer import _arrow_text, _run_text

    n_msgs = sum(c.t_ns.shape[0] for c in channels)

    def json_text(run: bool) -> None:
        fmt = _run_text if run else _arrow_text
        for c in channels:
            texts = [fmt(pa, pc, a, True) for a in c.arrays]
            pieces: list = []
            for i, (k, tx) in enumerate(zip(c.fields, texts, strict=True)):
                pieces += [("{" if i == 0 else ",") + json.dumps(k) + ":", tx]
            pc.binary_join_element_wise(*pieces, "}", "")

    def binary() -> None:
        for c in channels:
            rec = np.empty((c.t_ns.shape[0], len(c.arrays)), dtype="<f8")
            for i, a in enumerate(c.arrays):
                rec[:, i] = a
            rec.view(np.uint8).reshape(c.t_ns.shape[0], -1)

    t_plain = _timing.best_of(lambda: json_text(False))
    t_run = _timing.best_of(lambda: json_text(True))
    t_bin = _timing.best_of(binary)
    print(f"  JSON payloads, every value formatted:     {t_plain / n_msgs * 1e6:6.3f} us/message")
    print(f"  JSON payloads, each run of values once:   {t_run / n_msgs * 1e6:6.3f} us/message "
          "(the bulk path)")
    print(f"  binary payloads (float64 fields, numpy):  {t_bin / n_msgs * 1e6:6.3f} us/message")
    try:
        import foxglove
    except ImportError:
        print("  foxglove-sdk: not installed (pip install foxglove-sdk) - skipped")
        return
    payloads = []
    for c in channels:
        texts = [_run_text(pa, pc, a, True) for a in c.arrays]
        pieces = []
        for i, (k, tx) in enumerate(zip(c.fields, texts, strict=True)):
            pieces += [("{" if i == 0 else ",") + json.dumps(k) + ":", tx]
        payloads.append((c, pc.cast(pc.binary_join_element_wise(*pieces, "}", ""), pa.binary()).to_pylist()))

    def sdk() -> None:
        ctx = foxglove.Context()
        with foxglove.open_mcap(d / "sdk.mcap", allow_overwrite=True, context=ctx):
            for c, data in payloads:
                log = foxglove.Channel(c.topic, message_encoding="json", context=ctx).log
                for t, p in zip(c.t_ns.tolist(), data, strict=True):
                    log(p, log_time=t)

    t_sdk = _timing.best_of(sdk, repeat=2)
    print(f"  foxglove-sdk {foxglove_version()}, log() of ready payloads: {t_sdk / n_msgs * 1e6:6.3f} "
          "us/message (its own ids and order: cannot pass the input's records through)")


def foxglove_version() -> str:
    from importlib.metadata import version

    return version("foxglove-sdk")


def main() -> None:
    minutes = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        long_csv, short_csv = d / "long.csv", d / "short.csv"
        write_csv(long_csv, minutes)
        write_csv(short_csv, 1.0)
        replay(short_csv, d / "warm")  # numba cache, OS file cache

        print(f"1. the added channels of replay on a {minutes:g}-min helicopter log")
        replay(long_csv, d / "long")
        channels = added_channels(d / "long.mcap")
        n_msgs = sum(c.t_ns.shape[0] for c in channels)
        print(f"  {len(channels)} channels, {n_msgs} messages")
        outs = {}

        def write(bulk: bool) -> None:
            outs[bulk] = d / f"w{int(bulk)}.mcap"
            write_augmented_mcap(outs[bulk], channels, input_path=None, command_line=["bench"], version="0",
                                 bulk=bulk)

        write(True)  # imports
        t_old = _timing.best_of(lambda: write(False), repeat=2)
        t_new = _timing.best_of(lambda: write(True), repeat=3)
        same = outs[False].read_bytes() == outs[True].read_bytes()
        per = t_new / n_msgs * 1e6
        print(f"  message by message (reference): {t_old:6.3f} s  {t_old / n_msgs * 1e6:6.3f} us/message")
        print(f"  bulk path:                      {t_new:6.3f} s  {per:6.3f} us/message  -> "
              f"{t_old / t_new:.1f}x faster  [target <= 0.5 us: {'ok' if per <= 0.5 else 'MISSED'}]; "
              f"same bytes: {same}")

        print("2. payloads alone, per message")
        payload_costs(channels, d)

        print("3. replay -o OUT.mcap --rrd OUT.rrd, whole process (best of 3, alternating)")
        longs, shorts = [], []
        for _ in range(3):
            shorts.append(replay(short_csv, d / "short"))
            longs.append(replay(long_csv, d / "long"))
        t_long, t_short = min(longs), min(shorts)
        marginal = (minutes - 1.0) * 60 / (t_long - t_short)
        print(f"  1 min: {t_short:.2f} s   {minutes:g} min: {t_long:.2f} s "
              f"({minutes * 60 / t_long:.0f}x real time whole process)")
        print(f"  marginal: {(minutes - 1) * 60:.0f} s of log in {t_long - t_short:.2f} s -> "
              f"{marginal:.0f}x real time  [target >= 500x: {'ok' if marginal >= 500 else 'MISSED'}]")


if __name__ == "__main__":
    main()
