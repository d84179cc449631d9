"""A ROS 2 subscriber on Eclipse Cyclone DDS, as a process a test can start late, slow down or
kill: the Cyclone twin of fastdds/probe.cpp's `sub` mode, with the same options and the same JSON
line (per frame: the count, and the samples missing between its first and last stamp).

    python cyclone_probe.py sub --topic rt/mount/force [--type WrenchStamped_|Wrench_]
        [--best-effort] [--depth N | --keep-all] [--seconds S | --until-quiet Q] [--ready-file F]
        [--skip S0] [--slow-us N] [--period-ns P] [--domain D]

`--until-quiet Q` reads until no sample has arrived for Q seconds (a reader that drains the whole
stream, however far behind a busy machine left it); `--ready-file F` is created when the first
sample arrives, so a test can wait for the reader to be matched and reading.
"""

import argparse
import json
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from ros_types import Wrench_, WrenchStamped_


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=["sub"])
    parser.add_argument("--topic", default="rt/mount/force")
    parser.add_argument("--type", default="WrenchStamped_", choices=["WrenchStamped_", "Wrench_"])
    parser.add_argument("--best-effort", action="store_true")
    parser.add_argument("--keep-all", action="store_true")
    parser.add_argument("--depth", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--until-quiet", type=float, default=0.0)
    parser.add_argument("--ready-file", default=None)
    parser.add_argument("--slow-us", type=int, default=0)
    parser.add_argument("--skip", type=float, default=0.0)
    parser.add_argument("--period-ns", type=int, default=250_000)
    parser.add_argument("--domain", type=int, default=0)
    o = parser.parse_args()

    participant = DomainParticipant(o.domain)
    kind = Wrench_ if o.type == "Wrench_" else WrenchStamped_
    topic = Topic(participant, o.topic, kind)
    reliability = Policy.Reliability.BestEffort if o.best_effort else Policy.Reliability.Reliable(duration(seconds=1))
    history = Policy.History.KeepAll if o.keep_all else Policy.History.KeepLast(o.depth)
    reader = DataReader(participant, topic, qos=Qos(reliability, history, Policy.Durability.Volatile))

    frames = {}
    received, started = 0, False
    first_at = last_at = 0.0
    max_gap = 0.0
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        batch = [s for s in reader.take(N=1 if o.slow_us else 10_000) if isinstance(s, kind)]
        if not batch:
            if started and o.until_quiet and time.monotonic() - last_at > o.until_quiet:
                break
            time.sleep(0.0005)
            continue
        now = time.monotonic()
        if not started:
            # Draining has no fixed end; 10 minutes bounds a stream that never goes quiet.
            started, first_at, end = True, now, now + (600.0 if o.until_quiet else o.seconds)
            if o.ready_file:
                open(o.ready_file, "w").close()
        else:
            max_gap = max(max_gap, now - last_at)
        last_at = now
        for m in batch:
            received += 1
            if kind is WrenchStamped_ and now - first_at >= o.skip:
                ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                f = frames.setdefault(m.header.frame_id, {"count": 0, "missing": 0, "out_of_order": 0,
                                                          "first_ns": ns, "last_ns": ns})
                if f["count"]:
                    step = ns - f["last_ns"]
                    if step <= 0:
                        f["out_of_order"] += 1
                    else:
                        f["missing"] += (step + o.period_ns // 2) // o.period_ns - 1
                f["last_ns"] = max(f["last_ns"], ns)
                f["count"] += 1
            if o.slow_us:
                time.sleep(o.slow_us * 1e-6)
    print(json.dumps({"received": received, "seconds": last_at - first_at if started else 0.0,
                      "max_arrival_gap_ms": 1e3 * max_gap, "frames": frames}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
