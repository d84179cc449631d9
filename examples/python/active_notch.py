"""An adaptive notch (LMS) in Python that cancels a tonal transmitted force at one mount through
that mount's actuator, in the loop of mountsim's plant offline: examples/active_notch.rs, written
against the Python package.

It answers the sample at stamp t with the command for t + lead, stamped t + lead: the plant applies
a command stamped ahead at exactly its tick. The command is u = w·[sin ωt, cos ωt] along one axis;
the actuator's reaction on the base is most of that mount's secondary path, so the weights follow
w += μ e x(t). Control stays off for the first seconds; the tone's amplitude over the last whole
second with control off, against the last second of the run, is the reduction.

    python examples/python/active_notch.py --duration 6
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import List, Optional, Tuple

import mountsim


class Tone:
    """A tone's amplitude over a run of samples, by projection on sin and cos."""

    def __init__(self) -> None:
        self.s = self.c = 0.0
        self.n = 0

    def add(self, phase: float, v: float) -> None:
        self.s += v * math.sin(phase)
        self.c += v * math.cos(phase)
        self.n += 1

    def amplitude(self) -> float:
        return 2.0 * math.hypot(self.s, self.c) / max(self.n, 1)


class Notch:
    """One mount, one axis, one frequency: a mountsim controller (``step(tick, sample)``)."""

    def __init__(self, mount: str, frequency_hz: float = 300.0, axis: int = 2, mu: float = 0.01,
                 lead_s: float = 0.01, off_s: float = 2.0, mounts: Optional[List[str]] = None):
        self.mount = mount
        self.index = (mounts or [mount]).index(mount)
        self.axis = axis
        self.omega = 2.0 * math.pi * frequency_hz
        self.mu = mu
        self.lead_ns = int(lead_s * 1e9)
        self.off_s = off_s
        self.weights = [0.0, 0.0]
        # The static preload is removed with a slow running mean (the tone is far above it).
        self.mean: Optional[float] = None
        self.second = Tone()
        self.first_stamp: Optional[int] = None
        self.last_second = 0
        self.baseline: Optional[float] = None
        self.last: Optional[float] = None

    def step(self, tick: int, sample: mountsim.Sample) -> Optional[List[Tuple[str, int, List[float]]]]:
        stamp = sample.stamp_ns
        if self.first_stamp is None:
            self.first_stamp = stamp
        t = (stamp - self.first_stamp) * 1e-9
        y = float(sample.force[self.index, self.axis])
        if self.mean is None:
            self.mean = y
        self.mean += 0.0005 * (y - self.mean)
        e = y - self.mean
        phase = self.omega * stamp * 1e-9
        self.second.add(phase, e)
        on = t >= self.off_s
        answer = None
        if on:
            # The command in force at this sample was w·x(t): the gradient of e² is −2 e x(t).
            self.weights[0] += self.mu * e * math.sin(phase)
            self.weights[1] += self.mu * e * math.cos(phase)
            due = stamp + self.lead_ns
            ahead = self.omega * due * 1e-9
            wrench = [0.0] * 6
            wrench[self.axis] = self.weights[0] * math.sin(ahead) + self.weights[1] * math.cos(ahead)
            answer = [(self.mount, due, wrench)]
        if int(t) > self.last_second:
            self.last_second = int(t)
            amplitude = self.second.amplitude()
            self.second = Tone()
            if not on:
                self.baseline = amplitude
            self.last = amplitude
        return answer

    def removed_db(self) -> float:
        """The tone's reduction, dB: the last second with control off against the run's last."""
        if self.baseline is None or self.last is None:
            raise RuntimeError("no whole second with control off and on: run longer")
        return 20.0 * math.log10(self.baseline / self.last)


def run(config: str = "b0", mount: str = "mount_2", frequency_hz: float = 300.0,
        amplitude: float = 10.0, duration: float = 6.0, engine: str = "rapier",
        record: Optional[str] = None) -> Tuple[Notch, mountsim.Run]:
    """The notch in the loop, one tick of transport delay, on a tone of ``amplitude`` N·m about x."""
    model = mountsim.Model(config)
    notch = Notch(mount, frequency_hz, mounts=model.mounts)
    tone = [{"component": "torque.x",
             "signal": {"type": "sine", "frequency_hz": frequency_hz, "amplitude": amplitude}}]
    result = mountsim.run(model, duration=duration, engine=engine, excitation=tone, record=record,
                          overwrite=True, controller=notch, delay=1)
    return notch, result


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="b0", help="a built-in model or a YAML file")
    parser.add_argument("--mount", default="mount_2", help="the mount whose force is cancelled")
    parser.add_argument("--frequency", type=float, default=300.0, help="the tone, Hz")
    parser.add_argument("--amplitude", type=float, default=10.0, help="the tone's torque, N·m")
    parser.add_argument("--duration", type=float, default=6.0, help="how long to run, s")
    parser.add_argument("--engine", choices=["rapier", "linear"], default="rapier")
    parser.add_argument("--record", help="also record the run as a bag in this directory")
    args = parser.parse_args(argv)
    notch, result = run(args.config, args.mount, args.frequency, args.amplitude, args.duration,
                        args.engine, args.record)
    counts = result.commands or {}
    print(f"offline, {result.engine} engine: {result.simulated_s:.1f} s simulated in "
          f"{result.wall_s:.2f} s, {result.real_time_factor:.1f}× real time (the controller "
          f"included); {counts.get('applied_at_stamp', 0)} commands applied at their stamp, "
          f"{counts.get('refused', 0)} refused")
    print(f"tonal force at {notch.mount}: {notch.baseline:.4e} N with control off, "
          f"{notch.last:.4e} N at the end: {notch.removed_db():.1f} dB removed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
