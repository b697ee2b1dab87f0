"""Cost of the safety filter per robot and tick: N drones spread uniformly in a 60 × 60 × 10 m volume
(2-12 m above the ground), random velocity directions at 3 m/s, random nominal commands, one thread (the
kernel is serial). Times ``SafetyFilter.filter`` whole (Python checks included) after a warm-up call that
compiles it, and prints the median and min µs per robot-tick over the repeats (wall clock, and the median of
the process CPU time, which a busy machine inflates less), with the rows per robot and how often each stage
ran; each repeat is a fresh random team.

    python benchmarks/safety_filter.py [--n 1000] [--repeats 21] [--seed 0] [--gamma 1.0]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def team(n: int, seed: int):
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(0, 60, n), rng.uniform(0, 60, n), rng.uniform(-12, -2, n)])
    d = rng.normal(size=(n, 3))
    v = 3.0 * d / np.linalg.norm(d, axis=1, keepdims=True)
    u = rng.normal(0.0, 1.5, (n, 3))
    return p, v, u


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gamma", type=float, default=1.0)
    args = ap.parse_args(argv)

    from swarmgnc.guidance.safety_filter import SafetyFilter, SafetyParams

    n = args.n
    sf = SafetyFilter(SafetyParams(gamma=args.gamma), [0.2] * n, [False] * n, 4.0, 4.0, 4.0, 3.0, 2.0, 2.0, 0.05)
    p, v, u = team(n, args.seed)
    out = sf.filter(p, v, u)                       # compiles (or loads the cache)
    samples = []
    cpu = []
    for r in range(args.repeats):
        p, v, u = team(n, args.seed + 1 + r)
        t0 = time.perf_counter()
        c0 = time.process_time()
        out = sf.filter(p, v, u)
        cpu.append((time.process_time() - c0) / n * 1e6)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    st = np.bincount(out.status, minlength=5) / n
    print(f"safety filter, {n} drones in 60x60x10 m at 3 m/s, gamma {args.gamma}: "
          f"median {statistics.median(samples):.2f} us/robot-tick, min {min(samples):.2f} "
          f"({args.repeats} repeats; process CPU median {statistics.median(cpu):.2f}); "
          f"rows/robot {out.n_rows.mean():.1f} (max {out.n_rows.max()}); "
          f"status kept/modified/slack/relaxed/fallback {' / '.join(f'{x:.3f}' for x in st)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
