"""The Python package's benchmark: an offline run from Python against `mountsim run --offline`,
and a Python controller called every tick. Figures and ratios, best of a few repeats; no
threshold (the machines are shared: see docs/benchmarks.md#python for measured figures).

    cargo build --release && pip install ./python
    python python/benches/python_vs_cli.py --cli target/release/mountsim [--seconds 20] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List

import mountsim


def cli_run(cli: Path, config: str, engine: str, seconds: float) -> float:
    """The command line's own wall time for the run (what it prints: `… in X s`)."""
    out = subprocess.run(
        [str(cli), "run", config, "--offline", "--engine", engine, "--duration", str(seconds)],
        capture_output=True, text=True, check=True,
    ).stdout
    return float(re.search(r" in ([0-9.]+) s:", out).group(1))


def python_run(config: str, engine: str, seconds: float, **kwargs) -> Dict[str, float]:
    """The library's own wall time for the run (as the CLI prints it) and the whole call's."""
    model = mountsim.Model(config)
    started = time.perf_counter()
    run = mountsim.run(model, duration=seconds, engine=engine, **kwargs)
    return {"run_s": run.wall_s, "call_s": time.perf_counter() - started,
            "real_time_factor": run.real_time_factor}


def main(argv: List[str] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cli", type=Path, default=Path("target/release/mountsim"))
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    results = {"seconds": args.seconds, "repeats": args.repeats, "runs": [], "controllers": []}
    for config, engine in (("b0", "linear"), ("b0", "rapier"), ("a0", "linear")):
        cli = min(cli_run(args.cli, config, engine, args.seconds) for _ in range(args.repeats))
        for keep in (False, True):
            mine = min((python_run(config, engine, args.seconds, keep=keep)
                        for _ in range(args.repeats)), key=lambda r: r["call_s"])
            results["runs"].append({"config": config, "engine": engine, "keep": keep,
                                    "cli_s": cli, **mine, "call_over_cli": mine["call_s"] / cli})

    def silent(tick, sample):
        return None

    def reading(tick, sample):
        return {"mount_2": [0.0, 0.0, -1e-3 * float(sample.force[1, 2]), 0.0, 0.0, 0.0]}

    for name, controller in (("returns None", silent), ("reads force, commands mount_2", reading)):
        r = min((python_run("b0", "linear", args.seconds, controller=controller, keep=False)
                 for _ in range(args.repeats)), key=lambda r: r["call_s"])
        ticks = args.seconds * mountsim.Model("b0").rate_hz
        results["controllers"].append({"controller": name, **r,
                                       "us_per_tick": 1e6 * r["run_s"] / ticks})

    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"offline runs of {args.seconds:g} s, best of {args.repeats}:")
    print(f"  {'model':<6} {'engine':<7} {'arrays':<7} {'CLI (s)':>8} {'Python run (s)':>15} "
          f"{'Python call (s)':>16} {'call/CLI':>9}")
    for r in results["runs"]:
        print(f"  {r['config']:<6} {r['engine']:<7} {'kept' if r['keep'] else 'none':<7} "
              f"{r['cli_s']:>8.3f} {r['run_s']:>15.3f} {r['call_s']:>16.3f} "
              f"{r['call_over_cli']:>9.3f}")
    print(f"a Python controller called every tick, b0 on the linear engine, {args.seconds:g} s:")
    for r in results["controllers"]:
        print(f"  {r['controller']:<32} {r['real_time_factor']:>7.1f}× real time, "
              f"{r['us_per_tick']:.2f} µs per tick")
    return 0


if __name__ == "__main__":
    sys.exit(main())
