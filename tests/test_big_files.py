"""Big files are streamed: ``filter``'s peak memory does not grow with the channels it does not select.

The log: 200 camera "images" of 1 MiB each on an unselected channel beside a small JSON telemetry
channel, chunked (mcap's Writer, 1 MiB chunks), zstd and uncompressed. ``filter -o out.mcap`` reads
it twice (signals, then the augmented copy, which streams every record through). Its peak RSS,
measured in a fresh process (``ru_maxrss`` of the child), must stay within a fixed allowance of the
peak of the same command on the same telemetry without the images -- far below the file's size.
What does stay in memory: one input chunk (compressed and decompressed) and one output chunk, so
the input's chunk size bounds the memory a file costs beyond the selected data.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import CompressionType

from .logs import mcap_writer, message_counts

T0 = 1_700_000_000_000_000_000
IMAGES = 200
IMAGE_BYTES = 1 << 20
SECONDS = 20
ALLOWANCE = 48 << 20  # a few chunks of 1 MiB in and out, their compressed forms, allocator slack


def write_log(path: Path, *, images: int, compression: CompressionType) -> Path:
    rng = np.random.default_rng(0)
    with mcap_writer(path, library="big-file-test", compression=compression, chunk_size=1 << 20) as w:
        sid = w.register_schema("Telemetry", "jsonschema", b'{"type": "object"}')
        tel = w.register_channel("/telemetry", "json", sid)
        cam = w.register_channel("/camera", "raw", 0)
        n_tel = SECONDS * 100
        every = n_tel // images if images else 0
        for k in range(n_tel):
            t = T0 + k * 10_000_000
            w.add_message(tel, t, json.dumps({"roll": float(np.sin(k / 50)), "k": k}).encode(), t, k)
            if images and k % every == 0:
                w.add_message(cam, t + 1, rng.bytes(IMAGE_BYTES), t + 1, k // every)
    return path


PEAK = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)  # Linux: KiB
"""


def peak_rss(*args: str) -> int:
    """Peak RSS, bytes, of ``mcs-replay ARGS`` run in a fresh process of its own."""
    proc = subprocess.run([sys.executable, "-c", PEAK, sys.executable, "-m", "mcs_replay", *args],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return int(proc.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss units are Linux's")
@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.NONE], ids=["zstd", "none"])
def test_filter_memory_does_not_grow_with_unselected_channels(tmp_path: Path, compression) -> None:
    # the baseline holds two images: past the size where the reader frames chunks with its compiled loop,
    # so both runs pay numba's fixed cost (~115 MiB of LLVM) and the difference is what the images add
    small = write_log(tmp_path / "small.mcap", images=2, compression=compression)
    big = write_log(tmp_path / "big.mcap", images=IMAGES, compression=compression)
    size = big.stat().st_size
    if compression is CompressionType.NONE:
        assert size > IMAGES * IMAGE_BYTES
    args = ("-s", "roll=/telemetry.roll", "-f", "mcs", "-f", "fd", "-q")
    base = peak_rss("filter", str(small), *args, "-o", str(tmp_path / "small_out.mcap"))
    peak = peak_rss("filter", str(big), *args, "-o", str(tmp_path / "big_out.mcap"))
    selected = SECONDS * 100 * 16  # the selected samples: an int64 time and a float64 value each
    bound = base + 8 * selected + ALLOWANCE
    assert peak <= bound, (f"peak RSS {peak / 2**20:.0f} MiB on a {size / 2**20:.0f} MiB file; "
                           f"{base / 2**20:.0f} MiB with 2 images; bound {bound / 2**20:.0f} MiB")
    assert peak - base < size / 4
    # the copy streamed every record through: every image is in the output
    counts = message_counts(tmp_path / "big_out.mcap")
    assert counts["/camera"] == IMAGES and counts["/telemetry"] == SECONDS * 100
