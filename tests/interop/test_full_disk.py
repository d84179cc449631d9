"""A disk that fills during a recording leaves a bag that rosbags reads, not one that needs repair.

The bag's file system is a small tmpfs, filled by another writer once the bag has grown: the
recording must end there, close the bag in the space it reserved, say how many messages and
seconds it holds and why it ended, and leave whole ticks, every one of them readable by rosbags
and agreeing with metadata.yaml. Mounting a tmpfs needs root: elsewhere these tests are skipped,
loudly, and under CI=true that is a failure. (The live node's case is in test_dds.py, inside the
DDS tests' network namespace.)
"""

import os
import re
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from live_node import PERIOD_NS, mountsim


def small_tmpfs(path: Path, size: str) -> Path:
    if os.geteuid() != 0:
        if os.environ.get("CI") == "true":
            pytest.fail("the full-disk tests need root (to mount a tmpfs) under CI")
        print("\n*** SKIPPED: the full-disk tests need root to mount a tmpfs ***")
        pytest.skip("needs root to mount a tmpfs")
    path.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], check=True)
    return path


@pytest.fixture
def tmpfs(tmp_path):
    mounted = []

    def mount(size: str) -> Path:
        mounted.append(small_tmpfs(tmp_path / f"fs{len(mounted)}", size))
        return mounted[-1]

    yield mount
    for m in mounted:
        subprocess.run(["umount", str(m)], check=False)


def fill_once_grown(base: Path, pattern: str, size: int, filler: Path, timeout: float = 120.0) -> threading.Thread:
    """Another writer: once the first file under `base` matching `pattern` holds `size` bytes,
    it writes zeros to `filler` until the file system is full."""
    def run():
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            found = sorted(base.glob(pattern)) if base.exists() else []
            if found and found[0].stat().st_size >= size:
                break
            time.sleep(0.02)
        try:
            with open(filler, "wb") as f:
                while True:
                    f.write(b"\0" * (1 << 20))
                    f.flush()
        except OSError:
            pass

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def assert_readable_whole_ticks(bag: Path, per_tick: int | None, message: str) -> int:
    """rosbags reads every message; they are whole, consecutive ticks from the first on; the
    counts agree with metadata.yaml and with what the run said. Returns the ticks."""
    said = re.search(r"readable, with (\d+) messages over ([0-9.]+) s", message)
    assert said, message
    stamps = Counter()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, log_time, raw in reader.messages():
            m = reader.deserialize(raw, connection.msgtype)
            assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == log_time
            stamps[log_time] += 1
    total = sum(stamps.values())
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert total == info["message_count"] == int(said.group(1)) > 0, (total, info["message_count"], message)
    per_tick = per_tick or stamps[min(stamps)]
    assert set(stamps.values()) == {per_tick}, "the bag ends with a partial tick"
    ordered = sorted(stamps)
    assert {b - a for a, b in zip(ordered, ordered[1:])} == {PERIOD_NS}, "a tick is missing"
    assert abs((ordered[-1] - ordered[0]) * 1e-9 - float(said.group(2))) < 1e-3
    leftovers = [p.name for p in bag.iterdir() if p.name not in ("metadata.yaml", f"{bag.name}_0.mcap")]
    assert not leftovers, leftovers
    return len(ordered)


def test_an_offline_run_whose_disk_fills_leaves_a_readable_bag(tmpfs):
    fs = tmpfs("40m")
    bag = fs / "bag"
    fill_once_grown(fs, "bag/bag_0.mcap", 3_000_000, fs / "filler")
    done = subprocess.run([mountsim(), "run", "b0", "--offline", "--duration", "30", "--record", str(bag)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "No space left on device" in done.stderr and "ended early" in done.stderr, done.stderr
    assert "panicked" not in done.stderr
    ticks = assert_readable_whole_ticks(bag, 5, done.stderr)
    assert ticks > 10_000, ticks
    info = subprocess.run([mountsim(), "bag", "info", str(bag)], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stderr


def test_a_paper_run_whose_disk_fills_leaves_a_readable_bag_and_names_the_model(tmpfs):
    fs = tmpfs("12m")
    out = fs / "paper"
    fill_once_grown(out, "bags/*/*_0.mcap", 1_000_000, fs / "filler")
    done = subprocess.run([mountsim(), "paper", "--out", str(out), "--engine", "linear", "--chirp-seconds", "4"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode != 0, (done.stdout, done.stderr)
    assert "ended early" in done.stderr and "No space left on device" in done.stderr, done.stderr
    bags = [b for b in (out / "bags").iterdir() if b.is_dir()]
    assert len(bags) == 1, bags
    assert bags[0].name in done.stderr, done.stderr
    assert_readable_whole_ticks(bags[0], None, done.stderr)
