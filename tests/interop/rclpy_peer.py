"""A real ROS 2 peer of the live node: rclpy over rmw_fastrtps_cpp, as a ROS user has it.

It runs in a ROS venv (`.ci/test` makes .venv-jazzy and .venv-kilted from the PyPI wheels), never
in the tests' own .venv, so test_rclpy.py starts it as a process and reads the one JSON object it
prints last. Each mode is what a ROS user does to the node:

    echo TOPIC... --qos echo|reliable-1000|keep-all|best-effort [--until-quiet S] [--out FILE] [--ready-file F]
        Subscribes as `ros2 topic echo` would (echo: the QoS it picks for a reliable publisher,
        reliable volatile keep-last 10) or with the QoS named, and takes messages in a loop from
        the subscription (rclpy's fastest path: `take_message` on the subscription's handle, no
        executor, no callback) until none came for S seconds. FILE gets every message as
        [topic, frame_id, stamp_ns, fx, fy, fz, tx, ty, tz].
    graph --node NAME [--namespace NS] [--sim-time]
        What rclpy's graph API shows of the node: its name, topics and types, each publisher's QoS,
        a /rosout Log, a /diagnostics array, and with --sim-time /clock and use_sim_time.
    params --node /NS/NAME
        Lists, gets, describes and sets the node's parameters through rclpy's AsyncParameterClient,
        and collects /parameter_events meanwhile.
    publish TOPIC --frame F [--rate HZ] [--seconds S] [--component I] [--value V] [--ahead-ticks N]
        A reliable publisher of WrenchStamped stamped now (or, with --ahead-ticks, one message
        stamped N ticks after the latest /mount/force sample).
    controller --mount M [--ahead N] [--node NAME] [--seconds S]
        A lock-step loop-back controller: answers each of M's force samples with a zero actuator
        command stamped N ticks later, one tick being 1/rate_hz read from the node's parameter.
"""

import argparse
import json
import math
import sys
import time

import rclpy
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from geometry_msgs.msg import WrenchStamped

RELIABLE_1000 = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                           durability=DurabilityPolicy.VOLATILE)
QOS = {
    # `ros2 topic echo`'s choice for a reliable, volatile publisher (ros2topic's choose_qos).
    "echo": QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                       durability=DurabilityPolicy.VOLATILE),
    "reliable-1000": RELIABLE_1000,
    # What a recorder subscribes with: nothing the reader's own history could replace.
    "keep-all": QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL,
                           durability=DurabilityPolicy.VOLATILE),
    "best-effort": QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT,
                              history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE),
}
LATCHED = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def take_all(subscription) -> list:
    """Every message the subscription holds now."""
    taken = []
    while True:
        with subscription.handle:
            got = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if got is None:
            return taken
        taken.append(got[0])


def wait_for(predicate, timeout: float, what: str, node=None):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            sys.exit(f"rclpy peer: timed out waiting for {what}")
        if node is not None:
            rclpy.spin_once(node, timeout_sec=0.05)
        else:
            time.sleep(0.05)


def echo(node, args) -> dict:
    subs = {topic: node.create_subscription(WrenchStamped, topic, lambda m: None, QOS[args.qos])
            for topic in args.topics}
    rows, first_at, last_at = [], None, time.monotonic()
    give_up = time.monotonic() + args.timeout
    while True:
        got = False
        for topic, sub in subs.items():
            for m in take_all(sub):
                w = m.wrench
                rows.append([topic, m.header.frame_id, stamp_ns(m.header), w.force.x, w.force.y, w.force.z,
                             w.torque.x, w.torque.y, w.torque.z])
                got = True
        now = time.monotonic()
        if got:
            last_at = now
            if first_at is None:
                first_at = now
                if args.ready_file:
                    open(args.ready_file, "w").close()
        elif first_at is not None and now - last_at > args.until_quiet:
            break
        elif first_at is None and now > give_up:
            break
        else:
            time.sleep(0.0005)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f)
    counts = {}
    for topic, frame, *_ in rows:
        counts.setdefault(topic, {}).setdefault(frame, 0)
        counts[topic][frame] += 1
    return {"received": len(rows), "counts": counts}


def qos_of(info) -> dict:
    q = info.qos_profile
    return {"reliability": q.reliability.name, "durability": q.durability.name, "history": q.history.name,
            "depth": q.depth, "node_name": info.node_name, "node_namespace": info.node_namespace,
            "topic_type": info.topic_type}


def graph(node, args) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Log

    full = (args.namespace.rstrip("/") + "/" + args.node) if args.namespace else "/" + args.node
    wait_for(lambda: (args.node, args.namespace or "/") in node.get_node_names_and_namespaces(), 30,
             f"the node {full}", node)
    # The node's topics arrive with its endpoints, one discovery message each.
    wait_for(lambda: len(node.get_publisher_names_and_types_by_node(args.node, args.namespace or "/")) >= 6, 20,
             "the node's publishers", node)
    time.sleep(1.0)
    rclpy.spin_once(node, timeout_sec=0.1)
    topics = dict((name, types) for name, types in node.get_topic_names_and_types())
    publishers = {name: [qos_of(i) for i in node.get_publishers_info_by_topic(name)] for name in topics}
    logs, diagnostics, clock = [], [], []
    node.create_subscription(Log, "/rosout", logs.append, LATCHED)
    node.create_subscription(DiagnosticArray, f"{args.namespace.rstrip('/')}/diagnostics", diagnostics.append,
                             RELIABLE_1000)
    if args.sim_time:
        from rosgraph_msgs.msg import Clock

        node.create_subscription(Clock, "/clock", clock.append, RELIABLE_1000)
    wait_for(lambda: [m for m in logs if m.name.endswith(args.node)] and diagnostics
             and (clock or not args.sim_time), 30, "/rosout, /diagnostics and /clock", node)
    result = {
        "nodes": [list(n) for n in node.get_node_names_and_namespaces()],
        "topics": topics,
        "publishers": publishers,
        "node_publishers": [[n, t] for n, t in node.get_publisher_names_and_types_by_node(args.node,
                                                                                          args.namespace or "/")],
        "node_subscriptions": [[n, t] for n, t in node.get_subscriber_names_and_types_by_node(
            args.node, args.namespace or "/")],
        "rosout": [{"name": m.name, "level": m.level, "msg": m.msg} for m in logs if m.name.endswith(args.node)],
        "diagnostics": [{"name": s.name, "level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes)
                         else s.level, "values": {kv.key: kv.value for kv in s.values}}
                        for s in diagnostics[-1].status],
        "clock_ns": [c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clock],
    }
    if args.sim_time:
        client = AsyncParameterClient(node, full)
        wait_for(lambda: client.services_are_ready(), 30, "the parameter services", node)
        result["use_sim_time"] = parameter_values(node, client, ["use_sim_time"])["use_sim_time"]
    return result


def value_of(v):
    """A ParameterValue as JSON (rcl_interfaces type numbers)."""
    return {1: lambda: v.bool_value, 2: lambda: v.integer_value, 3: lambda: v.double_value,
            4: lambda: v.string_value, 9: lambda: list(v.string_array_value)}.get(v.type, lambda: None)()


def done(node, future, timeout: float = 20.0):
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        sys.exit("rclpy peer: a parameter service did not answer")
    return future.result()


def parameter_values(node, client, names) -> dict:
    return {n: value_of(v) for n, v in zip(names, done(node, client.get_parameters(names)).values)}


def params(node, args) -> dict:
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.parameter import Parameter

    events = []
    node.create_subscription(ParameterEvent, "/parameter_events", events.append, RELIABLE_1000)
    client = AsyncParameterClient(node, args.node)
    wait_for(lambda: client.services_are_ready(), 30, f"{args.node}'s parameter services", node)
    out = {"names": sorted(done(node, client.list_parameters()).result.names)}
    out["values"] = parameter_values(node, client, ["model", "rate_hz", "engine", "record", "excitation.scale",
                                                    "namespace"])
    described = done(node, client.describe_parameters(["rate_hz", "excitation.scale", "excitation.enabled"]))
    out["descriptors"] = {d.name: {"type": d.type, "read_only": d.read_only, "description": d.description,
                                   "floating_point_range": [[r.from_value, r.to_value, r.step]
                                                            for r in d.floating_point_range]}
                          for d in described.descriptors}

    def set_one(name, value):
        results = done(node, client.set_parameters([Parameter(name, value=value)])).results
        return {"successful": results[0].successful, "reason": results[0].reason}

    refused = {"rate_hz": set_one("rate_hz", 8000.0), "excitation.scale 500": set_one("excitation.scale", 500.0),
               "excitation.scale -1": set_one("excitation.scale", -1.0),
               "excitation.scale nan": set_one("excitation.scale", math.nan),
               "excitation.scale int": set_one("excitation.scale", 2),
               "excitation.enabled string": set_one("excitation.enabled", "yes")}
    out["refused"] = refused
    out["after_refusals"] = parameter_values(node, client, ["rate_hz", "excitation.scale"])
    # Writable ones reach the tick: half the built-in excitation, then none (the test reads the bag,
    # whose full chirp it needs to see first: at least 2 s of it).
    time.sleep(2.0)
    out["set_half"] = set_one("excitation.scale", 0.5)
    out["after_half"] = parameter_values(node, client, ["excitation.scale"])
    time.sleep(1.0)
    out["set_off"] = set_one("excitation.enabled", False)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and len([e for e in events if e.changed_parameters]) < 2:
        rclpy.spin_once(node, timeout_sec=0.05)
    out["events"] = [{"node": e.node, "changed": {p.name: value_of(p.value) for p in e.changed_parameters},
                      "new": [p.name for p in e.new_parameters]} for e in events]
    time.sleep(1.0)
    return out


def message(stamp: int, frame: str, component: int, value: float) -> WrenchStamped:
    m = WrenchStamped()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp // 1_000_000_000, stamp % 1_000_000_000
    m.header.frame_id = frame
    axes = [m.wrench.force, m.wrench.force, m.wrench.force, m.wrench.torque, m.wrench.torque, m.wrench.torque]
    setattr(axes[component], "xyz"[component % 3], value)
    return m


def publish(node, args) -> dict:
    publisher = node.create_publisher(WrenchStamped, args.topic, RELIABLE_1000)
    wait_for(lambda: publisher.get_subscription_count() > 0, 30, f"a subscriber of {args.topic}", node)
    # Matched here; the node's best-effort reader must have matched this writer too.
    time.sleep(1.0)
    if args.ahead_ticks is not None:
        forces = node.create_subscription(WrenchStamped, "/mount/force", lambda m: None, QOS["best-effort"])
        latest = wait_for(lambda: take_all(forces), 30, "a /mount/force sample")
        # On the node's tick grid (the sample's stamp), ahead of the node's clock now (its stamps
        # are wall time): a sample taken from a queue while Python was held off the CPU may be old.
        period = round(1e9 / args.rate)
        seen = max(stamp_ns(m.header) for m in latest)
        due = seen + max(args.ahead_ticks, -(-(time.time_ns() - seen) // period) + args.ahead_ticks) * period
        publisher.publish(message(due, args.frame, args.component, args.value))
        publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        return {"sent": 1, "due_ns": due}
    total, sent, start, stamp = int(args.seconds * args.rate), 0, time.monotonic(), 0
    for i in range(total):
        pause = start + i / args.rate - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        stamp = time.time_ns()
        publisher.publish(message(stamp, args.frame, args.component, args.value))
        sent += 1
    publisher.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    return {"sent": sent, "last_ns": stamp}


def controller(node, args) -> dict:
    # The publisher first: a lock-step node waits 30 s to match it and a subscriber of its forces
    # before its first tick, and creating it only after the rate was asked for put Python's start,
    # discovery and a parameter call inside that wait (stress run 8 of 10 on a busy machine: "not
    # matched within 30 s: a publisher on /mount/mount_1/actuator"). The subscription still comes
    # after the parameter call: spinning for the answer would run its callback and drop samples.
    commands = node.create_publisher(WrenchStamped, f"/mount/{args.mount}/actuator", RELIABLE_1000)
    client = AsyncParameterClient(node, args.node)
    wait_for(lambda: client.services_are_ready(), 30, f"{args.node}'s parameter services", node)
    rate_hz = parameter_values(node, client, ["rate_hz"])["rate_hz"]
    period_ns = round(1e9 / rate_hz)
    forces = node.create_subscription(WrenchStamped, "/mount/force", lambda m: None, RELIABLE_1000)
    answered, end = 0, time.monotonic() + args.seconds
    last_at = time.monotonic()
    while time.monotonic() < end and time.monotonic() - last_at < args.until_quiet:
        batch = take_all(forces)
        if not batch:
            time.sleep(0.0001)
            continue
        last_at = time.monotonic()
        for m in batch:
            if m.header.frame_id == args.mount:
                commands.publish(message(stamp_ns(m.header) + args.ahead * period_ns, args.mount, 2, 0.0))
                answered += 1
    return {"answered": answered, "rate_hz": rate_hz}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    modes = parser.add_subparsers(dest="mode", required=True)
    p = modes.add_parser("echo")
    p.add_argument("topics", nargs="+")
    p.add_argument("--qos", choices=sorted(QOS), default="echo")
    p.add_argument("--until-quiet", type=float, default=3.0)
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for a first message")
    p.add_argument("--out")
    p.add_argument("--ready-file")
    p = modes.add_parser("graph")
    p.add_argument("--node", default="mount_sim")
    p.add_argument("--namespace", default="")
    p.add_argument("--sim-time", action="store_true")
    p = modes.add_parser("params")
    p.add_argument("--node", default="/mount_sim")
    p = modes.add_parser("publish")
    p.add_argument("topic")
    p.add_argument("--frame", default="drive_unit")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=2.0)
    p.add_argument("--component", type=int, default=3)
    p.add_argument("--value", type=float, default=1.0)
    p.add_argument("--ahead-ticks", type=int)
    p = modes.add_parser("controller")
    p.add_argument("--mount", default="mount_1")
    p.add_argument("--ahead", type=int, default=1)
    p.add_argument("--node", default="/mount_sim")
    p.add_argument("--seconds", type=float, default=300.0)
    p.add_argument("--until-quiet", type=float, default=30.0)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node(f"mountsim_test_{args.mode}")
    try:
        out = {"echo": echo, "graph": graph, "params": params, "publish": publish,
               "controller": controller}[args.mode](node, args)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    out["rclpy"] = rclpy_version()
    print(json.dumps(out))
    return 0


def rclpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    for name in ("ros-jazzy-rclpy", "ros-kilted-rclpy", "ros-rclpy"):
        try:
            return f"{name} {version(name)}"
        except PackageNotFoundError:
            continue
    return "unknown"


if __name__ == "__main__":
    sys.exit(main())
