"""No reader can hurt the others: the live node against eProsima Fast DDS (ROS 2's default
middleware) and Eclipse Cyclone DDS, both talking as ROS 2 would.

The Fast DDS peer is fastdds/probe.cpp, built by `.ci/test` against each Fast DDS the tests know:
Jazzy's 2.14 and Kilted's 3.2 (from the ROS wheels, what ROS users run) and Debian's 2.9 (which
no ROS distribution ships, and whose reliable reader has a defect of its own: what it fails to
receive is reported, never asserted); the Cyclone one is cyclone_probe.py. Both print one JSON line per run: per frame the samples received and the
samples missing between the first and the last stamp, which for a 4 kHz stream is exact loss.

Each disruption (a reliable reader that joins late, one of the wrong type, one killed without a
goodbye, one that reads slowly, a link losing 10 % of its packets) runs beside two healthy
keep-all reliable readers, one of each implementation, which must lose nothing while the node
drops nothing, refuses nothing and hands every tick to DDS within 50 ms of its wake-up beyond
what the machine itself stalled a bare real-time thread meanwhile (`mountsim floor` beside it).

What is asserted is what the node promises, never how fast this machine is: a healthy reader
reads until the stream has gone quiet (`--until-quiet`), however far behind a busy machine left
it, and must then hold every sample from its first to the node's last tick; it must have been
reading before the disruption began. The node runs as a real-time user runs it (SCHED_FIFO, CI is
root): its tick, and one priority below it every thread that carries a sample to DDS. How many
samples a keep-last reader's own history drops is its QoS's business on a busy machine: printed,
not asserted.
"""

import contextlib
import json
import shutil
import signal
import socket
import subprocess
import time

import pytest

from live_node import (FASTDDS_DEFECTIVE, FASTDDS_VERSIONS, PERIOD_NS, figures, finish, floor_max_us, probe,
                       require_private_network, result, start_floor, start_node)

require_private_network()

TICKS_PER_S = 4000


def lost(r: dict) -> int:
    return sum(f["missing"] for f in r["frames"].values())


def received(r: dict) -> int:
    return sum(f["count"] for f in r["frames"].values())


MOUNTS = {"mount_1", "mount_2", "mount_3"}


def assert_received_everything(name: str, r: dict, node: dict, reading_by_ns: int) -> None:
    """`r` (a drained reader) holds every sample of every mount from one it had by
    `reading_by_ns` (wall clock) to the node's last tick, each once, in order. The node waits
    2 s at the end for the last acknowledgements and says when one did not come: a reader that
    this machine kept from running longer than that may lack the tail, and only then."""
    assert set(r["frames"]) == MOUNTS, f"{name}: {r}"
    for frame, f in r["frames"].items():
        assert f["missing"] == 0 and f["out_of_order"] == 0, f"{name} {frame} lost samples: {r}"
        assert f["last_ns"] == node["last_stamp_ns"] or not node["acknowledged"], (
            f"{name} {frame}: its last sample is stamped {f['last_ns']}, the node's last tick "
            f"{node['last_stamp_ns']} ({(node['last_stamp_ns'] - f['last_ns']) // PERIOD_NS} ticks later): {r}")
        assert f["count"] == (f["last_ns"] - f["first_ns"]) // PERIOD_NS + 1, f"{name} {frame}: {r}"
        assert f["first_ns"] <= reading_by_ns, f"{name} {frame} was not reading before the disruption: {r}"


# The node's own share of a stall #10 allows: 50 ms.
STALL_US = 50_000


def start_timed_node(domain: int, seconds: int, *args: str) -> tuple:
    """The node at real-time priority 50 (its publishing at 49), with the machine's floor
    measured beside it for as long."""
    return (start_node(domain, "b0", "--duration", str(seconds), "--rt-priority", "50", *args),
            start_floor(seconds))


def assert_node_kept_its_schedule(out: str, floor) -> dict:
    """Nothing dropped or undelivered, and no tick reached DDS more than 50 ms after its wake-up
    beyond the largest stall the machine imposed meanwhile: unpatched, one reader stalled the
    node's publishing 0.15-5 s; a stall of the CPU the publisher runs on (a bare real-time
    sleeper on these VMs: 6-17 ms most runs, 120 ms once) is not the node's doing."""
    n = figures(out)
    n["floor_max_us"] = floor_max_us(floor)
    assert "SCHED_FIFO, publishing one priority below" in out, f"the node did not run real-time: {out}"
    assert n["dropped"] == 0 and n["undelivered"] == 0, out
    stall = n["publish_max_us"] - n["lateness_max_us"]
    assert stall < STALL_US + n["floor_max_us"], f"a publishing stall of {stall / 1e3:.1f} ms: {n} {out}"
    return n


# A healthy reader has drained the stream once nothing has arrived for this long.
QUIET_S = "3"


def healthy_readers(domain: int, tmp_path, fastdds: str = "2.14") -> list:
    """Keep-all reliable readers reading until the stream goes quiet: Cyclone DDS and Fast DDS
    `fastdds` (Jazzy's by default)."""
    return [(impl, probe(impl, domain, "sub", "--keep-all", "--until-quiet", QUIET_S,
                         "--ready-file", str(tmp_path / f"{impl}.reading")))
            for impl in ("cyclone", f"fastdds-{fastdds}")]


def known_defect(impl: str):
    """Why a reader of `impl` is reported rather than asserted, or None."""
    return FASTDDS_DEFECTIVE.get(impl.removeprefix("fastdds-")) if impl.startswith("fastdds-") else None


def assert_or_report(name: str, impl: str, r: dict, node: dict, reading_by_ns: int):
    """`assert_received_everything`, except for a reader of a version with a known defect of its
    own, whose shortfall is returned (to report) instead, and only with the defect's signature:
    datagrams dropped at its socket. Anything else fails."""
    try:
        assert_received_everything(name, r, node, reading_by_ns)
    except AssertionError as e:
        if known_defect(impl) is None or not r.get("socket_drops"):
            raise
        return f"{name} (Fast DDS {r.get('fastdds')}, {r['socket_drops']} datagrams dropped at its socket): {e}"
    return None


def wait_until_reading(readers: list, tmp_path, timeout_s: float = 120.0) -> int:
    """Waits until every reader has its first sample; returns the wall clock then (ns)."""
    deadline = time.monotonic() + timeout_s
    for impl, p in readers:
        while not (tmp_path / f"{impl}.reading").exists():
            assert p.poll() is None, f"the {impl} reader ended before its first sample: {p.communicate()}"
            assert time.monotonic() < deadline, f"the {impl} reader had no sample after {timeout_s} s"
            time.sleep(0.02)
    return time.time_ns()


def window_span_ns(r: dict) -> int:
    """The shortest span of stamps a reader received for any mount."""
    return min(f["last_ns"] - f["first_ns"] for f in r["frames"].values())


@pytest.mark.parametrize("version", FASTDDS_VERSIONS)
def test_fastdds_readers_with_the_qos_ros2_topic_echo_chooses_match_and_read_the_stream(version):
    """Reliable keep-last 10 (echo against a reliable publisher) and best effort keep-last 5
    (`--qos-profile sensor_data`), counted from 1 s after their first sample. At 12 000 samples
    a second a keep-last 10 (5) reader must take each sample within 0.8 (0.4) ms or its own history
    replaces it, which on this shared 2-core machine costs it 2–5 % (5–15 %, varying from day to
    day): a DDS rule of the reader's QoS, the same with the unpatched rustdds (measured, see
    docs/dds-interop.md), never
    a sample the node failed to send (it counts none undelivered). A keep-all reader is lossless
    (the other tests)."""
    domain = 51 + 20 * FASTDDS_VERSIONS.index(version)
    impl = f"fastdds-{version}"
    readers = [
        ("reliable depth 10", probe(impl, domain, "sub", "--depth", "10", "--seconds", "6", "--skip", "1")),
        ("best effort depth 5", probe(impl, domain, "sub", "--best-effort", "--depth", "5", "--seconds", "6",
                                      "--skip", "1")),
    ]
    node, floor = start_timed_node(domain, 9)
    results = [(name, result(p)) for name, p in readers]
    out = finish(node)
    print(f"echo QoS, Fast DDS {version}: " + "; ".join(f"{name}: {lost(r)} lost, {received(r)} received"
                                                      for name, r in results))
    for name, r in results:
        # CI saw the reliable reader receive nothing (or its first 10 samples only) about once in
        # ten runs: a probe held the node's default data port, so its ACKNACKs never reached the
        # node (fixed; test_repair_reaches_the_node_when_its_default_port_was_taken). The probe's
        # own DDS events and the node's log say what happened if it comes back.
        assert set(r["frames"]) == MOUNTS, f"{name}: {r}; node log: {node.stderr_text[-3000:]}"
        assert all(f["out_of_order"] == 0 for f in r["frames"].values()), f"{name}: {r}"
        # Read to the end of its 5 s window (counted from 1 s in): a stream that stalled for good
        # fails this (but for a reader with the known stall of its version, reported below);
        # what share its own history dropped on the way is the machine's.
        if window_span_ns(r) <= 4.0e9 and known_defect(impl) and r.get("socket_drops"):
            print(f"REPORTED, not asserted (a known defect of Fast DDS {version}): {name} stalled: {r}")
            continue
        assert window_span_ns(r) > 4.0e9, f"{name}: {r}"
    assert_node_kept_its_schedule(out, floor)


@pytest.mark.parametrize("version", FASTDDS_VERSIONS)
def test_fastdds_publishers_drive_the_torque_and_an_actuator(version, tmp_path):
    """A reliable transient-local torque publisher (what a latched ROS 2 command looks like) and a
    reliable actuator publisher: every message from the first the node's best-effort reader
    received to the last is accepted and applied as sent. (What a writer sends before the node's
    reader has matched it, a best-effort reader never gets: a DDS rule, on a busy machine up to
    36 ms of this stream after the writer had matched for a second. Printed.)"""
    domain = 52 + 20 * FASTDDS_VERSIONS.index(version)
    bag = tmp_path / "driven"
    node = start_node(domain, "b0", "--duration", "7", "--no-excitation", "--record", str(bag))
    # Each torque message carries its number on torque.y.
    torque = probe(f"fastdds-{version}", domain, "pub", "--topic", "rt/excitation/torque", "--transient-local",
                   "--rate", "1000", "--seconds", "2", "--component", "3", "--value", "10.0", "--sequence", "4")
    actuator = probe(f"fastdds-{version}", domain, "pub", "--topic", "rt/mount/mount_1/actuator", "--frame", "mount_1",
                     "--rate", "500", "--seconds", "2", "--component", "2", "--value", "100.0")
    sent_torque, sent_actuator = result(torque)["sent"], result(actuator)["sent"]
    out = finish(node)
    assert (sent_torque, sent_actuator) == (2000, 1000)
    accepted = int(out.split("inputs ")[1].split(" accepted")[0])
    assert "0 rejected" in out, out
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    applied = []
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for _, channel, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/excitation/applied"]):
            applied.append((m.wrench.torque.x, m.wrench.torque.y))
    driven = [a for a in applied if a[0] != 0.0]
    assert {x for x, _ in driven} == {10.0}, sorted(set(driven))[:5]
    # Applied in the order sent, to the last one sent. (Messages that reach the node within one
    # tick apply in turn within it: the tick shows the last, so not every number shows.)
    numbers = [int(y) for _, y in driven]
    assert numbers == sorted(numbers) and numbers[-1] == sent_torque, (numbers[:5], numbers[-5:])
    print(f"Fast DDS {version}: {accepted} of {sent_torque + sent_actuator} accepted; the first torque "
          f"message applied was number {numbers[0]}")
    # Every torque message from the first applied on was accepted (the actuator's, on top).
    assert sent_torque - numbers[0] + 1 <= accepted <= sent_torque + sent_actuator, out


DISRUPTIONS = ["late", "mistyped", "killed", "slow"]
DISRUPTORS = ["cyclone"] + [f"fastdds-{v}" for v in FASTDDS_VERSIONS]


@pytest.mark.parametrize("implementation", DISRUPTORS)
@pytest.mark.parametrize("disruption", DISRUPTIONS)
def test_one_reader_never_costs_the_others_a_sample(implementation, disruption, tmp_path):
    """A reliable reader of `implementation` that joins a running node, speaks another type
    (`ros2 topic echo /mount/force geometry_msgs/msg/Wrench`), is SIGKILLed, or takes 500
    samples a second of 12 000. Beside it, healthy keep-all readers of Cyclone DDS and of the
    disruptor's Fast DDS version if ROS ships it (else Jazzy's)."""
    domain = 120 + len(DISRUPTORS) * DISRUPTIONS.index(disruption) + DISRUPTORS.index(implementation)
    node, floor = start_timed_node(domain, 11)
    time.sleep(0.5)
    version = implementation.removeprefix("fastdds-")
    healthy = healthy_readers(domain, tmp_path, version if implementation.startswith("fastdds-")
                              and known_defect(implementation) is None else "2.14")
    reading_by = wait_until_reading(healthy, tmp_path)
    time.sleep(1.0)
    if disruption == "late":
        other = probe(implementation, domain, "sub", "--depth", "10", "--seconds", "3")
    elif disruption == "mistyped":
        other = probe(implementation, domain, "sub", "--type", "Wrench_", "--seconds", "3")
    elif disruption == "killed":
        other = probe(implementation, domain, "sub", "--keep-all", "--seconds", "20")
        time.sleep(1.5)
        other.send_signal(signal.SIGKILL)
    else:
        other = probe(implementation, domain, "sub", "--keep-all", "--slow-us", "2000", "--seconds", "4")
    other_out, _ = other.communicate(timeout=60)
    out = finish(node)
    results = [(impl, result(p)) for impl, p in healthy]
    n = assert_node_kept_its_schedule(out, floor)
    print(f"{implementation} {disruption}: node {n}; healthy {[(i, lost(r), r['max_arrival_gap_ms']) for i, r in results]}; "
          f"disruptor {other_out.strip()[:300]}")
    for impl, r in results:
        assert_received_everything(f"healthy {impl} reader", r, n, reading_by)
    if disruption == "mistyped":
        assert json.loads(other_out)["received"] == 0


@pytest.mark.parametrize("version", FASTDDS_VERSIONS)
def test_a_reliable_keep_last_1000_reader_joining_late_is_told_only_of_what_it_is_owed(version):
    """What an rclcpp subscriber with depth 1000 (or `ros2 topic echo --qos-depth 1000
    --qos-reliability reliable`) creates, joining the running node 2 s late: it must never be told
    that a sample it is owed was lost. Every HEARTBEAT used to announce the writer's whole
    history, 16 384 samples from before the reader matched: Fast DDS counted them as missing and
    rejected each new sample until a GAP answered its NACK (they would not fit its history), then
    gave the rejected ones up: 138-191 samples lost per join on an idle machine, up to 16 % of the
    stream in #19. (Samples its own keep-last history replaces while this machine keeps it from
    reading are its QoS's business, printed: it is the DDS's own SAMPLE_LOST that must be 0.)"""
    domain = 63 + 20 * FASTDDS_VERSIONS.index(version)
    node, floor = start_timed_node(domain, 9)
    time.sleep(2.0)
    r = result(probe(f"fastdds-{version}", domain, "sub", "--depth", "1000", "--seconds", "5"))
    out = finish(node)
    assert_node_kept_its_schedule(out, floor)
    print(f"late keep-last 1000, Fast DDS {r['fastdds']}: {lost(r)} missing of {lost(r) + received(r)}, DDS lost {r['dds_lost']}, "
          f"rejected (and repaired) {r['dds_rejected']}")
    assert set(r["frames"]) == MOUNTS, r
    assert r["dds_lost"] == 0, f"the writer gave up samples the reader was owed: {r}"


@contextlib.contextmanager
def dropping_udp(one_in: int):
    """Drops one in `one_in` UDP packets in the namespace while the block runs (nftables)."""
    nft = shutil.which("nft")
    if not nft:
        pytest.fail("nft (Debian nftables) is needed for the lossy-link tests; .ci/test installs it")
    table = "mountsim_lossy"
    subprocess.run([nft, "add", "table", "inet", table], check=True)
    try:
        subprocess.run([nft, f"add chain inet {table} in {{ type filter hook input priority 0; }}"], check=True)
        subprocess.run([nft, f"add rule inet {table} in meta l4proto udp numgen random mod {one_in} 0 drop"],
                       check=True)
        yield
    finally:
        subprocess.run([nft, "delete", "table", "inet", table], check=False)


def test_repair_reaches_the_node_when_its_default_port_was_taken(tmp_path):
    """Another participant on the host holds the user-traffic port the RTPS formula gives the
    node's participant id (a startup race CI hit once in ~10 runs: a Fast DDS reader that started
    with the node took it). The node then listens on another port; its writers must announce that
    one, or every reader's ACKNACKs go to the other process and nothing is ever repaired (the
    reliable depth-10 echo reader stalled after its first 10 samples). With 1 % of packets
    dropped, a keep-all Cyclone reader must still be repaired to a lossless stream."""
    domain = 62
    squatters = []
    # The user-traffic ports of participant ids 0-3 (RTPS 9.6.1.1: 7400 + 250 d + 11 + 2 id), the
    # discovery ports left free: the node keeps id 0 and cannot have its data port.
    for participant_id in range(4):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("0.0.0.0", 7400 + 250 * domain + 11 + 2 * participant_id))
        squatters.append(s)
    try:
        node, floor = start_timed_node(domain, 7)
        time.sleep(0.5)
        reader = probe("cyclone", domain, "sub", "--keep-all", "--until-quiet", QUIET_S,
                       "--ready-file", str(tmp_path / "cyclone.reading"))
        reading_by = wait_until_reading([("cyclone", reader)], tmp_path)
        # Lossy until the node's last second: every loss must be repaired, which no ACKNACK sent
        # to the taken port would get; the tail goes out whole, as the node does not linger.
        with dropping_udp(one_in=100):
            time.sleep(max(0.0, node.started + 7 - 1.0 - time.monotonic()))
        out = finish(node)
        r = result(reader)
    finally:
        for s in squatters:
            s.close()
    n = assert_node_kept_its_schedule(out, floor)
    assert_received_everything("keep-all Cyclone reader beside a taken port", r, n, reading_by)


@pytest.mark.parametrize("version", FASTDDS_VERSIONS)
def test_on_a_lossy_link_reliable_readers_lose_nothing_and_the_tick_keeps_time(version, tmp_path):
    """10 % of UDP packets dropped in the namespace (nftables; this kernel has no netem) from the
    moment every healthy reader is reading until 3 s before the node's end. The node keeps its
    tick and sends everything (unpatched, it stalled 4.9 s and dropped 11 513 ticks here). Readers
    that can hold what waits for repair (keep-all), Fast DDS and Cyclone DDS alike, are repaired
    to a lossless stream (a keep-last 10 000 Fast DDS reader is printed: see below); a keep-last
    10 reader loses what its own history
    cannot hold meanwhile, and best effort loses what the link loses (both printed). The last 3 s
    are lossless, so that the repair still owed when the drops stop is done before the node ends;
    the node then waits up to 2 s for the last acknowledgements.

    The Cyclone keep-all reader lost 25-38 % here before the writer's repair was changed
    (vendor/rustdds/UPSTREAM.md): it keeps at most 128 samples out of order and then asks for
    everything again, 128 per ACKNACK, and 8 KiB repair rounds answered that slower than the
    stream's 12 000 samples/s."""
    domain = 61 + 20 * FASTDDS_VERSIONS.index(version)
    seconds = 11
    impl = f"fastdds-{version}"
    node, floor = start_timed_node(domain, seconds)
    time.sleep(0.5)
    healthy = healthy_readers(domain, tmp_path, version)
    deep = ("fastdds-deep", probe(impl, domain, "sub", "--depth", "10000", "--until-quiet", QUIET_S,
                                  "--ready-file", str(tmp_path / "fastdds-deep.reading")))
    echo = probe(impl, domain, "sub", "--depth", "10", "--seconds", "5")
    sensor = probe(impl, domain, "sub", "--best-effort", "--depth", "5", "--seconds", "5")
    reading_by = wait_until_reading([*healthy, deep], tmp_path)
    time.sleep(1.0)
    with dropping_udp(one_in=10):
        time.sleep(max(0.0, node.started + seconds - 3.0 - time.monotonic()))
    out = finish(node)
    results = [(impl, result(p)) for impl, p in healthy]
    deep_result = result(deep[1])
    others = {"reliable depth 10": result(echo), "best effort depth 5": result(sensor),
              "reliable depth 10000": deep_result}
    n = assert_node_kept_its_schedule(out, floor)
    print(f"lossy link, Fast DDS {version}: node {n}; healthy (lost, largest gap ms, socket drops) "
          f"{[(i, lost(r), r['max_arrival_gap_ms'], r.get('socket_drops')) for i, r in results]}; "
          + "; ".join(f"{k}: {lost(r)} of {lost(r) + received(r)} lost"
                      for k, r in others.items()))
    # Fast DDS 2.9's reliable reader has a defect of its own (#19, #32): it counts, for every DATA
    # it receives, the samples still missing before it by walking its set of samples received out
    # of order (`WriterProxy::unknown_missing_changes_up_to`, called from
    # `StatefulReader::processDataMsg` under the reader's mutex). Once a hole stays open while
    # thousands of samples arrive behind it, each sample costs more than the stream's 83 µs: its
    # receive thread falls behind, its socket overflows (the OS default, 212 992 bytes, about
    # 23 ms of this stream), the hole's repair is dropped with the rest, and the reader never
    # catches up. Its signature is `socket_drops` (3 900-31 900 in each of the 12 failures
    # measured, 0-101 in readers that passed). A Fast DDS 2.9 *writer* to the same reader on the
    # same link stalled it too (docs/upstream/fastdds-reader-behind-an-open-hole.md): reported,
    # not asserted. The versions ROS ships (2.14, 3.2) and Cyclone DDS are asserted.
    reports = [report for impl_name, r in results
               if (report := assert_or_report(f"keep-all {impl_name} reader", impl_name, r, n, reading_by))]
    # The keep-last 10 000 Fast DDS reader shows the same defect (about one run in three: 20 378
    # of 33 735 lost in one), with the HEARTBEAT change of #19 and without it: printed.
    deep_short = min(n["last_stamp_ns"] - f["last_ns"] for f in deep_result["frames"].values())
    print(f"reliable depth 10000: {lost(deep_result)} missing, its last sample {deep_short / 1e6:.0f} ms "
          f"before the node's last tick (a stall for good when large), {deep_result['socket_drops']} datagrams "
          "dropped at its socket")
    # CI measured 52-73 ms here on a SCHED_FIFO tick, while a bare real-time sleeper beside it on
    # this machine sees 6-120 ms: the bound is the machine's stall plus #10's 50 ms.
    assert n["lateness_max_us"] < STALL_US + n["floor_max_us"], f"the tick woke late: {n} {out}"
    for report in reports:
        print(f"REPORTED, not asserted (a known defect of that reader): {report}")
