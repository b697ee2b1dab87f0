"""The kernel cache is keyed by the whole package's source: a changed callee in another file is recompiled."""

import ast
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from swarmgnc.core import jit

CALLEE = "from swarmgnc.core.jit import njit\n\n\n@njit\ndef value(x):\n    return x + {add}\n"
CALLER = ("from swarmgnc.core.jit import njit\nfrom swarmgnc._probe_callee import value\n\n\n"
          "@njit\ndef twice(x):\n    return 2.0 * value(x)\n")
PROBE = ("import swarmgnc.core.jit as j\nfrom swarmgnc._probe_caller import twice\n"
         "print(twice(1.0), sum(twice.stats.cache_hits.values()), j.CACHE_DIR.name)")


def _run(root: Path, cache: Path) -> tuple[float, int, str]:
    env = dict(os.environ, PYTHONPATH=str(root), NUMBA_CACHE_DIR=str(cache), NUMBA_DISABLE_JIT="0")
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    value, hits, folder = out.stdout.split()
    return float(value), int(hits), folder


def test_changed_callee_in_another_file_is_recompiled(tmp_path):
    pkg = tmp_path / "src" / "swarmgnc"
    shutil.copytree(jit.PACKAGE_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    callee = pkg / "_probe_callee.py"
    callee.write_text(CALLEE.format(add=1.0))
    (pkg / "_probe_caller.py").write_text(CALLER)
    cache = tmp_path / "cache"

    first = _run(pkg.parent, cache)
    assert first[:2] == (4.0, 0)
    again = _run(pkg.parent, cache)
    assert again == (4.0, 1, first[2])  # unchanged source: loaded from the cache

    # the caller's file is untouched, so numba's own file-keyed index would still accept its old machine code
    callee.write_text(CALLEE.format(add=2.0))
    changed = _run(pkg.parent, cache)
    assert changed[:2] == (6.0, 0)
    assert changed[2] != first[2] and changed[2].startswith("swarmgnc-")
    assert sorted(p.name for p in cache.iterdir()) == sorted([first[2], changed[2]])


def test_prune_keeps_the_newest_and_those_in_use(tmp_path):
    now = time.time()
    ages_h = {"a": 0.1, "b": 0.8, "c": 0.5, "d": 70.0, "e": 90.0, "current": 200.0}
    for name, age in ages_h.items():
        (tmp_path / name).mkdir()
        stamp = tmp_path / name / "last-used"
        stamp.touch()
        os.utime(stamp, (now - age * 3600, now - age * 3600))
    (tmp_path / "not-a-key-file").write_text("")
    removed = jit.prune(tmp_path, "", "current", keep=3, now=now)
    # kept: the current folder (whatever its age), the two most recently used (a, c), and b (used within the hour)
    assert sorted(p.name for p in removed) == ["d", "e"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "c", "current", "not-a-key-file"]


def test_key_follows_source_and_costs_little(tmp_path):
    (tmp_path / "m.py").write_text("x = 1\n")
    k1 = jit.source_key(tmp_path)
    (tmp_path / "m.py").write_text("x = 2\n")
    assert jit.source_key(tmp_path) != k1
    t0 = time.perf_counter()
    assert jit.source_key() == (jit.CACHE_KEY or jit.source_key())
    assert time.perf_counter() - t0 < 0.5  # the real package: a few ms even on a loaded machine


def _package_imports() -> tuple[dict[str, set[str]], set[str]]:
    """Each package file (posix path relative to the package) with the package files it imports, read statically
    (imports inside functions too); and the files that compile kernels (they name one of core.jit's njit
    decorators)."""
    files = {p.relative_to(jit.PACKAGE_DIR).as_posix(): p for p in jit.PACKAGE_DIR.rglob("*.py")}
    by_module = {}
    for rel in files:
        parts = rel[:-3].split("/")
        if parts[-1] == "__init__":
            parts = parts[:-1]
        by_module[".".join(["swarmgnc", *parts])] = rel

    def resolve(name: str) -> str | None:
        while name:
            if name in by_module:
                return by_module[name]
            name = name.rpartition(".")[0]
        return None

    graph, compiling = {}, {"core/jit.py"}
    for rel, path in files.items():
        package = ["swarmgnc", *rel[:-3].split("/")][:-1]
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Name) and node.id.startswith("njit")) or (
                    isinstance(node, ast.Attribute) and node.attr.startswith("njit")):
                compiling.add(rel)
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package[: len(package) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                names.add(base)
                names.update(f"{base}.{a.name}" for a in node.names)
        deps = {resolve(n) for n in names} - {None, rel}
        # importing a module runs its packages' __init__ files
        for d in list(deps):
            parts = d.split("/")[:-1]
            deps.update("/".join(parts[:i] + ["__init__.py"]) for i in range(1, len(parts) + 1))
        graph[rel] = {d for d in deps if d in files}
    return graph, compiling


def test_sources_left_out_of_the_key_cannot_reach_a_kernel():
    graph, compiling = _package_imports()
    assert len(compiling) > 20 and "sim/quad_loop.py" in compiling
    reachable, stack = set(), list(compiling)
    while stack:
        rel = stack.pop()
        if rel not in reachable:
            reachable.add(rel)
            stack.extend(graph[rel])
    wrongly_skipped = sorted(rel for rel in reachable if not jit.is_kernel_source(rel))
    assert wrongly_skipped == [], f"kernel code can reach {wrongly_skipped}: take them out of jit.NOT_KERNEL_SOURCES"
    for entry in jit.NOT_KERNEL_SOURCES:  # every entry names something that exists
        assert any(rel == entry or rel.startswith(entry) for rel in graph), entry
    assert not jit.is_kernel_source("net/processes.py") and jit.is_kernel_source("sim/quad_loop.py")


def test_editing_a_left_out_file_keeps_the_key(tmp_path):
    (tmp_path / "net").mkdir()
    (tmp_path / "kernel.py").write_text("x = 1\n")
    (tmp_path / "net" / "link.py").write_text("y = 1\n")
    k1 = jit.source_key(tmp_path, skip=("net/",))
    (tmp_path / "net" / "link.py").write_text("y = 2\n")
    assert jit.source_key(tmp_path, skip=("net/",)) == k1
    (tmp_path / "kernel.py").write_text("x = 2\n")
    assert jit.source_key(tmp_path, skip=("net/",)) != k1


RACER = """import sys, time
from pathlib import Path
import numpy as np
from swarmgnc.core.parts import entry_point
from swarmgnc.core.rotations import skew
print("ready", flush=True)
while not Path(sys.argv[1]).exists():
    time.sleep(0.005)
entry_point(skew, np.ones(3))
print(sum(skew.stats.cache_misses.values()), sum(skew.stats.cache_hits.values()), flush=True)
"""


def test_processes_that_need_one_kernel_at_once_compile_it_once(tmp_path):
    # four processes on an empty cache reach the same kernel together (a launch's robot processes): one compiles,
    # the others wait for it and load the machine code it saved
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), NUMBA_DISABLE_JIT="0")
    go = tmp_path / "go"
    racers = [subprocess.Popen([sys.executable, "-c", RACER, str(go)], env=env, stdout=subprocess.PIPE, text=True)
              for _ in range(4)]
    try:
        assert [p.stdout.readline().strip() for p in racers] == ["ready"] * 4
        go.touch()
        got = sorted(tuple(int(x) for x in p.communicate(timeout=300)[0].split()) for p in racers)
    finally:
        for p in racers:
            p.kill()
    assert got == [(0, 1), (0, 1), (0, 1), (1, 0)]  # (compiled, loaded from the cache) of each process


HOLDER = """import sys, time
from swarmgnc.core import jit
print("started", flush=True)
with jit.compile_lock("a kernel (float64,)"):
    print("held", flush=True)
    time.sleep(float(sys.argv[1]))
"""


def test_a_compile_lock_waits_for_its_holder_and_is_freed_when_the_holder_dies(tmp_path):
    import select
    import signal

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), NUMBA_DISABLE_JIT="0")
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, "600"], env=env, stdout=subprocess.PIPE, text=True)
    waiter = None
    try:
        assert [holder.stdout.readline().strip() for _ in range(2)] == ["started", "held"]
        waiter = subprocess.Popen([sys.executable, "-c", HOLDER, "0"], env=env, stdout=subprocess.PIPE, text=True)
        assert waiter.stdout.readline().strip() == "started"
        assert select.select([waiter.stdout], [], [], 2.0)[0] == []  # still waiting for the holder
        holder.send_signal(signal.SIGKILL)  # dies holding it: the system lets go
        t0 = time.monotonic()
        assert waiter.stdout.readline().strip() == "held"
        assert time.monotonic() - t0 < 30
        assert waiter.wait(timeout=30) == 0
    finally:
        for p in (holder, waiter):
            if p is not None and p.poll() is None:
                p.kill()
            if p is not None:
                p.wait()
