"""The paper's Fig. 4 from the exact model: the total force transmitted by a vertical force on the
drive unit, Model A0 (identical mounts) against A1 (retuned mounts, stiffness unchanged), and the
band where A1 isolates better (the paper: about 561 to 812 Hz).

    python examples/python/a0_vs_a1.py --out a0_vs_a1.png
"""

from __future__ import annotations

import argparse
import sys
from typing import List, Optional, Tuple

import numpy as np

import mountsim


def better_band(f: np.ndarray, a: np.ndarray, b: np.ndarray, around_hz: float) -> Tuple[float, float]:
    """The edges of the band around ``around_hz`` where |a| < |b|."""
    below = np.abs(a) < np.abs(b)
    i = int(np.argmin(np.abs(f - around_hz)))
    if not below[i]:
        raise ValueError(f"A1 is not below A0 at {around_hz} Hz")
    lo, hi = i, i
    while lo > 0 and below[lo - 1]:
        lo -= 1
    while hi < len(f) - 1 and below[hi + 1]:
        hi += 1
    return float(f[lo]), float(f[hi])


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="a0_vs_a1.png", help="the figure (.png, .svg, .pdf)")
    parser.add_argument("--damping", default="structural", choices=["structural", "viscous", "model"])
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.arange(1.0, 1000.0 + 1e-9, 0.5)
    h = {name: mountsim.Model(name).frf("force.z", "total.force.z", f, args.damping)
         for name in ("a0", "a1")}
    lo, hi = better_band(f, h["a1"], h["a0"], 700.0)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, style in (("a0", "-"), ("a1", "--")):
        ax.semilogx(f, 20 * np.log10(np.abs(h[name])), style, label=f"Model {name.upper()}")
    ax.axvspan(lo, hi, color="tab:green", alpha=0.15, label=f"A1 better: {lo:.0f}–{hi:.0f} Hz")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|F_z total / F_z| (dB)")
    ax.set_title("Transmitted force, A0 vs A1 (exact model, %s damping)" % args.damping)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"A1 isolates better from {lo:.1f} to {hi:.1f} Hz; figure: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
