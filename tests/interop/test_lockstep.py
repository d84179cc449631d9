"""Lock-step over DDS: `mountsim run --lockstep` waits after each tick for an external controller's
command, so a controller in another process and another DDS implementation (Eclipse Cyclone DDS,
Python) closes the loop deterministically: two runs record byte-identical bags, the closed-loop
latency is exactly the delay, and a controller that falls silent stops the run with its name.

DDS traffic must never leave the machine: `.ci/test` runs this file inside a private network
namespace with only loopback (multicast on) and sets MOUNTSIM_NETNS.
"""

import json
import subprocess
import threading
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from live_node import PERIOD_NS, mountsim, require_private_network
from ros_types import Header_, Time_, Vector3_, Wrench_, WrenchStamped_

require_private_network()

RELIABLE = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepAll)


class Proportional:
    """Proportional feedback on mount_2's force.z through mount_2's actuator: each sample at stamp t
    is answered with u = −gain·(f − f₀), stamped t + delay ticks (the tick it is meant for). It
    answers the first `answers` samples only (None: all)."""

    def __init__(self, domain: int, delay: int, gain: float = 0.05, answers=None):
        self.participant = DomainParticipant(domain)
        self.reader = DataReader(self.participant, Topic(self.participant, "rt/mount/force", WrenchStamped_),
                                 qos=RELIABLE)
        self.writer = DataWriter(self.participant,
                                 Topic(self.participant, "rt/mount/mount_2/actuator", WrenchStamped_), qos=RELIABLE)
        self.delay, self.gain, self.answers = delay, gain, answers
        self.answered = 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        first = None
        while not self.done.is_set():
            batch = [s for s in self.reader.take(N=256) if hasattr(s, "header")]
            if not batch:
                time.sleep(0.0001)
                continue
            for m in batch:
                if m.header.frame_id != "mount_2":
                    continue
                if self.answers is not None and self.answered >= self.answers:
                    continue
                f = m.wrench.force.z
                first = f if first is None else first
                t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec + self.delay * PERIOD_NS
                u = -self.gain * (f - first)
                self.writer.write(WrenchStamped_(Header_(Time_(t // 10**9, t % 10**9), "mount_2"),
                                                 Wrench_(Vector3_(0.0, 0.0, u), Vector3_(0.0, 0.0, 0.0))))
                self.answered += 1

    def stop(self):
        self.done.set()
        self.thread.join(timeout=10)


def lockstep_node(domain: int, delay: int, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [mountsim(), "run", "b0", "--lockstep", "--lockstep-actuator", "mount_2", "--lockstep-delay", str(delay),
         "--domain-id", str(domain), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def mcap_bytes(bag) -> bytes:
    return next(bag.glob("*.mcap")).read_bytes()


def test_a_cyclone_controller_in_lockstep_gives_byte_identical_bags_and_exactly_its_delay(tmp_path):
    reports, bags = [], []
    for run in range(2):
        domain = 41 + run
        controller = Proportional(domain, delay=2)
        bag = tmp_path / f"run{run}"
        started = time.monotonic()
        # A generous timeout: what is asserted is determinism, and a Python controller on a busy
        # machine can stall past the default second without anything being wrong.
        node = lockstep_node(domain, 2, "--duration", "1", "--record", str(bag), "--json",
                             "--lockstep-timeout", "20")
        out, err = node.communicate(timeout=180)
        wall = time.monotonic() - started
        controller.stop()
        assert node.returncode == 0, err
        report = json.loads(out)
        reports.append(report)
        bags.append(bag)
        print(f"lock-step: {report['ticks']} ticks in {report['wall_s']:.2f} s of stepping "
              f"({report['ticks'] / report['wall_s']:.0f} ticks/s with a Cyclone Python controller), "
              f"{wall:.1f} s in all with discovery")
    for r in reports:
        assert r["ticks"] == 4000 and r["dropped"] == 0, r
        assert r["loop_latency_samples"] >= 3998, r
        assert r["loop_latency_p50_ticks"] == r["loop_latency_max_ticks"] == 2, r
        assert r["lockstep_late"] == 0 and r["lockstep_replaced"] == 0, r
        assert r["inputs_rejected"] == 0 and r["inputs_dropped"] == 0, r
    assert mcap_bytes(bags[0]) == mcap_bytes(bags[1]), "two lock-step runs recorded different bags"


def test_a_controller_that_falls_silent_stops_the_run_by_name_and_the_recording_stays_valid(tmp_path):
    domain = 43
    controller = Proportional(domain, delay=1, answers=500)
    bag = tmp_path / "silent"
    # 3 s: long enough that a busy machine's stall of the controller before its 500th answer is
    # not taken for the silence that follows it.
    node = lockstep_node(domain, 1, "--duration", "5", "--lockstep-timeout", "3", "--record", str(bag))
    out, err = node.communicate(timeout=120)
    controller.stop()
    assert node.returncode != 0, out
    assert "mount_2" in err and "lock-step" in err and "tick 501" in err, err
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        forces = [c for c in reader.connections if c.topic == "/mount/force"]
        count = sum(1 for _ in reader.messages(connections=forces))
    assert count == 501 * 3, f"every tick up to the silence, 3 mounts each: {count}"


def test_lockstep_refuses_settings_it_cannot_keep():
    for args, says in [
        (["--lockstep"], "--lockstep-actuator"),
        (["--lockstep", "--lockstep-actuator", "mount_9"], "mount_9"),
        (["--lockstep", "--lockstep-actuator", "mount_2", "--lockstep-delay", "0"], "at least 1 tick"),
    ]:
        r = subprocess.run([mountsim(), "run", "b0", "--duration", "1", *args], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode != 0 and says in r.stderr, (args, r.stderr)
