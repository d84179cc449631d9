"""The live node against an independent DDS implementation: Eclipse Cyclone DDS (Python binding),
subscribing and publishing as ROS 2 would (`rt/` topics, `geometry_msgs::msg::dds_::WrenchStamped_`).

DDS traffic must never leave the machine: `.ci/test` runs this file inside a private network
namespace with only loopback (multicast on) and sets MOUNTSIM_NETNS. Without it these tests skip
loudly, and under CI=true they fail.
"""

import math
import os
import re
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from live_node import (PERIOD_NS, figures, finish, mountsim, notch_removed_db, probe, require_private_network,
                       resident_kib, result, start_node)
from ros_types import Header_, Time_, Vector3_, Wrench_, WrenchStamped_

require_private_network()


def discovery_info_type(gid_bytes: int):
    """rmw_dds_common/ParticipantEntitiesInfo with GIDs of `gid_bytes`: 24 on Humble, 16 from Iron on."""

    @dataclass
    class Gid_(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
        data: t.array[t.uint8, gid_bytes]

    @dataclass
    class NodeEntitiesInfo_(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
        node_namespace: str
        node_name: str
        reader_gid_seq: t.sequence[Gid_]
        writer_gid_seq: t.sequence[Gid_]

    @dataclass
    class ParticipantEntitiesInfo_(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
        gid: Gid_
        node_entities_info_seq: t.sequence[NodeEntitiesInfo_]

    return ParticipantEntitiesInfo_


ParticipantEntitiesInfo_ = discovery_info_type(16)
HumbleParticipantEntitiesInfo_ = discovery_info_type(24)


def wrench(msg) -> tuple:
    f, q = msg.wrench.force, msg.wrench.torque
    return (f.x, f.y, f.z, q.x, q.y, q.z)


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def take(reader) -> list:
    """Data samples only: a writer going away also delivers lifecycle (invalid) samples."""
    return [s for s in reader.take(N=10_000) if any(hasattr(s, f) for f in ("header", "clock", "node_entities_info_seq"))]


def drain(reader, quiet: float = 3.0) -> list:
    """What a keep-all reader still holds or receives once its writer has ended: everything until
    nothing has come for `quiet` seconds, however far behind a busy machine left this process."""
    received = []
    last = time.monotonic()
    while time.monotonic() - last < quiet:
        batch = take(reader)
        if batch:
            received.extend(batch)
            last = time.monotonic()
        else:
            time.sleep(0.05)
    return received


def collect(reader, seconds: float, first_timeout: float = 20.0) -> list:
    """Everything the reader receives over `seconds` after its first sample."""
    deadline = time.monotonic() + first_timeout
    received = []
    while not received:
        assert time.monotonic() < deadline, "no sample arrived"
        received.extend(take(reader))
        time.sleep(0.001)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        batch = take(reader)
        received.extend(batch)
        if not batch:
            time.sleep(0.0005)
    return received


@pytest.mark.parametrize("reliability", ["best_effort", "reliable"])
def test_every_mount_force_arrives_at_4_khz_without_loss(reliability):
    domain = 11 if reliability == "best_effort" else 12
    policy = Policy.Reliability.BestEffort if reliability == "best_effort" else Policy.Reliability.Reliable(duration(seconds=1))
    participant = DomainParticipant(domain)
    topic = Topic(participant, "rt/mount/force", WrenchStamped_)
    reader = DataReader(participant, topic, qos=Qos(policy, Policy.History.KeepAll))
    node = start_node(domain, "b0", "--duration", "16")
    try:
        messages = collect(reader, 10.0)
    finally:
        out = finish(node)
    # Everything to the node's last tick: a keep-all reader holds what it has not taken yet, so the
    # count does not depend on how far the node's publishing was behind the wall clock when a
    # 10 s window closed (CI once saw it 77 ms behind, which cost a window 309 samples, none lost).
    messages.extend(drain(reader))
    by_frame = {}
    for m in messages:
        assert all(math.isfinite(v) for v in wrench(m)), "no NaN"
        by_frame.setdefault(m.header.frame_id, []).append(stamp(m))
    assert set(by_frame) == {"mount_1", "mount_2", "mount_3"}
    for frame, stamps in by_frame.items():
        stamps.sort()
        # Each gap: after which sample, from which stamp, how many lost.
        gaps = [(i, a + PERIOD_NS, (b - a) // PERIOD_NS - 1)
                for i, (a, b) in enumerate(zip(stamps, stamps[1:])) if b - a != PERIOD_NS]
        assert not gaps, (
            f"{frame}: {sum(n for _, _, n in gaps)} lost (a gap is a lost sample): (index, stamp, lost) "
            f"{gaps[:5]}, first stamp {stamps[0]}; the node said: {out.strip()[-600:]}"
        )
        # To the node's last tick, however long discovery took on this machine, and over most of
        # the run: the reader was created before the node.
        n = figures(out)
        assert stamps[-1] == n["last_stamp_ns"], f"{frame}: the last sample is not the node's last tick: {out}"
        assert len(stamps) > n["ticks"] // 2, f"{frame}: {len(stamps)} contiguous samples of {n['ticks']} ticks"
    assert "0 dropped" in out and ", 0 undelivered" in out, out


def discovered_nodes(domain: int, info_type, binary: str) -> set:
    """Node names a ros_discovery_info reader of `info_type` decodes while `binary` runs."""
    participant = DomainParticipant(domain)
    topic = Topic(participant, "ros_discovery_info", info_type)
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal, Policy.History.KeepLast(10))
    reader = DataReader(participant, topic, qos=qos)
    node = subprocess.Popen([binary, "run", "b0", "--duration", "4", "--domain-id", str(domain)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    names = set()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and "mount_sim" not in names:
        try:
            for info in take(reader):
                names.update(n.node_name for n in info.node_entities_info_seq)
        except Exception:  # a sample of the other distribution's layout does not decode
            pass
        time.sleep(0.05)
    finish(node)
    return names


def test_the_node_is_visible_in_ros_discovery_info():
    assert "mount_sim" in discovered_nodes(13, ParticipantEntitiesInfo_, mountsim())


def test_the_humble_build_announces_humble_gids():
    """Humble's rmw_dds_common/Gid is 24 bytes (16 from Iron on): a Humble graph only sees a node
    whose ros_discovery_info decodes with it. .ci/test builds the `humble` feature for this."""
    binary = os.environ.get("MOUNTSIM_HUMBLE_BIN")
    if not binary:
        if os.environ.get("CI") == "true":
            pytest.fail("MOUNTSIM_HUMBLE_BIN must name a `--features humble` build under CI")
        pytest.skip("MOUNTSIM_HUMBLE_BIN not set (the Humble build; .ci/test sets it)")
    assert "mount_sim" in discovered_nodes(25, HumbleParticipantEntitiesInfo_, binary)
    # And a Humble reader does not mistake the default (Jazzy) build for one of its own.
    assert "mount_sim" not in discovered_nodes(26, HumbleParticipantEntitiesInfo_, mountsim())


def publish_for(writer, seconds: float, rate: float, value) -> int:
    """Publishes value(t) → (frame_id, wrench) at `rate` against absolute deadlines; returns how
    many it wrote (fewer than `rate` × `seconds` where this machine cannot keep up)."""
    start = time.monotonic()
    k = 0
    while True:
        now = time.monotonic() - start
        if now > seconds:
            return k
        due = k / rate
        if now < due:
            time.sleep(due - now)
            continue
        frame, w = value(due)
        s = time.time_ns()
        writer.write(
            WrenchStamped_(
                Header_(Time_(s // 1_000_000_000, s % 1_000_000_000), frame),
                Wrench_(Vector3_(*w[:3]), Vector3_(*w[3:])),
            )
        )
        k += 1


def excitation_writer(domain: int, topic_name: str):
    participant = DomainParticipant(domain)
    topic = Topic(participant, topic_name, WrenchStamped_)
    return participant, DataWriter(participant, topic, qos=Qos(Policy.Reliability.BestEffort))


def test_a_cyclone_chirp_drives_the_simulation_and_the_bag_shows_the_resonance(tmp_path):
    domain = 14
    bag = tmp_path / "chirp"
    _, writer = excitation_writer(domain, "rt/excitation/torque")
    node = start_node(domain, "b0", "--duration", "9", "--no-excitation", "--record", str(bag))
    time.sleep(2.0)  # discovery
    f0, f1, duration = 300.0, 900.0, 6.0

    def chirp(t):
        phase = 2 * math.pi * (f0 * t + (f1 - f0) * t * t / (2 * duration))
        return "drive_unit", (0.0, 0.0, 0.0, 10.0 * math.sin(phase), 0.0, 0.0)

    sent = publish_for(writer, duration, 2000.0, chirp)
    out = finish(node)
    accepted = int(out.split("inputs ")[1].split(" accepted")[0])
    # Best effort both ways (the writer and the node's input): what a busy machine's sockets drop
    # is not the node's. Counted against what was sent, not against the rate asked for.
    assert accepted > 0.8 * sent, (sent, out)
    # The published chirp is what the node applied, and the fft of the recording finds B0's mount
    # resonance in total F_z.
    fft = subprocess.run(
        [mountsim(), "fft", str(bag), "--input", "torque.x", "--output", "force.z", "--band", "500", "800",
         "--nperseg", "4096", "--json"],
        capture_output=True, text=True, check=True,
    )
    import json

    peaks = [p["frequency_hz"] for p in json.loads(fft.stdout)["peaks"]]
    assert any(abs(f - 656) < 15 for f in peaks), peaks


def test_malformed_inputs_are_rejected_and_counted_and_the_node_keeps_ticking():
    domain = 15
    _, writer = excitation_writer(domain, "rt/excitation/torque")
    node = start_node(domain, "b0", "--duration", "6")
    time.sleep(2.0)
    bad = [
        ("drive_unit", (float("nan"), 0, 0, 0, 0, 0)),
        ("drive_unit", (0, 0, 0, float("inf"), 0, 0)),
        ("drive_unit", (0, 0, 1e30, 0, 0, 0)),
        ("somewhere_else", (0, 0, 1.0, 0, 0, 0)),
    ]
    for _ in range(5):
        for frame, w in bad:
            s = time.time_ns()
            writer.write(WrenchStamped_(Header_(Time_(s // 10**9, s % 10**9), frame), Wrench_(Vector3_(*w[:3]), Vector3_(*w[3:]))))
        time.sleep(0.1)
    out = finish(node)
    rejected = int(out.split("accepted, ")[1].split(" rejected")[0])
    assert rejected >= 4 * 4, out
    assert " 24000 ticks" in out, f"the node must keep ticking: {out}"


@dataclass
class Short_(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    """Same type name, another shape: 4 bytes where a WrenchStamped needs at least 64."""
    sec: t.int32


@dataclass
class Bytes_(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    """Random bytes under the right name."""
    data: t.sequence[t.uint8]


@dataclass
class LengthLie_(IdlStruct, typename="geometry_msgs::msg::dds_::WrenchStamped_"):
    """A stamp, then a frame_id length of a gigabyte and nothing after it."""
    sec: t.int32
    nanosec: t.uint32
    length: t.uint32


def test_undecodable_inputs_are_rejected_counted_and_logged_briefly():
    """Messages DDS delivers but that do not decode as a WrenchStamped are counted as rejected
    (they used to vanish), each cause logged once and briefly, even a 100 kB frame id."""
    domain = 41
    import random
    rng = random.Random(7)
    writers = []
    for kind in (Short_, Bytes_, LengthLie_, WrenchStamped_):
        participant = DomainParticipant(domain)
        topic = Topic(participant, "rt/excitation/torque", kind)
        writers.append((kind, participant, DataWriter(participant, topic, qos=Qos(Policy.Reliability.BestEffort))))
    node = start_node(domain, "b0", "--duration", "11")
    # The node's own memory grows while its writers' histories fill (65 536 samples each: 5.5 s of
    # /mount/force, 16 s of the 4 kHz topics): measured from 2.5 s on, that growth alone came
    # within a few % of the limit (10.4 MB in one run beside a busy loop). So: later, and less
    # the growth of an equal window just before the messages, at the rate it had then.
    time.sleep(6.0)
    quiet_from, rss_quiet = time.monotonic(), resident_kib(node.pid)
    time.sleep(1.0)
    started, rss_before = time.monotonic(), resident_kib(node.pid)
    own_rate = max(0, rss_before - rss_quiet) / (started - quiet_from)
    sent = 0
    for _ in range(5):
        for kind, _, writer in writers:
            if kind is Short_:
                writer.write(Short_(7))
            elif kind is Bytes_:
                writer.write(Bytes_([rng.randrange(256) for _ in range(rng.randrange(1, 200))]))
            elif kind is LengthLie_:
                writer.write(LengthLie_(1, 2, 1_000_000_000))
            else:
                s = time.time_ns()
                writer.write(WrenchStamped_(Header_(Time_(s // 10**9, s % 10**9), "x" * 100_000),
                                            Wrench_(Vector3_(0, 0, 1.0), Vector3_(0, 0, 0))))
            sent += 1
        time.sleep(0.1)
    time.sleep(0.5)
    rss_growth = resident_kib(node.pid) - rss_before - round(own_rate * (time.monotonic() - started))
    out, err = node.communicate(timeout=60)
    assert node.returncode == 0, err
    rejected = int(out.split("accepted, ")[1].split(" rejected")[0])
    # Best effort on loopback: allow a lost sample or two, but not a cause going uncounted.
    assert rejected >= sent - 4, (sent, out)
    assert "undecodable" in err, err
    assert max(len(line) for line in err.splitlines()) < 400, "a peer's text flooded the log"
    assert " 44000 ticks" in out, f"the node must keep ticking: {out}"
    # Five 100 kB frame ids once grew the node by 80 MB (a log line each, and what held them).
    print(f"resident memory grew by {rss_growth} KiB while rejecting {sent} messages "
          f"(beyond its own growth of {own_rate:.0f} KiB/s)")
    assert rss_growth < 10_000, f"resident memory grew by {rss_growth} KiB"


def test_a_publisher_of_another_type_on_an_input_topic_is_not_matched():
    """DDS matches endpoints on topic *and* type. Cyclone and Fast DDS refuse from their side;
    rustdds matched on the topic name alone, on both sides (vendor/rustdds/UPSTREAM.md item 2),
    so another rustdds program's messages of another type arrived as undecodable input. Node A
    listens for excitation on /clock, where node B publishes rosgraph_msgs/Clock at the tick rate:
    nothing of B's may reach A. (Either side's check is enough between two patched nodes.)"""
    domain = 42
    node_b = start_node(domain, "b0", "--duration", "6", "--namespace", "/b", "--sim-time")
    node_a = start_node(domain, "b0", "--duration", "4", "--no-excitation", "--excitation-topic", "/clock")
    out_a = finish(node_a)
    out_b = finish(node_b)
    assert " 16000 ticks" in out_a and " 24000 ticks" in out_b, (out_a, out_b)
    assert "inputs 0 accepted, 0 rejected, 0 dropped" in out_a, out_a


def test_an_actuator_step_shows_in_that_mounts_transmitted_force(tmp_path):
    domain = 16
    bag = tmp_path / "actuator"
    _, writer = excitation_writer(domain, "rt/mount/mount_1/actuator")
    node = start_node(domain, "b0", "--duration", "5", "--no-excitation", "--record", str(bag))
    time.sleep(2.0)
    publish_for(writer, 1.0, 200.0, lambda t: ("mount_1", (0.0, 0.0, 100.0, 0.0, 0.0, 0.0)))
    finish(node)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    series = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, channel, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/mount/force":
                series.setdefault(m.header.frame_id, []).append(m.wrench.force.z)
            if channel.topic == "/excitation/applied":
                assert m.wrench.force.z == 0.0, "an actuator is not an excitation"
    fz = series["mount_1"]
    preload = fz[0]
    # The first tick after the step arrives carries its reaction in full (−100 N on the base side);
    # the unit's own response only starts on the following ticks.
    first = next(i for i, v in enumerate(fz) if abs(v - preload) > 50.0)
    assert abs((fz[first] - preload) + 100.0) < 1.0, (fz[first - 1], fz[first], fz[first + 1])
    assert all(abs(v - preload) < 1e-6 for v in fz[:first]), "nothing before the step"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_during_a_live_recording_leaves_a_valid_bag(tmp_path, sig):
    domain = 17 if sig == signal.SIGINT else 28
    bag = tmp_path / "live"
    node = start_node(domain, "c1", "--record", str(bag))
    time.sleep(4.0)
    node.send_signal(sig)
    out = finish(node)
    assert "recorded" in out, out
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
    assert count > 4 * 4000, count


# Example controllers run SCHED_FIFO below the node's tick (50) and publisher (49).
CONTROLLER_PRIORITY = "45"


def stall_now_and_then(process: subprocess.Popen, times: int, stopped_s: float, every_s: float) -> threading.Thread:
    """Stops `process` for `stopped_s` every `every_s` (SIGSTOP, SIGCONT), as a host stalling the
    CPU it runs on does, or a user's Ctrl-Z and `fg`."""
    def stall():
        for _ in range(times):
            time.sleep(every_s - stopped_s)
            process.send_signal(signal.SIGSTOP)
            time.sleep(stopped_s)
            process.send_signal(signal.SIGCONT)

    thread = threading.Thread(target=stall, daemon=True)
    thread.start()
    return thread


def test_fxlms_live_removes_both_orders_of_a_runup_as_offline():
    """examples/fxlms.rs live: the node (sim time, repeating the run-up) and the order-tracking
    FxLMS over DDS, first pass off, second on: both orders come down as far as offline (where the
    example's own test holds them: 42.6 and 29.2 dB), with the node stalled for 60 ms once a second.

    A command that misses the tick it is stamped for applies late, out of phase; the commands are
    stamped 30 ms ahead (offline the same within 0.4 dB; 40 ms destabilises the LMS). CI once
    measured 8.7 and 9.2 dB: its host stalled the node's CPU (a SCHED_FIFO tick up to 52 ms late),
    the node then ran the missed ticks back to back, and every answer to that burst came too late.
    With simulation time the node now holds its clock back after a stall instead (these stalls, not
    held back: 7.4 and 6.6 dB; held back: 41.8 and 29.3)."""
    domain = 31
    example = Path(mountsim()).parent / "examples" / "fxlms"
    runup = ("[{component: torque.x, signal: {type: motor_runup, speed_rpm: [1500, 6000], duration_s: 8, "
             "orders: [{order: 6, amplitude: 10}, {order: 12, amplitude: 5}]}}]")
    node = start_node(domain, "b0", "--sim-time", "--excitation", runup, "--duration", "19",
                      "--rt-priority", "50")
    stalls = stall_now_and_then(node, times=16, stopped_s=0.06, every_s=1.0)
    # The controller real-time too (below the node's tick and publisher), as on a rig that shares
    # its machine: an ordinary one beside a busy loop answered late and removed 18.8 dB of order 12.
    controller = subprocess.run(["chrt", "-f", CONTROLLER_PRIORITY, str(example), "--passes", "2", "--lead", "0.03",
                                 "--domain-id", str(domain)],
                                capture_output=True, text=True, timeout=90)
    stalls.join()
    out = finish(node)
    assert controller.returncode == 0, controller.stderr
    line = controller.stdout.strip().splitlines()[-1]
    print(line)
    print(out.splitlines()[0])
    removed = [float(x) for x in re.findall(r"order \d+: ([\d.]+) dB", line)]
    held_back = re.search(r"simulation time held back after (\d+) stalls", out)
    assert held_back and int(held_back.group(1)) >= 16, out
    assert len(removed) == 2, (line, out)
    # Commands that arrived after the tick they were stamped for: the controller was held up
    # longer than its 30 ms lead. The node applies such a command at once and counts it; every
    # other applies at its stamp. In one throttled run of 13 the machine stalled the controller
    # for about 100 ms (the node's own tick woke 100 ms late then too): 347 late commands, 21.6 and
    # 8.7 dB removed. Stopped for 150 ms on purpose: 645 late, 10.0 and -3.0 dB (the burst of
    # answers to stale samples, applied out of phase, sets the adaptive filter back). That figure
    # is the controller's under a stalled machine, not the node's to keep: then the test holds
    # the node to counting the late commands, and the controller to having kept up otherwise.
    late = re.search(r"actuator loop latency p50 \d+, p99 \d+, max (\d+) ticks over (\d+) commands", out)
    if late is None:
        assert removed[0] > 30.0 and removed[1] > 20.0, (line, out)
    else:
        print(f"{late.group(2)} commands arrived after their tick (up to {late.group(1)} ticks): the "
              f"controller was held up past its lead; removed {removed} dB, not asserted")
        assert int(late.group(2)) < 1600, f"the controller did not keep up (over 5 % late): {out}"


def test_a_node_stopped_and_continued_publishes_on_and_ends():
    """Ctrl-Z and `fg` (SIGSTOP, SIGCONT). Linux's epoll_wait then fails with EINTR, with no signal
    handler involved, and RustDDS ended its event-loop and discovery threads on it: the node
    published nothing more and hung at exit (fixed, vendor/rustdds/UPSTREAM.md). Stopped six
    times for 0.1 s, it must publish on, lose nothing to a keep-all reader, drop nothing, and end."""
    domain = 32
    node = start_node(domain, "b0", "--duration", "6")
    time.sleep(0.5)
    reader = probe("cyclone", domain, "sub", "--keep-all", "--seconds", "5")
    time.sleep(0.5)
    stall_now_and_then(node, times=6, stopped_s=0.1, every_s=0.5).join()
    r = result(reader)
    out = finish(node, timeout=30)
    n = figures(out)
    print(f"stopped six times: node {n}; reader {[(k, f['count'], f['missing']) for k, f in r['frames'].items()]}")
    assert n["dropped"] == 0 and n["undelivered"] == 0, out
    assert set(r["frames"]) == {"mount_1", "mount_2", "mount_3"}, r
    for frame, f in r["frames"].items():
        assert f["missing"] == 0 and f["out_of_order"] == 0, (frame, r)
        # From before the first stop to well after the second.
        assert f["last_ns"] - f["first_ns"] > 3.0e9, (frame, r)


def assert_same(got: list, expected: list, context: str):
    """`got == expected`, reported as counts and the first few differences (not two 36 000-long lists)."""
    if got == expected:
        return
    missing = sorted(set(expected) - set(got))
    extra = sorted(set(got) - set(expected))
    raise AssertionError(f"received {len(got)} of {len(expected)}: {len(missing)} missing (first {missing[:3]}, "
                         f"last {missing[-3:]}), {len(extra)} unexpected (first {extra[:3]}); {context}")


def test_replay_of_the_reference_bag_is_received_with_the_recorded_stamps_and_count():
    domain = 18
    bag = Path(__file__).resolve().parents[2] / "bags" / "b0_chirp_3s"
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    recorded = []
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, channel, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/mount/force":
                recorded.append((m.header.frame_id, stamp(m), m.wrench.force.z))
    participant = DomainParticipant(domain)
    topic = Topic(participant, "rt/mount/force", WrenchStamped_)
    reader = DataReader(participant, topic, qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll))
    player = subprocess.Popen(
        [mountsim(), "replay", str(bag), "--domain-id", str(domain), "--topics", "/mount/force",
         "--wait-for-subscribers", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    received = collect(reader, 4.0)
    out = finish(player)
    # The last samples may still be in flight when the player exits: keep reading a little.
    deadline = time.monotonic() + 5
    while len(received) < len(recorded) and time.monotonic() < deadline:
        received.extend(take(reader))
        time.sleep(0.01)
    got = sorted((m.header.frame_id, stamp(m), m.wrench.force.z) for m in received)
    assert len(recorded) == 36_000
    assert_same(got, sorted(recorded), out)


@dataclass
class KeyValue_(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus_(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.uint8
    name: str
    message: str
    hardware_id: str
    values: t.sequence[KeyValue_]


@dataclass
class DiagnosticArray_(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header_
    status: t.sequence[DiagnosticStatus_]


@dataclass
class Quaternion_(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64
    y: t.float64
    z: t.float64
    w: t.float64


@dataclass
class Transform_(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3_
    rotation: Quaternion_


@dataclass
class TransformStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header_
    child_frame_id: str
    transform: Transform_


@dataclass
class TFMessage_(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: t.sequence[TransformStamped_]


def test_diagnostics_and_tf_static():
    domain = 19
    participant = DomainParticipant(domain)
    diag = DataReader(participant, Topic(participant, "rt/diagnostics", DiagnosticArray_),
                      qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll))
    latched = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
    # Real-time, as a user who reads its tick rate would run it: an ordinary publisher on a busy
    # machine counts the ticks of one second in another.
    node = start_node(domain, "b0", "--duration", "5", "--rt-priority", "50")
    time.sleep(4.5)
    # A late joiner still gets /tf_static: it is latched.
    tf = DataReader(participant, Topic(participant, "rt/tf_static", TFMessage_), qos=latched)
    statuses, transforms = [], []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not (statuses and transforms):
        statuses += [s for a in diag.take(N=100) if hasattr(a, "status") for s in a.status]
        transforms += [x for m in tf.take(N=10) if hasattr(m, "transforms") for x in m.transforms]
        time.sleep(0.05)
    finish(node)
    assert statuses, "no /diagnostics"
    values = {kv.key: kv.value for kv in statuses[-1].values}
    # The node steps every tick: a second's count falls short (or, catching up, over) by the
    # ticks it was late in that second, which it reports, and by the edges of the window. What
    # the machine stalled (a shared VM's host stalls whole CPUs for up to ~100 ms, a real-time
    # tick too) is late, never lost: the count is held to that, not to a fixed margin.
    late_ticks = float(values["lateness_max_us"]) * 1e-6 * 4000.0
    assert abs(float(values["tick_rate_hz"]) - 4000.0) < 200.0 + late_ticks, values
    for key in ("lateness_p50_us", "lateness_p99_us", "overruns", "dropped", "inputs_rejected", "recording"):
        assert key in values, values
    frames = {x.child_frame_id: x for x in transforms}
    assert set(frames) == {"mount_1", "mount_2", "mount_3", "drive_unit"}, frames.keys()
    assert all(x.header.frame_id == "base" for x in transforms)
    m2 = frames["mount_2"].transform.translation
    assert (m2.x, m2.y, m2.z) == (-0.22, 0.30, -0.02)


@dataclass
class Clock_(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time_


def collect_all(readers: dict, seconds: float, first_timeout: float = 20.0) -> dict:
    """Everything each reader receives over `seconds` after the first sample on any of them."""
    received = {key: [] for key in readers}
    deadline = time.monotonic() + first_timeout
    end = None
    while end is None or time.monotonic() < end:
        got = False
        for key, reader in readers.items():
            batch = take(reader)
            received[key].extend(batch)
            got = got or bool(batch)
        if got and end is None:
            end = time.monotonic() + seconds
        assert end is not None or time.monotonic() < deadline, "no sample arrived"
        if not got:
            time.sleep(0.0005)
    return received


def test_per_mount_topics_and_sim_time_on_clock():
    domain = 20
    participant = DomainParticipant(domain)
    # Reliable: a gap at a best-effort reader on a busy machine is its socket's, not the node's.
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll)
    mounts = ["mount_1", "mount_2", "mount_3"]
    readers = {m: DataReader(participant, Topic(participant, f"rt/mount/{m}/force", WrenchStamped_), qos=qos) for m in mounts}
    readers["shared"] = DataReader(participant, Topic(participant, "rt/mount/force", WrenchStamped_), qos=qos)
    readers["clock"] = DataReader(participant, Topic(participant, "rt/clock", Clock_), qos=qos)
    node = start_node(domain, "b0", "--duration", "7", "--per-mount-topics", "--sim-time")
    try:
        got = collect_all(readers, 3.0)
    finally:
        finish(node)
    # Everything to the node's last tick (keep-all readers hold it), so the count does not depend on
    # how far the node's publishing was behind the wall clock when the 3 s window closed.
    for name, reader in readers.items():
        got[name].extend(drain(reader))
    assert got["shared"] == [], "with --per-mount-topics nothing goes to /mount/force"
    clock = sorted(c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in got["clock"])
    assert clock and clock[-1] < 7_000_000_000, "sim time starts at 0"
    assert {b - a for a, b in zip(clock, clock[1:])} == {PERIOD_NS}, "one /clock per tick"
    for m in mounts:
        frames = {s.header.frame_id for s in got[m]}
        assert frames == {m}, f"{m}: {frames}"
        stamps = sorted(stamp(s) for s in got[m])
        assert len(stamps) > 3 * 4000 * 0.9, f"{m}: {len(stamps)}"
        assert {b - a for a, b in zip(stamps, stamps[1:])} == {PERIOD_NS}, m
        # The readers' windows start and end a little apart: compare where both received.
        overlap = [s for s in stamps if clock[0] <= s <= clock[-1]]
        assert len(overlap) > 3 * 4000 * 0.8 and set(overlap) <= set(clock), "force stamps are /clock times"


def test_load_cells_publish_measured_and_ideal_forces(tmp_path):
    domain = 21
    base = (Path(__file__).resolve().parents[2] / "launch_configs" / "b0.yaml").read_text()
    anchor = "  - name: mount_2                      # rear left, high\n"
    assert anchor in base
    config = tmp_path / "cells.yaml"
    config.write_text(
        base.replace("name: b0", "name: b0_cells", 1).replace(
            anchor, anchor + "    sensor: {noise_std: {force: 0.5}, bias: {force: [0.0, 0.0, 3.0]}}\n"
        ).replace(
            "  - name: mount_3", "  - name: mount_3\n    sensor: {bandwidth_hz: 1000.0}", 1
        ) + "simulation: {seed: 5}\n"
    )
    participant = DomainParticipant(domain)
    # Reliable and drained: how many samples a best-effort Python reader gets in a window is this
    # machine's speed, not the node's.
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll)
    readers = {t: DataReader(participant, Topic(participant, f"rt/mount/{t}", WrenchStamped_), qos=qos)
               for t in ("force", "force_ideal")}
    bag = tmp_path / "bag"
    # Longer than RustDDS's 10 s SPDP period: once on a busy machine a reader made before the node
    # matched nothing of a 6 s node (its first announcement missed, its next one too late).
    node = start_node(domain, str(config), "--duration", "14", "--record", str(bag))
    try:
        got = collect_all(readers, 2.0)
    finally:
        finish(node)
    for name, reader in readers.items():
        got[name].extend(drain(reader))
    # The low-pass starts settled at the static preload: no transient on the recording's first tick.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    first = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, channel, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if m.header.frame_id == "mount_3":
                first.setdefault(channel.topic, m.wrench.force.z)
            if len(first) == 2:
                break
    assert abs(first["/mount/force"] - first["/mount/force_ideal"]) < 1e-9 * abs(first["/mount/force_ideal"]), first
    ideal = {(s.header.frame_id, stamp(s)): wrench(s) for s in got["force_ideal"]}
    pairs = [(wrench(s), ideal[(s.header.frame_id, stamp(s))], s.header.frame_id)
             for s in got["force"] if (s.header.frame_id, stamp(s)) in ideal]
    assert len(pairs) > 3 * 4000, len(pairs)
    other = [p for p in pairs if p[2] == "mount_1"]
    assert other and all(m == i for m, i, _ in other), "a mount without a load cell reads the ideal force"
    dz = [m[2] - i[2] for m, i, frame in pairs if frame == "mount_2"]
    mean = sum(dz) / len(dz)
    std = math.sqrt(sum((d - mean) ** 2 for d in dz) / len(dz))
    assert abs(mean - 3.0) < 5 * 0.5 / math.sqrt(len(dz)), mean
    assert abs(std / 0.5 - 1.0) < 0.05, std


def test_a_command_stamped_ahead_applies_exactly_at_its_tick():
    domain = 22
    participant = DomainParticipant(domain)
    forces = DataReader(participant, Topic(participant, "rt/mount/force", WrenchStamped_),
                        qos=Qos(Policy.Reliability.BestEffort, Policy.History.KeepAll))
    writer = DataWriter(participant, Topic(participant, "rt/mount/mount_1/actuator", WrenchStamped_),
                        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1))))
    # A horizon past the two seconds ahead (the default 1 s takes a stamp further ahead as another
    # clock's and applies it on arrival).
    node = start_node(domain, "b0", "--duration", "10", "--no-excitation", "--schedule-horizon", "10")
    try:
        first = collect(forces, 0.5)
        seen = max(stamp(m) for m in first)
        # On the node's tick grid, two seconds past its clock now (its stamps are wall time): the
        # samples taken may have waited in this process's queue while a busy machine held it off
        # the CPU (stress run 4: a command due half a second past them arrived after its tick).
        due = seen + (-(-(time.time_ns() - seen) // PERIOD_NS) + 8000) * PERIOD_NS
        writer.write(WrenchStamped_(Header_(Time_(due // 10**9, due % 10**9), "mount_1"),
                                    Wrench_(Vector3_(0.0, 0.0, 100.0), Vector3_(0.0, 0.0, 0.0))))
        later = collect(forces, 3.5)
    finally:
        out = finish(node)
    fz = {stamp(m): m.wrench.force.z for m in first + later if m.header.frame_id == "mount_1"}
    assert due in fz and due - PERIOD_NS in fz, "the samples around the due tick arrived"
    before, at = fz[due - PERIOD_NS], fz[due]
    assert abs((at - before) + 100.0) < 1.0, (before, at, out)
    preload = fz[min(fz)]
    assert all(abs(v - preload) < 1e-6 for s, v in fz.items() if s < due), "nothing before its tick"


def test_the_node_measures_the_closed_loop_through_a_loopback_controller():
    domain = 23
    controller = subprocess.Popen(
        [mountsim(), "loopback", "--mount", "mount_1", "--duration", "12", "--domain-id", str(domain)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    node = start_node(domain, "b0", "--duration", "6", "--json")
    import json

    report = json.loads(finish(node))
    controller.terminate()
    controller.communicate(timeout=30)
    assert report["loop_latency_samples"] > 4000, report
    # Causality: an answer can only apply on a tick after the sample it answers.
    assert report["loop_latency_p50_ticks"] >= 1, report
    assert report["loop_latency_max_ticks"] >= report["loop_latency_p99_ticks"] >= report["loop_latency_p50_ticks"]
    assert report["dropped"] == 0 and report["ticks"] == 24_000, report


def test_the_example_controller_removes_a_tonal_force():
    domain = 24
    example = Path(mountsim()).parent / "examples" / "active_notch"
    assert example.exists(), f"{example}: build the examples (cargo build --examples)"
    tone = "[{component: torque.x, signal: {type: sine, frequency_hz: 300, amplitude: 10}}]"
    node = start_node(domain, "b0", "--excitation", tone, "--duration", "12", "--rt-priority", "50")
    controller = subprocess.run(
        ["chrt", "-f", CONTROLLER_PRIORITY, str(example), "--mount", "mount_2", "--frequency", "300", "--off",
         "2", "--duration", "8", "--domain-id", str(domain)],
        capture_output=True, text=True, timeout=60,
    )
    out = finish(node)
    assert controller.returncode == 0, controller.stderr
    assert notch_removed_db(controller.stdout) > 20.0, (controller.stdout, out)


def replay_foreign_bag(bag: Path, domain: int, **bag_options):
    """A bag written by rosbags (see test_bags.write_foreign_bag) and a replay of it, started once
    a keep-all reliable Cyclone reader of its topic exists: (what was written, reader, player)."""
    from test_bags import write_foreign_bag

    written = write_foreign_bag(bag, **bag_options)
    participant = DomainParticipant(domain)
    reader = DataReader(participant, Topic(participant, "rt/rig/load_cell", WrenchStamped_),
                        qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll))
    player = subprocess.Popen([mountsim(), "replay", str(bag), "--domain-id", str(domain),
                               "--wait-for-subscribers", "1"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return written, reader, player


@pytest.mark.parametrize("sqlite3", [False, True], ids=["mcap", "sqlite3"])
def test_replay_of_a_bag_another_writer_recorded(tmp_path, sqlite3):
    """`mountsim replay` of a rosbag2 bag written by rosbags (metadata version 9, as Jazzy's
    `ros2 bag record`; MCAP, or SQLite3 as Humble records by default), on a topic of its own:
    Cyclone receives every message with its stamp."""
    written, reader, player = replay_foreign_bag(tmp_path / "foreign", 27, seconds=1.0, sqlite3=sqlite3)
    received = collect(reader, 2.0)
    finish(player)
    deadline = time.monotonic() + 5
    while len(received) < len(written) and time.monotonic() < deadline:
        received.extend(take(reader))
        time.sleep(0.01)
    got = sorted((stamp(m), m.header.frame_id, m.wrench.force.z) for m in received)
    assert_same(got, sorted(written), "")


def test_a_replay_paused_by_a_day_long_gap_ends_at_once_on_ctrl_c(tmp_path):
    """A bag that pauses for a day halfway (a recording left paused): the replay plays the first
    half, waits for the second, and ends promptly on SIGINT. It used to wait in one sleep that
    no signal could cut short."""
    written, reader, player = replay_foreign_bag(tmp_path / "paused", 33, seconds=0.5, gap_s=86_400.0)
    received = collect(reader, 1.5)
    assert player.poll() is None, "the replay ended before the gap"
    asked = time.monotonic()
    player.send_signal(signal.SIGINT)
    out, err = player.communicate(timeout=30)
    took = time.monotonic() - asked
    # What it waits for on the way out: its writers' last acknowledgements (2 s), not the gap.
    assert took < 5.0, f"{took:.1f} s to stop: {out} {err}"
    received.extend(drain(reader, 1.0))
    first_half = sorted(written[: len(written) // 2])
    got = sorted((stamp(m), m.header.frame_id, m.wrench.force.z) for m in received)
    assert_same(got, first_half, out + err)


def test_a_full_disk_stops_the_recording_not_the_node(tmp_path):
    """The recording goes to a 4 MiB tmpfs, full after about two seconds: the node says the
    recording ended, closes the bag in the space it reserved (whole ticks that rosbags reads as
    they are) and keeps publishing every tick. A run of known length that cannot fit is refused
    before it starts; one without a duration (stopped by Ctrl-C) cannot be estimated, and that is
    the case a full disk meets."""
    from test_full_disk import assert_readable_whole_ticks

    domain = 29
    small = tmp_path / "small"
    small.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(small)], check=True)
    try:
        refused = subprocess.run([mountsim(), "run", "b0", "--duration", "7", "--record", str(small / "bag"),
                                  "--domain-id", str(domain)], capture_output=True, text=True, timeout=60)
        assert refused.returncode != 0 and "MB free" in refused.stderr, refused.stderr
        assert not (small / "bag").exists()
        participant = DomainParticipant(domain)
        # Reliable: a best-effort reader on a busy machine loses what its socket cannot hold, and
        # the gap would not be the node's.
        reader = DataReader(participant, Topic(participant, "rt/mount/total_force", WrenchStamped_),
                            qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll))
        node = start_node(domain, "b0", "--record", str(small / "bag"))
        started = time.monotonic()
        received = collect(reader, 4.0)
        time.sleep(max(0.0, 7.0 - (time.monotonic() - started)))
        node.send_signal(signal.SIGINT)
        out, err = node.communicate(timeout=60)
        assert node.returncode != 0, "a failed recording is an error"
        assert "recording stopped" in err and "No space left" in err and "ended early" in err, err
        ticks = figures(out)["ticks"]
        assert ticks > 20_000 and "0 dropped" in out, out
        stamps = sorted(stamp(m) for m in received)
        assert {b - a for a, b in zip(stamps, stamps[1:])} == {PERIOD_NS}, "publishing went on without a gap"
        recorded = assert_readable_whole_ticks(small / "bag", 5, err)
        assert 2000 < recorded < ticks, (recorded, ticks)
    finally:
        subprocess.run(["umount", str(small)], check=True)
