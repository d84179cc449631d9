"""Bags from Python: any bag `fft` reads, the same spectra as `mountsim fft`, damaged bags."""

import csv
import math

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

import mountsim


def test_fft_equals_the_cli_to_1e_12(cli, tmp_path):
    bag = tmp_path / "bag"
    cli("run", "b0", "--offline", "--engine", "linear", "--duration", "3", "--record", bag)
    out = tmp_path / "fft.csv"
    cli("fft", bag, "--input", "torque.x", "--output", "force.z", "--mount", "mount_2",
        "--nperseg", "2048", "--csv", out)
    with open(out) as f:
        rows = list(csv.DictReader(f))
    table = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    s = mountsim.fft(bag, output="force.z", input="torque.x", mount="mount_2", nperseg=2048)
    assert s.rate_hz == 4000 and s.samples == 12000
    at = np.searchsorted(s.frequency_hz, table["frequency_hz"])
    np.testing.assert_array_equal(s.frequency_hz[at], table["frequency_hz"])
    np.testing.assert_allclose(np.abs(s.h1[at]), table["magnitude"], rtol=1e-12)
    np.testing.assert_allclose(s.coherence[at], table["coherence"], rtol=1e-12)
    alone = mountsim.fft(bag, output="force.z")
    assert alone.h1 is None and alone.coherence is None and (alone.psd >= 0).all()


def write_foreign_bag(path, frames=("cell_a", "cell_b"), seconds=0.5):
    """A bag of rosbags' own writer: WrenchStamped of two load cells on a topic of its own."""
    store = get_typestore(Stores.ROS2_JAZZY)
    W, H, T = (store.types[n] for n in ("geometry_msgs/msg/WrenchStamped",
                                         "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    V, Wr = store.types["geometry_msgs/msg/Vector3"], store.types["geometry_msgs/msg/Wrench"]
    values = {}
    with Writer(path, version=9) as writer:
        cells = writer.add_connection("/rig/load_cell", W.__msgtype__, typestore=store)
        start = 1_765_000_000_000_000_000
        for k in range(int(seconds * 4000)):
            t = start + k * 250_000
            for i, frame in enumerate(frames):
                fz = (i + 1) * math.sin(2 * math.pi * 120 * k / 4000)
                msg = W(H(T(t // 10**9, t % 10**9), frame), Wr(V(0.0, 0.0, fz), V(0.1, 0.0, 0.0)))
                writer.write(cells, t, store.serialize_cdr(msg, W.__msgtype__))
                values.setdefault(frame, []).append((t, fz))
    return values


def test_a_bag_written_elsewhere_is_read_by_topic_and_frame(tmp_path):
    written = write_foreign_bag(tmp_path / "foreign")
    recording = mountsim.read_bag(tmp_path / "foreign")
    assert recording.force is None and recording.model is None
    for frame, rows in written.items():
        series = recording.series[("/rig/load_cell", frame)]
        np.testing.assert_array_equal(series.stamp_ns, [t for t, _ in rows])
        np.testing.assert_array_equal(series.wrench[:, 2], [fz for _, fz in rows])
        assert (series.wrench[:, 3] == 0.1).all()
    spectrum = mountsim.fft(tmp_path / "foreign", output="force.z", mount="cell_b",
                            output_topic="/rig/load_cell", nperseg=400)
    assert spectrum.frequency_hz[np.argmax(spectrum.psd)] == pytest.approx(120, abs=10)


def test_a_truncated_bag_is_refused_then_read_as_far_as_it_is_intact(tmp_path):
    bag = tmp_path / "bag"
    mountsim.run("b0", duration=2.0, engine="linear", record=bag)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(mountsim.BagError, match=mcap.name):
        mountsim.read_bag(bag)
    with pytest.warns(UserWarning, match="without a footer"):
        partial = mountsim.read_bag(bag, skip_damaged=True)
    assert 0 < len(partial) < 8000
    full = mountsim.run("b0", duration=2.0, engine="linear")
    n = len(partial)
    assert np.array_equal(partial.force, full.force[:n])


def test_a_humble_sqlite3_bag_reads_as_its_mcap_original(tmp_path):
    """rosbags rewrites our bag into SQLite3 storage, as Humble records it: the same arrays."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin

    source = tmp_path / "mcap"
    run = mountsim.run("b0", duration=0.2, engine="linear", record=source)
    target = tmp_path / "db3"
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([source], default_typestore=store) as reader, \
            Writer(target, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connections = {c.topic: writer.add_connection(c.topic, c.msgtype, typestore=store)
                       for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            writer.write(connections[connection.topic], timestamp, raw)
    recording = mountsim.read_bag(target)
    assert recording.mounts == run.mounts  # in order of appearance, as the configuration has them
    assert np.array_equal(recording.force, run.force)
    assert np.array_equal(recording.total, run.total)
