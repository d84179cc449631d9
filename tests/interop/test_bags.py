"""Our bags read by implementations nobody here wrote: rosbags (AnyReader) and mcap + mcap-ros2-support.

Both must decode every message of every topic, agree with each other message for message, and agree
with metadata.yaml. Run through `.ci/test`, which builds mountsim and sets MOUNTSIM_BIN.
"""

import math
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from live_node import PERIOD_NS, mountsim

REPO = Path(__file__).resolve().parents[2]
REFERENCE_BAG = REPO / "bags" / "b0_chirp_3s"


def run(*args: str) -> subprocess.CompletedProcess:
    done = subprocess.run([mountsim(), *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"mountsim {' '.join(args)} failed: {done.stderr}"
    return done


def record(tmp: Path, name: str, config: str, engine: str, seconds: float) -> Path:
    bag = tmp / name
    run("run", config, "--offline", "--engine", engine, "--duration", str(seconds), "--record", str(bag))
    return bag


def start_long_run(bag: Path, config: str, size: int) -> subprocess.Popen:
    """A 10-minute offline recording, returned once its bag has grown past `size` bytes."""
    child = subprocess.Popen(
        [mountsim(), "run", config, "--offline", "--duration", "600", "--record", str(bag)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    file = bag / f"{bag.name}_0.mcap"
    deadline = time.monotonic() + 120
    while not file.exists() or file.stat().st_size < size:
        assert time.monotonic() < deadline, "the run did not grow its bag"
        time.sleep(0.05)
    return child


def killed_and_recovered(tmp: Path) -> Path:
    bag = tmp / "killed"
    child = start_long_run(bag, "c1", 3_000_000)
    child.send_signal(signal.SIGKILL)
    child.wait()
    run("bag", "recover", str(bag), "--out", str(tmp / "recovered"))
    return tmp / "recovered"


def interrupted(tmp: Path) -> Path:
    bag = tmp / "interrupted"
    child = start_long_run(bag, "b0", 2_000_000)
    child.send_signal(signal.SIGINT)
    assert child.wait(timeout=60) == 0, child.stderr.read()
    return bag


@pytest.fixture(scope="session")
def bags(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("bags")
    return {
        "reference": REFERENCE_BAG,
        "b0_linear": record(tmp, "b0_linear", "b0", "linear", 2.0),
        "c1_rapier": record(tmp, "c1_rapier", "c1", "rapier", 1.0),
        "a1_rapier": record(tmp, "a1_rapier", "a1", "rapier", 0.5),
        "killed": killed_and_recovered(tmp),
        "interrupted": interrupted(tmp),
    }


def read_rosbags(bag: Path) -> list:
    out = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        assert reader.connections, "rosbags found no topics"
        for connection, log_time, raw in reader.messages():
            m = reader.deserialize(raw, connection.msgtype)
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            w = m.wrench
            values = (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z)
            out.append((connection.topic, connection.msgtype, log_time, stamp, m.header.frame_id, values))
    return out


def read_mcap(bag: Path) -> list:
    out = []
    files = sorted(bag.glob("*.mcap"))
    assert len(files) == 1
    with open(files[0], "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        for schema, channel, message, m in reader.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            w = m.wrench
            values = (w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z)
            out.append((channel.topic, schema.name, message.log_time, stamp, m.header.frame_id, values))
    return out


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


NAMES = ["reference", "b0_linear", "c1_rapier", "a1_rapier", "killed", "interrupted"]


@pytest.mark.parametrize("name", NAMES)
def test_both_readers_decode_every_message_and_agree(bags, name):
    bag = bags[name]
    a = read_rosbags(bag)
    b = read_mcap(bag)
    assert len(a) == len(b) > 0
    # rosbags yields in log-time order, mcap in file order; ours are one and the same.
    assert a == b


@pytest.mark.parametrize("name", NAMES)
def test_metadata_yaml_agrees_with_the_file(bags, name):
    bag = bags[name]
    info = metadata(bag)
    assert info["version"] == 5 and info["storage_identifier"] == "mcap"
    messages = read_mcap(bag)
    assert info["message_count"] == len(messages)
    counts = {}
    for topic, *_ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == counts
    log_times = [m[2] for m in messages]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(log_times)
    assert info["duration"]["nanoseconds"] == max(log_times) - min(log_times)
    assert info["relative_file_paths"] == [f.name for f in bag.glob("*.mcap")]
    for t in info["topics_with_message_count"]:
        assert t["topic_metadata"]["type"] == "geometry_msgs/msg/WrenchStamped"


@pytest.mark.parametrize("name", NAMES)
def test_stamps_are_evenly_spaced_and_values_finite(bags, name):
    messages = read_mcap(bags[name])
    by_frame = {}
    for topic, _, log_time, stamp, frame, values in messages:
        assert log_time == stamp
        assert all(math.isfinite(v) for v in values)
        by_frame.setdefault((topic, frame), []).append(stamp)
    frames = {frame for _, frame in by_frame}
    assert {"base", "drive_unit"} <= frames
    lengths = {len(s) for s in by_frame.values()}
    # Whole ticks for finished runs; a recovered crash may end mid-tick (by at most one message each).
    assert max(lengths) - min(lengths) <= (1 if name == "killed" else 0)
    for stamps in by_frame.values():
        steps = {b - a for a, b in zip(stamps, stamps[1:])}
        assert steps == {PERIOD_NS}, f"{name}: stamp steps {sorted(steps)[:5]}"


def test_the_reference_bag_is_small_and_names_its_model():
    size = sum(f.stat().st_size for f in REFERENCE_BAG.iterdir())
    assert size < 5_000_000
    with open(next(REFERENCE_BAG.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        records = {m.name: m.metadata for m in reader.iter_metadata()}
    assert records["mountsim"]["config_name"] == "b0"
    assert "drive_unit:" in records["mountsim"]["config"]


def test_mountsim_reads_back_what_the_readers_read(bags):
    info = run("bag", "info", str(bags["reference"])).stdout
    assert "messages:  60000" in info
    assert "config:    b0" in info


TONE_HZ = 437.0


def write_foreign_bag(path: Path, seconds: float = 2.0, gap_s: float = 0.0, sqlite3: bool = False) -> list:
    """A bag written by rosbags' rosbag2 writer (MCAP storage, metadata version 9, as Jazzy's
    `ros2 bag record` writes, or SQLite3 storage, Humble's default), on a topic and frame of its
    own: a 4 kHz load cell with a tone, paused for `gap_s` halfway. Returns the (stamp, frame,
    force z) it wrote."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = get_typestore(Stores.ROS2_JAZZY)
    W = store.types["geometry_msgs/msg/WrenchStamped"]
    H, T, V = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"], store.types["geometry_msgs/msg/Vector3"]
    Wr = store.types["geometry_msgs/msg/Wrench"]
    written = []
    storage = StoragePlugin.SQLITE3 if sqlite3 else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=storage) as writer:
        connection = writer.add_connection("/rig/load_cell", W.__msgtype__, typestore=store)
        start = 1_765_000_000_000_000_000
        count = int(seconds * 4000)
        for k in range(count):
            t = start + k * 250_000 + (int(gap_s * 1e9) if k >= count // 2 else 0)
            fz = 5.0 * math.sin(2 * math.pi * TONE_HZ * k / 4000.0)
            msg = W(H(T(t // 10**9, t % 10**9), "cell_a"), Wr(V(0.0, 0.0, fz), V(0.0, 0.0, 0.0)))
            writer.write(connection, t, store.serialize_cdr(msg, W.__msgtype__))
            written.append((t, "cell_a", fz))
    return written


def test_mountsim_analyses_a_bag_that_another_writer_recorded(tmp_path):
    bag = tmp_path / "foreign"
    write_foreign_bag(bag)
    info = run("bag", "info", str(bag)).stdout
    assert "/rig/load_cell" in info and "8000" in info, info
    import json

    out = run("fft", str(bag), "--output-topic", "/rig/load_cell", "--mount", "cell_a", "--output", "force.z",
              "--band", "100", "1000", "--nperseg", "2048", "--json").stdout
    peaks = [p["frequency_hz"] for p in json.loads(out)["peaks"]]
    assert any(abs(f - TONE_HZ) < 2.0 for f in peaks), peaks


def write_foreign_runup(path: Path, by_angle: bool = True, shaft_clock_ns: int = 0) -> None:
    """A run-up written by rosbags: a 4 kHz load cell (/rig/load_cell, frame cell_a) carrying a
    static 20 N and orders 6 (2 N) and 12 (0.5 N) of a shaft run up from 1200 to 4800 rpm in
    4 s, and the shaft as sensor_msgs/msg/JointState at 500 Hz on /motor/joint_states (joint
    `rotor`): its angle wrapped to ±π, as an encoder gives it, or only its speed. The shaft's
    stamps are `shaft_clock_ns` ahead of the load cell's (another clock)."""
    import numpy as np
    from rosbags.rosbag2 import Writer

    store = get_typestore(Stores.ROS2_JAZZY)
    W = store.types["geometry_msgs/msg/WrenchStamped"]
    J = store.types["sensor_msgs/msg/JointState"]
    H, T, V = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"], store.types["geometry_msgs/msg/Vector3"]
    Wr = store.types["geometry_msgs/msg/Wrench"]
    n0, n1, duration = 1200 / 60, 4800 / 60, 4.0
    revolutions = lambda t: n0 * t + (n1 - n0) * t * t / (2 * duration)
    speed = lambda t: n0 + (n1 - n0) * t / duration
    start = 1_765_000_000_000_000_000
    with Writer(path, version=9) as writer:
        cell = writer.add_connection("/rig/load_cell", W.__msgtype__, typestore=store)
        shaft = writer.add_connection("/motor/joint_states", J.__msgtype__, typestore=store)
        for k in range(int(duration * 4000)):
            t_ns = start + k * 250_000
            t = k / 4000.0
            theta = revolutions(t)
            fz = 20.0 + 2.0 * math.sin(2 * math.pi * 6 * theta) + 0.5 * math.sin(2 * math.pi * 12 * theta)
            msg = W(H(T(t_ns // 10**9, t_ns % 10**9), "cell_a"), Wr(V(0.0, 0.0, fz), V(0.0, 0.0, 0.0)))
            writer.write(cell, t_ns, store.serialize_cdr(msg, W.__msgtype__))
            if k % 8 == 0:
                angle = math.remainder(2 * math.pi * theta, 2 * math.pi)
                position = np.array([angle] if by_angle else [], dtype=np.float64)
                velocity = np.array([] if by_angle else [2 * math.pi * speed(t)], dtype=np.float64)
                s_ns = t_ns + shaft_clock_ns
                state = J(H(T(s_ns // 10**9, s_ns % 10**9), ""), ["rotor"], position, velocity,
                          np.array([], dtype=np.float64))
                writer.write(shaft, t_ns, store.serialize_cdr(state, J.__msgtype__))


@pytest.mark.parametrize("by_angle", [True, False], ids=["angle", "speed"])
def test_mountsim_cuts_the_orders_of_a_run_up_another_writer_recorded(tmp_path, by_angle):
    import json

    bag = tmp_path / "foreign_runup"
    write_foreign_runup(bag, by_angle)
    common = ["waterfall", str(bag), "--output-topic", "/rig/load_cell", "--mount", "cell_a",
              "--shaft-topic", "/motor/joint_states"]
    report = json.loads(run(*common, "--joint", "rotor", "--orders", "6,12", "--revolutions", "4",
                            "--resolution-hz", "8", "--json").stdout)
    assert report["input"] is None and report["modes_hz"] == []
    # The shaft's last message is 2 ms before the end of the 4 s ramp: 4798.2 rpm. From the
    # angle, the end speeds are one-sided differences (within 1 rpm).
    assert abs(report["speed_rpm"][0] - 1200) < 1.5 and abs(report["speed_rpm"][1] - 4798.2) < 1.5
    for order, amplitude in zip(report["orders"], [2.0, 0.5]):
        assert order["exact"] == [] and len(order["amplitude"]) > 50
        worst = max(abs(20 * math.log10(a / amplitude)) for a in order["amplitude"])
        assert worst < 0.1, f"order {order['order']}: {worst} dB from {amplitude}"
    # The waterfall's ridge in each segment is order 6 at that segment's speed (the sweep smears
    # its height over lines), and the static 20 N leaks into no line.
    fall = report["waterfall"]
    for segment, spectrum in enumerate(fall["amplitude"]):
        line = round(6 * fall["speed_rpm"][segment] / 60 / fall["resolution_hz"])
        ridge = max(range(len(spectrum)), key=lambda k: spectrum[k])
        assert abs(ridge - line) <= 2, (segment, ridge, line)
        assert spectrum[0] < 1e-6, spectrum[0]

    def refused(*args: str, expect: list) -> None:
        done = subprocess.run([mountsim(), *args], capture_output=True, text=True, timeout=120)
        assert done.returncode != 0, args
        for e in expect:
            assert e in done.stderr, done.stderr
        assert "panicked" not in done.stderr, done.stderr

    refused(*common, "--joint", "stator", "--orders", "6", expect=["/motor/joint_states message 0", "no joint `stator`"])
    refused(*common, expect=["--orders"])
    refused(*common[:6], "--orders", "6", expect=["no speed information"])
    refused(*common[:6], "--shaft-topic", "/rig/load_cell", "--orders", "6",
            expect=["/rig/load_cell message 0", "sensor_msgs/msg/JointState"])
    # A shaft on a clock 1e8 s away (#33: refused with an impossible --resolution-hz range).
    elsewhere = tmp_path / "shaft_elsewhere"
    write_foreign_runup(elsewhere, by_angle, shaft_clock_ns=10**17)
    refused("waterfall", str(elsewhere), *common[2:], "--orders", "6",
            expect=["do not overlap", "100000000"])


def test_a_sample_whose_stamp_pairs_with_nothing_is_reported_not_dropped_silently(tmp_path):
    """One flipped bit in one /mount/total_force stamp (#33: fft analysed 9 999 of 10 000 pairs,
    its peaks changed, exit 0): the copy rosbags writes with that damage is analysed with a
    warning naming the samples left out."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer

    source = record(tmp_path, "clean", "b0", "linear", 2.5)
    damaged = tmp_path / "flipped"
    store = get_typestore(Stores.ROS2_JAZZY)
    flipped = None
    with AnyReader([source], default_typestore=store) as reader, Writer(damaged, version=9) as writer:
        out = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store)
               for c in reader.connections}
        for connection, t, raw in reader.messages():
            if connection.topic == "/mount/total_force" and flipped is None and t > 1_000_000_000:
                msg = reader.deserialize(raw, connection.msgtype)
                msg.header.stamp.nanosec ^= 1 << 12
                flipped = msg.header.stamp.nanosec
                raw = store.serialize_cdr(msg, connection.msgtype)
            writer.write(out[connection.id], t, raw)
    assert flipped is not None
    done = subprocess.run([mountsim(), "fft", str(damaged), "--input", "torque.x", "--output", "force.z",
                           "--nperseg", "2048"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "1 input and 1 output samples had no sample of the same stamp" in done.stderr, done.stderr


def test_messages_logged_backwards_are_refused_by_name(tmp_path):
    """A load cell logged in reverse time order (#33: "the spectrum: need 0 ≤ F0 < F1", naming no
    bag and no cause)."""
    from rosbags.rosbag2 import Writer

    store = get_typestore(Stores.ROS2_JAZZY)
    W = store.types["geometry_msgs/msg/WrenchStamped"]
    H, T, V = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"], store.types["geometry_msgs/msg/Vector3"]
    Wr = store.types["geometry_msgs/msg/Wrench"]
    bag = tmp_path / "backwards"
    with Writer(bag, version=9) as writer:
        connection = writer.add_connection("/rig/load_cell", W.__msgtype__, typestore=store)
        start = 1_765_000_000_000_000_000
        for k in range(8000):
            t = start + k * 250_000
            msg = W(H(T(t // 10**9, t % 10**9), "cell_a"), Wr(V(0.0, 0.0, 1.0), V(0.0, 0.0, 0.0)))
            # Logged in reverse: the last stamp first.
            writer.write(connection, start + (8000 - k) * 250_000, store.serialize_cdr(msg, W.__msgtype__))
    done = subprocess.run([mountsim(), "fft", str(bag), "--output-topic", "/rig/load_cell", "--mount", "cell_a",
                           "--nperseg", "1024"], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and "panicked" not in done.stderr
    assert "not logged in time order" in done.stderr and "/rig/load_cell" in done.stderr, done.stderr
