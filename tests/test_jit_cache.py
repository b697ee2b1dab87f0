"""The kernel cache is keyed by the whole package's source: a changed callee in another file is recompiled."""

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
