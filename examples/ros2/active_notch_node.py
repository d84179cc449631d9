"""An adaptive notch (LMS) as a ROS 2 node in rclpy: it cancels a tonal transmitted force at one
mount of a running `mountsim run` through that mount's actuator. examples/active_notch.rs, as a
control engineer writes it against any ROS 2 plant: it knows only topics and a parameter.

- It reads the node's tick from its `rate_hz` parameter, subscribes to `/mount/force` (frame id =
  mount) and publishes on `/mount/<mount>/actuator`.
- It answers the sample stamped t with the command for t + lead, stamped t + lead: the node
  applies a command stamped ahead at exactly its tick, so the transport's jitter does not reach
  the loop while it stays below the lead. In lock-step (`mountsim run --lockstep
  --lockstep-actuator mount_2 --lockstep-delay D`) the lead is D ticks and the run waits for
  every answer: the result does not depend on how fast Python is.
- The command is u = w·[sin ωt, cos ωt] along one axis; the actuator's reaction on the base is
  most of the mount's secondary path, so the weights follow w += μ e x(t). Control stays off for
  the first `--off` seconds of samples; it prints the tone each second and, at the end, the
  reduction (the last second with control off against the last second of the run).

    mountsim run b0 --excitation '[{component: torque.x, signal: {type: sine, frequency_hz: 300, amplitude: 10}}]' \\
        --lockstep --lockstep-actuator mount_2 --lockstep-delay 1 --duration 6 &
    python examples/ros2/active_notch_node.py --mount mount_2 --frequency 300 --lockstep-delay 1 --duration 6

Needs rclpy with geometry_msgs and rcl_interfaces (e.g. `pip install ros-jazzy-rclpy
ros-jazzy-rmw-fastrtps-cpp ros-jazzy-geometry-msgs`).
"""

import argparse
import math
import sys
import time

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

AXES = {"x": 0, "y": 1, "z": 2}
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


class ActiveNotch(Node):
    def __init__(self, args):
        super().__init__("active_notch")
        self.mount, self.axis = args.mount, AXES[args.axis]
        self.omega, self.mu, self.off_s = 2.0 * math.pi * args.frequency, args.mu, args.off
        self.weights = [0.0, 0.0]
        self.mean = None  # the static preload, removed by a slow running mean
        self.first = None
        self.tone = [0.0, 0.0, 0]  # projection on sin, cos; samples
        self.second = 0
        self.t = 0.0  # the latest sample's time, s from the first
        self.arrived = None  # when (monotonic) the latest sample arrived
        self.baseline = self.last = None
        self.lockstep = bool(args.lockstep_delay)
        self.late = 0  # live: answers that could not reach their tick in time, not sent
        rate_hz = self.node_rate(args.node)
        self.lead_ns = (args.lockstep_delay * round(1e9 / rate_hz) if args.lockstep_delay
                        else int(args.lead * 1e9))
        self.get_logger().info(f"the node ticks at {rate_hz} Hz; commands lead by {self.lead_ns / 1e6:.3f} ms")
        self.commands = self.create_publisher(WrenchStamped, f"/mount/{self.mount}/actuator", RELIABLE)
        # A node run with --per-mount-topics has /mount/<mount>/force: a third of the messages.
        topic = f"/mount/{self.mount}/force" if args.per_mount_topics else "/mount/force"
        self.forces = self.create_subscription(WrenchStamped, topic, self.on_force, RELIABLE)

    def node_rate(self, node: str) -> float:
        client = AsyncParameterClient(self, node)
        if not client.wait_for_services(timeout_sec=30.0):
            sys.exit(f"no parameter services of {node}: is mountsim running on this domain?")
        future = client.get_parameters(["rate_hz"])
        rclpy.spin_until_future_complete(self, future, timeout_sec=10.0)
        value = future.result().values[0]
        return value.double_value or float(value.integer_value)

    def on_force(self, msg: WrenchStamped):
        if msg.header.frame_id != self.mount:
            return
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.first = stamp if self.first is None else self.first
        t = self.t = (stamp - self.first) * 1e-9
        self.arrived = time.monotonic()
        w = msg.wrench.force
        y = (w.x, w.y, w.z)[self.axis]
        self.mean = y if self.mean is None else self.mean + 0.0005 * (y - self.mean)
        e, phase = y - self.mean, self.omega * stamp * 1e-9
        self.tone[0] += e * math.sin(phase)
        self.tone[1] += e * math.cos(phase)
        self.tone[2] += 1
        on = t >= self.off_s
        if on:
            # The command in force at this sample was w·x(t): the gradient of e² is −2 e x(t).
            self.weights[0] += self.mu * e * math.sin(phase)
            self.weights[1] += self.mu * e * math.cos(phase)
        due = stamp + self.lead_ns
        ahead = self.omega * due * 1e-9
        u = self.weights[0] * math.sin(ahead) + self.weights[1] * math.cos(ahead) if on else 0.0
        command = WrenchStamped()
        command.header.stamp.sec, command.header.stamp.nanosec = divmod(due, 1_000_000_000)
        command.header.frame_id = self.mount
        setattr(command.wrench.force, "xyz"[self.axis], u)
        # Live, an answer past its tick would apply late and out of phase (a loop that falls
        # behind its lead goes unstable): it is not sent, and counted. Off, it still answers (with
        # zero): a lock-step node waits for every tick's command.
        if not self.lockstep and time.time_ns() > due:
            self.late += 1
        else:
            self.commands.publish(command)
        if int(t) > self.second:
            self.second = int(t)
            amplitude = 2.0 * math.hypot(self.tone[0], self.tone[1]) / max(self.tone[2], 1)
            self.tone = [0.0, 0.0, 0]
            if not on:
                self.baseline = amplitude
            self.last = amplitude
            removed = 20 * math.log10(self.baseline / amplitude) if self.baseline and amplitude else 0.0
            print(f"{t:5.1f} s: control {'on ' if on else 'off'}; {self.omega / 2 / math.pi:.1f} Hz force at "
                  f"{self.mount} {amplitude:.4e} N ({removed:+.1f} dB removed); {self.late} answers too late",
                  flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mount", default="mount_2", help="the mount whose force is cancelled")
    parser.add_argument("--axis", choices=sorted(AXES), default="z", help="the force component (and actuator axis)")
    parser.add_argument("--frequency", type=float, default=300.0, help="the tone, Hz")
    parser.add_argument("--mu", type=float, default=0.01, help="the LMS step size")
    parser.add_argument("--lead", type=float, default=0.01, help="live: commands stamped this far ahead, s")
    parser.add_argument("--lockstep-delay", type=int, default=0,
                        help="lock-step: the node's --lockstep-delay (the lead in ticks)")
    parser.add_argument("--off", type=float, default=2.0, help="control stays off for this long first, s")
    parser.add_argument("--duration", type=float, default=10.0, help="seconds of samples to answer")
    parser.add_argument("--node", default="/mount_sim", help="the mountsim node (for its rate_hz)")
    parser.add_argument("--per-mount-topics", action="store_true",
                        help="read /mount/<mount>/force (the node's --per-mount-topics)")
    args = parser.parse_args()
    rclpy.init()
    notch = ActiveNotch(args)
    # Seconds of the node's samples, not of the wall clock (a lock-step run may go slower), or until
    # the node has been silent for 3 s.
    while rclpy.ok() and notch.t < args.duration and (notch.arrived is None
                                                       or time.monotonic() - notch.arrived < 3.0):
        rclpy.spin_once(notch, timeout_sec=0.1)
    if notch.baseline is None or notch.last is None:
        print("no whole second with control off and on: run longer", file=sys.stderr)
        return 1
    print(f"tonal force at {notch.mount}: {notch.baseline:.4e} N with control off, {notch.last:.4e} N at the end: "
          f"{20 * math.log10(notch.baseline / notch.last):.1f} dB removed")
    notch.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
