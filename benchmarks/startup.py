"""Start-up costs: ``import swarmgnc``, and ``swarmgnc run paper-indoor-gnc --quiet`` with a cold numba cache
(a fresh NUMBA_CACHE_DIR, every kernel compiled) and with a warm one.

    python benchmarks/startup.py [--quick] [--json]
    python benchmarks/startup.py --profile [SCENARIO] [--top N]

Same as ``swarmgnc bench --only startup``; see ``swarmgnc.experiments.benchmarks.bench_startup``.

``--profile`` runs ``swarmgnc run SCENARIO --quiet`` in this process with an empty NUMBA_CACHE_DIR and prints,
per kernel, its compile time without the kernels it compiled on the way (numba's ``numba:compile`` events
nest: typing a call compiles the callee), its compile time with them, and its specialisations (the argument
types of each: literal ints, array layouts, tuples instead of arrays multiply them); then the split by phase
(typing, lowering, LLVM optimisation of the linked module, machine code).
"""

import argparse
import collections
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import main  # noqa: E402


def _timed(cls, name: str, label: str, totals: collections.Counter, stack: list) -> None:
    """Wrap ``cls.name`` so that its time, without the time of the wrapped calls it makes, adds to totals."""
    fn = getattr(cls, name)

    def wrapper(*args, **kwargs):
        stack.append(0.0)
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            dt = time.perf_counter() - t0
            totals[label] += dt - stack.pop()
            if stack:
                stack[-1] += dt

    setattr(cls, name, wrapper)


def profile(scenario: str, top: int) -> int:
    cache = tempfile.mkdtemp(prefix="swarmgnc-cold-")
    os.environ["NUMBA_CACHE_DIR"] = cache  # before numba and swarmgnc are imported
    from numba.core import caching, codegen, event, typed_passes

    phases, phase_stack = collections.Counter(), []
    for cls, name, label in ((typed_passes.NopythonTypeInference, "run_pass", "typing"),
                             (typed_passes.NativeLowering, "run_pass", "lowering (rest)"),
                             (codegen.CPUCodeLibrary, "_optimize_functions", "LLVM function passes"),
                             (codegen.CPUCodeLibrary, "_optimize_final_module", "LLVM linked-module passes"),
                             (codegen.CPUCodeLibrary, "_finalize_final_module", "machine code"),
                             (caching.Cache, "save_overload", "cache write")):
        _timed(cls, name, label, phases, phase_stack)

    compiles, stack = [], []

    class Compiles(event.Listener):
        def on_start(self, ev):
            stack.append([time.perf_counter(), 0.0])

        def on_end(self, ev):
            t0, inner = stack.pop()
            dt = time.perf_counter() - t0
            if stack:
                stack[-1][1] += dt
            fn = ev.data["dispatcher"].py_func
            compiles.append((f"{fn.__module__}.{fn.__qualname__}", ev.data["args"], dt - inner, dt, not stack))

    event.register("numba:compile", Compiles())
    from swarmgnc.cli import main as cli

    t0 = time.perf_counter()
    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory() as out:
        rc = cli(["run", scenario, "--quiet", "--out", out])
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    per = collections.defaultdict(lambda: [0.0, 0.0, [], False])
    for name, args, own, total, entry in compiles:
        per[name][0] += own
        per[name][1] += total
        per[name][2].append(args)
        per[name][3] |= entry
    print(f"{scenario}: {wall:.1f} s wall, {cpu:.1f} s CPU, exit {rc}; {len(compiles)} compiles of {len(per)} "
          f"functions, {sum(c[2] for c in compiles):.1f} s compiling (cache {cache})")
    print(f"{'own s':>7} {'with callees s':>14} {'specs':>5}  function (* called from Python)")
    for name, (own, total, sigs, entry) in sorted(per.items(), key=lambda kv: -kv[1][0])[:top]:
        print(f"{own:7.2f} {total:14.2f} {len(sigs):5d}  {name}{' *' if entry else ''}")
        if len(sigs) > 1:
            for sig in sigs:
                print(f"{'':29}  {str(sig)[:160]}")
    entries = sorted((total, name) for name, (_, total, _, entry) in per.items() if entry)
    print("called from Python, with callees (s): " + ", ".join(f"{n} {t:.1f}" for t, n in entries[::-1]))
    print("by phase (s): " + ", ".join(f"{k} {v:.1f}" for k, v in phases.most_common()))
    return 0


if __name__ == "__main__":
    if "--profile" in sys.argv:
        ap = argparse.ArgumentParser(description="compile time per kernel on a cold cache")
        ap.add_argument("--profile", action="store_true")
        ap.add_argument("scenario", nargs="?", default="paper-indoor-gnc")
        ap.add_argument("--top", type=int, default=40)
        a = ap.parse_args()
        raise SystemExit(profile(a.scenario, a.top))
    raise SystemExit(main("startup", __doc__))
