"""rosbag2 SQLite3 bags (Humble's default storage) written by rosbags, read by mountsim.

Each bag is one of mountsim's own recordings rewritten message for message, byte for byte, by
rosbags' SQLite3 writer (metadata version 8 or 9, as Iron and Jazzy write), or turned into Humble's
layout (metadata version 5: `topics` without `type_description_hash`, no other tables) with
Python's own sqlite3. mountsim must read every message and stamp (`bag recover` copies what it
reads into MCAP, which the mcap library then reads back), analyse them exactly as it analyses the
MCAP original, and refuse a damaged database by its file name. Run through `.ci/test`.
"""

import hashlib
import shutil
import sqlite3
import subprocess
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from live_node import mountsim
from test_bags import REFERENCE_BAG, run

OTHER_TOPIC = "/diagnostics_text"


def raw_messages(bag: Path) -> list:
    """(topic, type, log time, CDR bytes) of every message, in log-time order, read by rosbags."""
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        return [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages()]


def rewrite_as_sqlite3(source: Path, target: Path, version: int = 9, other_topic: bool = True,
                       messages: list | None = None) -> list:
    """`source`'s messages (or `messages`) written by rosbags into a new SQLite3 bag, with a topic
    of another type (std_msgs/msg/String) interleaved when asked. Returns what was written."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    messages = raw_messages(source) if messages is None else messages
    written = []
    with Writer(target, version=version, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connections = {}
        text = None
        if other_topic:
            String = store.types["std_msgs/msg/String"]
            text = writer.add_connection(OTHER_TOPIC, String.__msgtype__, typestore=store)
        for k, (topic, msgtype, t, data) in enumerate(messages):
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], t, data)
            written.append((topic, msgtype, t, data))
            if text is not None and k % 1000 == 0:
                note = store.serialize_cdr(String(f"note {k}"), String.__msgtype__)
                writer.write(text, t, note)
                written.append((OTHER_TOPIC, String.__msgtype__, t, bytes(note)))
    return written


def to_humble_layout(bag: Path) -> None:
    """Humble's storage and metadata.yaml (version 5): only `topics` (no type_description_hash)
    and `messages`, as rosbag2_storage_sqlite3 on Humble creates them."""
    for db3 in bag.glob("*.db3"):
        db = sqlite3.connect(db3)
        db.executescript("""
            CREATE TABLE topics_humble(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                                       serialization_format TEXT NOT NULL,
                                       offered_qos_profiles TEXT NOT NULL);
            INSERT INTO topics_humble SELECT id, name, type, serialization_format, offered_qos_profiles
                FROM topics;
            DROP TABLE topics;
            ALTER TABLE topics_humble RENAME TO topics;
            DROP TABLE schema; DROP TABLE metadata; DROP TABLE message_definitions;
            VACUUM;
        """)
        db.close()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["version"] = 5
    for key in ("custom_data", "ros_distro"):
        info.pop(key, None)
    for t in info["topics_with_message_count"]:
        t["topic_metadata"].pop("type_description_hash", None)
        qos = t["topic_metadata"].get("offered_qos_profiles")
        if isinstance(qos, list):
            t["topic_metadata"]["offered_qos_profiles"] = yaml.safe_dump(qos)
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))


def read_back_through_recover(bag: Path, out: Path) -> list:
    """What mountsim reads from `bag`, as `bag recover` copies it into MCAP, read by the mcap
    library (every CRC checked): (topic, type, log time, bytes), in log-time order."""
    run("bag", "recover", str(bag), "--out", str(out))
    got = []
    for f in sorted(out.glob("*.mcap")):
        with open(f, "rb") as stream:
            reader = make_reader(stream, validate_crcs=True)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                got.append((channel.topic, schema.name, message.log_time, bytes(message.data)))
    return sorted(got, key=lambda m: m[2])


def in_time_order(messages: list) -> list:
    return sorted(messages, key=lambda m: m[2])


@pytest.fixture(scope="module")
def recorded() -> Path:
    """A mountsim recording with all three of its topics."""
    return REFERENCE_BAG


@pytest.mark.parametrize("version", [9, 8, 5])
def test_every_message_and_stamp_of_a_sqlite3_bag_is_read(recorded, tmp_path, version):
    bag = tmp_path / f"v{version}"
    written = rewrite_as_sqlite3(recorded, bag, version=9 if version == 5 else version)
    if version == 5:
        to_humble_layout(bag)
    assert sorted(bag.glob("*.db3")), list(bag.iterdir())
    assert in_time_order(read_back_through_recover(bag, tmp_path / "back")) == in_time_order(written)
    info = run("bag", "info", str(bag)).stdout
    assert f"messages:  {len(written)}" in info, info
    assert "/mount/force             geometry_msgs/msg/WrenchStamped           36000       3" in info, info
    assert OTHER_TOPIC in info and "std_msgs/msg/String" in info, info


def test_a_sqlite3_bag_is_analysed_exactly_as_its_mcap_original(recorded, tmp_path):
    bag = tmp_path / "humble"
    rewrite_as_sqlite3(recorded, bag, version=9)
    to_humble_layout(bag)
    args = ["--input", "torque.x", "--output", "force.z", "--nperseg", "4096", "--band", "100", "1000"]
    run("fft", str(recorded), *args, "--csv", str(tmp_path / "mcap.csv"))
    run("fft", str(bag), *args, "--csv", str(tmp_path / "sqlite.csv"))
    expected = (tmp_path / "mcap.csv").read_text()
    assert len(expected.splitlines()) > 900  # every line of 100-1000 Hz at 0.98 Hz
    assert (tmp_path / "sqlite.csv").read_text() == expected


def test_a_split_sqlite3_bag_is_read_file_after_file(recorded, tmp_path):
    """Two .db3 files of one bag (as `ros2 bag record --max-bag-duration` splits), metadata.yaml
    listing both: every message of both, in order."""
    messages = raw_messages(recorded)
    half = len(messages) // 2
    parts = []
    for k, chunk in enumerate((messages[:half], messages[half:])):
        part = tmp_path / f"part{k}"
        parts.append((part, rewrite_as_sqlite3(recorded, part, other_topic=False, messages=chunk)))
    bag = tmp_path / "split"
    bag.mkdir()
    files, infos = [], []
    for k, (part, _) in enumerate(parts):
        name = f"split_{k}.db3"
        shutil.copy(next(part.glob("*.db3")), bag / name)
        info = yaml.safe_load((part / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        for f in info["files"]:
            f["path"] = name
        files.extend(info["files"])
        infos.append(info)
    merged = infos[0]
    merged["relative_file_paths"] = [f["path"] for f in files]
    merged["files"] = files
    merged["message_count"] = sum(i["message_count"] for i in infos)
    merged["duration"]["nanoseconds"] = (infos[1]["starting_time"]["nanoseconds_since_epoch"]
                                         + infos[1]["duration"]["nanoseconds"]
                                         - merged["starting_time"]["nanoseconds_since_epoch"])
    for t, u in zip(merged["topics_with_message_count"], infos[1]["topics_with_message_count"]):
        t["message_count"] += u["message_count"]
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": merged}))
    assert [len(raw_messages(bag))] == [len(messages)], "rosbags must read the split bag too"
    back = read_back_through_recover(bag, tmp_path / "back")
    assert len(list((tmp_path / "back").glob("*.mcap"))) == 2
    assert back == in_time_order(parts[0][1] + parts[1][1])
    info = run("bag", "info", str(bag)).stdout
    assert "messages:  60000" in info and "split_1.db3" in info, info


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def damaged_bag(recorded: Path, tmp_path: Path) -> tuple[Path, Path, list]:
    """A SQLite3 bag one of whose pages in the middle of the messages is overwritten."""
    bag = tmp_path / "damaged"
    written = rewrite_as_sqlite3(recorded, bag)
    db3 = next(bag.glob("*.db3"))
    data = bytearray(db3.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    middle = (len(data) // page // 2) * page
    data[middle:middle + page] = b"\xa5" * page
    db3.write_bytes(bytes(data))
    return bag, db3, written


def test_a_damaged_sqlite3_bag_is_refused_by_name_and_recovered_without_touching_it(recorded, tmp_path):
    bag, db3, written = damaged_bag(recorded, tmp_path)
    before = sha256(db3)
    for command in (["bag", "info", str(bag)],
                    ["fft", str(bag), "--input", "torque.x", "--band", "100", "1000"]):
        done = subprocess.run([mountsim(), *command], capture_output=True, text=True, timeout=120)
        assert done.returncode != 0, done.stdout
        assert str(db3) in done.stderr and "quick_check" in done.stderr, done.stderr
        assert "panicked" not in done.stderr
    done = subprocess.run([mountsim(), "bag", "recover", str(bag), "--out", str(tmp_path / "back")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "unreadable" in done.stdout + done.stderr, done.stdout
    assert sha256(db3) == before, "recovery must never write to its input"
    assert not list(bag.glob("*-journal")) and not list(bag.glob("*-wal"))
    got = []
    for f in sorted((tmp_path / "back").glob("*.mcap")):
        with open(f, "rb") as stream:
            for schema, channel, message in make_reader(stream, validate_crcs=True).iter_messages():
                got.append((channel.topic, schema.name, message.log_time, bytes(message.data)))
    # One 4 KiB page holds a few dozen messages: everything else comes back, unchanged.
    assert len(written) - 200 < len(got) < len(written), (len(got), len(written))
    assert set(got) <= set(written)


@pytest.mark.parametrize("kept_fraction", [0.25, 0.5, 2 / 3, 0.9])
def test_a_truncated_sqlite3_bag_is_refused_by_name_and_what_is_left_recovered(recorded, tmp_path,
                                                                                kept_fraction):
    """Cut short, a bag loses the B-tree pages SQLite appended last, which lead to leaves still in
    the file (#33: cut at a half or a quarter, SQLite reached none of them): recovery reads those
    from the pages, so what comes back is about the fraction of the file that is left."""
    bag = tmp_path / "truncated"
    written = rewrite_as_sqlite3(recorded, bag)
    db3 = next(bag.glob("*.db3"))
    with open(db3, "r+b") as f:
        f.truncate(int(db3.stat().st_size * kept_fraction))
    done = subprocess.run([mountsim(), "bag", "info", str(bag)], capture_output=True, text=True, timeout=120)
    assert done.returncode != 0 and str(db3) in done.stderr, (done.stdout, done.stderr)
    assert "panicked" not in done.stderr
    before = sha256(db3)
    done = subprocess.run([mountsim(), "bag", "recover", str(bag), "--out", str(tmp_path / "back")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sha256(db3) == before, "recovery must never write to its input"
    got = []
    for f in (tmp_path / "back").glob("*.mcap"):
        with open(f, "rb") as stream:
            for schema, channel, message in make_reader(stream, validate_crcs=True).iter_messages():
                got.append((channel.topic, schema.name, message.log_time, bytes(message.data)))
    assert set(got) <= set(written) and len(set(got)) == len(got)
    assert 0.8 * kept_fraction * len(written) < len(got) < len(written), (len(got), len(written))


def test_a_bag_that_disagrees_with_itself_is_told_not_read_silently(recorded, tmp_path):
    """#33: a .db3 missing only its last byte is refused (SQLite's check finds nothing there); a
    row logged at i64::MAX and a metadata.yaml claiming twice the messages are read, and every
    command that reads the bag says where it disagrees with its metadata.yaml."""
    base = tmp_path / "base"
    rewrite_as_sqlite3(recorded, base, other_topic=False)

    def variant(name, edit):
        bag = tmp_path / name
        shutil.copytree(base, bag)
        edit(bag, next(bag.glob("*.db3")))
        return bag

    def last_byte(bag, db3):
        with open(db3, "r+b") as f:
            f.truncate(db3.stat().st_size - 1)

    def far_future(bag, db3):
        with sqlite3.connect(db3) as db:
            db.execute("INSERT INTO messages(topic_id, timestamp, data) SELECT topic_id, "
                       "9223372036854775807, data FROM messages LIMIT 1")

    def twice(bag, db3):
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())
        meta["rosbag2_bagfile_information"]["message_count"] *= 2
        (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))

    commands = lambda bag: (["bag", "info", str(bag)],
                            ["fft", str(bag), "--input", "torque.x", "--band", "100", "1000"])
    bag = variant("last_byte", last_byte)
    db3 = next(bag.glob("*.db3"))
    before = sha256(db3)
    for command in commands(bag):
        done = subprocess.run([mountsim(), *command], capture_output=True, text=True, timeout=120)
        assert done.returncode != 0 and str(db3) in done.stderr, (done.stdout, done.stderr)
        assert "cut short" in done.stderr and "panicked" not in done.stderr, done.stderr
    back = tmp_path / "last_byte_back"
    done = subprocess.run([mountsim(), "bag", "recover", str(bag), "--out", str(back)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert sha256(db3) == before
    kept = 0
    for f in back.glob("*.mcap"):
        with open(f, "rb") as stream:
            kept += sum(1 for _ in make_reader(stream, validate_crcs=True).iter_messages())
    assert kept == len(raw_messages(base)), kept

    for name, edit, words in (("far_future", far_future, ["9223372036854775807 ns", "hold 60001"]),
                              ("twice", twice, ["says 120000 messages; the bag's files hold 60000"])):
        bag = variant(name, edit)
        for command in commands(bag):
            done = subprocess.run([mountsim(), *command], capture_output=True, text=True, timeout=120)
            assert done.returncode == 0, done.stderr
            warnings = [line for line in done.stderr.splitlines() if line.startswith("warning:")]
            for word in words:
                assert any(word in w and "metadata.yaml" in w for w in warnings), (name, command, done.stderr)
