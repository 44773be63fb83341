#!/usr/bin/env python3
"""Write a deterministic problem set for rotorpy_minsnap.py to stdout.

Always contains the paper's two problems (v_avg = 0.5 m/s)

    paper_uav1: (0,1,0) (1,1,1) (0.5,1,2) (0.5,1,3) (0,2,3)
    paper_uav2: (-1,1,0) (-1,1.5,1) (-0.5,1.5,2) (0,1.5,2) (0,2,3)

followed by one random chain per ``--segments`` value. A random chain starts
at the origin; each step has a direction uniform on the sphere and a length
uniform in [--min-step, --max-step] m (numpy default_rng(seed + n_segments)),
so every chain is reproducible on its own. Steps must stay > 0.1 m because
rotorpy drops shorter segments (see rotorpy_minsnap.py).

Uses only the standard library and numpy, so the Rust side can also read the
file it writes.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

PAPER = [
    {"name": "paper_uav1",
     "waypoints": [[0.0, 1.0, 0.0], [1.0, 1.0, 1.0], [0.5, 1.0, 2.0],
                   [0.5, 1.0, 3.0], [0.0, 2.0, 3.0]],
     "v_avg": 0.5},
    {"name": "paper_uav2",
     "waypoints": [[-1.0, 1.0, 0.0], [-1.0, 1.5, 1.0], [-0.5, 1.5, 2.0],
                   [0.0, 1.5, 2.0], [0.0, 2.0, 3.0]],
     "v_avg": 0.5},
]


def random_chain(n: int, seed: int, lo: float, hi: float) -> list:
    rng = np.random.default_rng(seed + n)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    steps = d * rng.uniform(lo, hi, size=(n, 1))
    pts = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    return pts.tolist()


def default_repeats(n: int) -> int:
    # rotorpy's dense QP grows roughly cubically with the segment count.
    return 50 if n <= 4 else 20 if n <= 10 else 3 if n <= 100 else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segments", type=int, nargs="*", default=[10, 100, 1000],
                    help="segment counts of the random chains (10 100 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--v-avg", type=float, default=1.0,
                    help="v_avg of the random chains, m/s (1.0)")
    ap.add_argument("--min-step", type=float, default=0.5)
    ap.add_argument("--max-step", type=float, default=1.5)
    ap.add_argument("--repeats", type=int, default=None,
                    help="repeats for every problem (default: by size)")
    ap.add_argument("--indent", type=int, default=None,
                    help="pretty-print the JSON with this indent")
    args = ap.parse_args(argv)
    if args.min_step <= 0.1 or args.max_step < args.min_step:
        ap.error("need 0.1 < --min-step <= --max-step")

    problems = [dict(p, repeats=args.repeats or default_repeats(4)) for p in PAPER]
    for n in args.segments:
        problems.append({
            "name": f"random_{n}",
            "waypoints": random_chain(n, args.seed, args.min_step, args.max_step),
            "v_avg": args.v_avg,
            "repeats": args.repeats or default_repeats(n),
        })
    json.dump({"problems": problems}, sys.stdout, indent=args.indent)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
