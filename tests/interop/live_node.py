"""What every DDS test shares: the private network it must run in, and the node under test."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent

# b0 ticks at 4 kHz: consecutive stamps of one mount are this far apart.
PERIOD_NS = 250_000


def require_private_network() -> None:
    """DDS traffic must never leave the machine: `.ci/test` runs the DDS tests inside a private
    network namespace with only loopback (multicast on) and sets MOUNTSIM_NETNS. Without it the
    calling module skips loudly, and under CI=true it fails."""
    if os.environ.get("MOUNTSIM_NETNS"):
        return
    message = "DDS tests need a private network namespace (run them through .ci/test as root)"
    if os.environ.get("CI") == "true":
        pytest.fail(message, pytrace=False)
    print(f"\n*** SKIPPING THE DDS TESTS: {message} ***\n")
    pytest.skip(message, allow_module_level=True)


def mountsim() -> str:
    binary = os.environ.get("MOUNTSIM_BIN")
    if not binary or not Path(binary).exists():
        pytest.fail("MOUNTSIM_BIN must name the mountsim binary (run these tests through .ci/test)")
    return binary


def start_node(domain: int, *args: str) -> subprocess.Popen:
    """`mountsim run ARGS` on `domain`; `.started` is when it was started (time.monotonic())."""
    node = subprocess.Popen(
        [mountsim(), "run", *args, "--domain-id", str(domain)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    node.started = time.monotonic()
    return node


# The machine's floor is measured above every thread of the node (its tick runs at 50 in the
# timing tests): what it sees no node on this machine could avoid.
FLOOR_PRIORITY = "60"


def start_floor(seconds: float) -> subprocess.Popen:
    """`mountsim floor` beside a node: on every CPU a real-time thread that only sleeps to
    deadlines. On these shared virtual machines the host stalls whole CPUs (measured idle: 6-17 ms
    most runs, 120 ms once), and a stalled CPU delays every thread on it, a real-time tick too."""
    # 1 ms deadlines: a quarter of the tick's wake-ups, so it costs the readers beside it little.
    return subprocess.Popen([mountsim(), "floor", "--seconds", str(seconds), "--period-us", "1000",
                             "--rt-priority", FLOOR_PRIORITY, "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def floor_max_us(floor: subprocess.Popen) -> float:
    """The largest wake-up lateness the floor saw on any CPU, µs."""
    out, err = floor.communicate(timeout=700)
    assert floor.returncode == 0, f"mountsim floor failed: {err}"
    return max(cpu["max_us"] for cpu in json.loads(out)["cpus"])


def resident_kib(pid: int) -> int:
    """VmRSS of a running process, KiB."""
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))


def finish(node: subprocess.Popen, timeout: float = 60) -> str:
    """The node's stdout once it ended well; its stderr stays in `node.stderr_text` for diagnoses."""
    out, err = node.communicate(timeout=timeout)
    node.stderr_text = err
    assert node.returncode == 0, f"mountsim failed: {err}"
    return out


def figures(out: str) -> dict:
    """The node's closing summary as numbers: ticks, the last tick's stamp (ns), dropped,
    undelivered, the largest delay from a tick to its messages handed to DDS (µs), the tick's
    largest wake-up lateness (µs)."""
    def text(pattern: str) -> str:
        found = re.search(pattern, out)
        assert found, f"`{pattern}` not in the node's summary: {out}"
        return found.group(1)

    def number(pattern: str) -> float:
        return float(text(pattern))

    return {
        "ticks": int(text(r"(\d+) ticks \(")),
        "last_stamp_ns": int(text(r"the last stamped (\d+) ns")),
        "dropped": number(r"(\d+) dropped;"),
        "undelivered": number(r"(\d+) undelivered"),
        "publish_max_us": number(r"handed to DDS p99 \d+ µs, max (\d+) µs"),
        "lateness_max_us": number(r"lateness p50 .*?max (\d+) µs"),
        # The node waits up to 2 s at the end for its reliable subscribers' acknowledgements,
        # and names the writers that did not get them.
        "acknowledged": "not every reliable subscriber acknowledged" not in out,
        "unacknowledged": re.findall(r"(\S+: wrote through \d+, sent through \d+, acknowledged through -?\d+ \(furthest behind: [^)]*\)*)", out),
    }


# The Fast DDS versions the probe is built against (`.ci/test`): what ROS ships (Jazzy's 2.14,
# Kilted's 3.2, from their wheels) and Debian's 2.9, which no ROS distribution ships.
FASTDDS_VERSIONS = ["2.9", "2.14", "3.2"]
# Versions whose reader has a known defect of its own (docs/dds-interop.md): what such a reader
# fails to receive is reported, not asserted, as it says nothing about the node.
FASTDDS_DEFECTIVE = {"2.9": "its reliable reader falls behind an open hole and stalls once its socket overflows "
                            "(docs/upstream/fastdds-reader-behind-an-open-hole.md)"}
# The implementations a ROS user's reader runs on: asserted wherever they are healthy readers.
ROS_READERS = ["cyclone", "fastdds-2.14", "fastdds-3.2"]


def fastdds_probe(version: str) -> str:
    folder = os.environ.get("FASTDDS_PROBES")
    probe = Path(folder or "") / f"probe-{version}"
    if not folder or not probe.exists():
        pytest.fail(f"FASTDDS_PROBES must name the folder of the Fast DDS probes (probe-{version}, built by .ci/test)")
    return str(probe)


def probe(implementation: str, domain: int, *args: str) -> subprocess.Popen:
    """A `sub` or `pub` probe of `implementation` ("fastdds-2.14", … or "cyclone") on `domain`."""
    if implementation.startswith("fastdds-"):
        command = [fastdds_probe(implementation.removeprefix("fastdds-"))]
    elif implementation == "cyclone":
        command = [sys.executable, str(HERE / "cyclone_probe.py")]
    else:
        raise ValueError(f"no probe for {implementation}")
    return subprocess.Popen([*command, *args, "--domain", str(domain)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=HERE)


def result(p: subprocess.Popen, timeout: float = 300) -> dict:
    out, err = p.communicate(timeout=timeout)
    assert p.returncode == 0, f"probe failed ({p.returncode}): {err}"
    return json.loads(out.strip().splitlines()[-1])


def notch_removed_db(stdout: str) -> float:
    """The dB an active notch example (active_notch.rs, examples/ros2/active_notch_node.py) says it
    removed, after checking the tone it saw with control off against the exact model: b0's
    mount_2 force for 10 N·m at 300 Hz on torque.x (linear, viscous), within 3 %."""
    last = stdout.strip().splitlines()[-1]
    baseline = float(last.split(": ")[1].split(" N")[0])
    removed = float(last.split("N at the end: ")[1].split(" dB")[0])
    frf = subprocess.run([mountsim(), "frf", "b0", "--input", "torque.x", "--output", "mount_2.force.z",
                          "--from", "300", "--to", "300", "--step", "1", "--damping", "viscous", "--json"],
                         capture_output=True, text=True, check=True)
    exact = 10.0 * json.loads(frf.stdout)["magnitude"][0]
    assert abs(baseline / exact - 1.0) < 0.03, (baseline, exact)
    return removed
