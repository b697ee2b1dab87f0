"""The one place that decides how kernels are compiled, and where their machine code is cached.

Every fast-loop kernel is ``@njit`` from here: numba nopython mode with an on-disk cache, so a
second run starts warm. ``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python for debugging.

The cache is keyed by the package's source: numba's own cache checks only the decorated function's file, so a
changed callee in another file could leave old machine code in use. Here every kernel's cache lives in a
folder named by a hash of swarmgnc's ``.py`` files and the numba, llvmlite and Python versions
(``CACHE_KEY``), chosen before any kernel is decorated; any change of that source or of the compiler is a new,
empty folder. The files in ``NOT_KERNEL_SOURCES`` are left out of the hash: no module that defines a kernel
imports them, directly or through others (tests/test_jit_cache.py checks the list against the import graph), so
they cannot change compiled code, and editing the network, MAVLink or command-line code recompiles nothing. The folder is ``$NUMBA_CACHE_DIR/swarmgnc-KEY`` when the user sets NUMBA_CACHE_DIR, else
``$XDG_CACHE_HOME/swarmgnc/numba/KEY`` (``~/.cache/...``), so a read-only install still caches; the oldest
keyed folders beyond the newest ``KEEP_KEYS`` are removed when a new one is made (docs/dev/kernels.md).
"""

import contextlib
import hashlib
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import llvmlite
import numba
from numba.core import caching

PACKAGE_DIR = Path(__file__).resolve().parent.parent
KEEP_KEYS = 3
# a keyed folder used this recently may belong to a process still running: never pruned
_IN_USE_S = 3600.0
_STAMP = "last-used"
# paths under the package (a folder ends in "/") that no kernel can reach; see the module's docstring
NOT_KERNEL_SOURCES = (
    "cli.py",
    "experiments/",
    "mavlink/",
    "net/",
    "sim/engine.py",
    "sim/warmup.py",
    "mission/endurance.py",
    "mission/failsafe.py",
    "mission/flight_tasks.py",
    "mission/metrics.py",
    "mission/plan_cli.py",
    "mission/plan_files.py",
    "mission/reassign.py",
    "mission/record.py",
    "mission/schema.py",
    "mission/world.py",
    "io/mcap_log.py",
    "io/mission_figures.py",
    "io/report.py",
    "io/tables.py",
    "comms/bus.py",
    "comms/mavlink_url.py",
)


def is_kernel_source(rel: str, skip: tuple[str, ...] = NOT_KERNEL_SOURCES) -> bool:
    """Whether the package file at ``rel`` (posix, relative to the package) is part of the cache key."""
    return not any(rel == s or (s.endswith("/") and rel.startswith(s)) for s in skip)


def source_key(package_dir: Path = PACKAGE_DIR, skip: tuple[str, ...] = NOT_KERNEL_SOURCES) -> str:
    """Hash of the ``.py`` files under ``package_dir`` (paths and contents) but those ``skip`` names, and of the
    compiler's versions."""
    h = hashlib.sha256(f"{numba.__version__} {llvmlite.__version__} {sys.version}".encode())
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir).as_posix()
        if is_kernel_source(rel, skip):
            h.update(rel.encode() + b"\0")
            h.update(path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _cache_root() -> tuple[Path, str]:
    """The folder holding the keyed folders, and the prefix of their names."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user), "swarmgnc-"
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "swarmgnc" / "numba", ""


def prune(root: Path, prefix: str, keep_name: str, keep: int = KEEP_KEYS, now: float | None = None) -> list[Path]:
    """Remove the keyed folders under ``root`` beyond the ``keep`` most recently used (never ``keep_name``, never
    one used within the last hour); returns those removed."""
    now = time.time() if now is None else now

    def last_used(d: Path) -> float:
        try:
            return (d / _STAMP).stat().st_mtime
        except OSError:
            return d.stat().st_mtime

    folders = [d for d in root.iterdir() if d.is_dir() and d.name.startswith(prefix) and d.name != keep_name]
    folders.sort(key=last_used, reverse=True)
    removed = []
    for d in folders[max(keep - 1, 0):]:
        if now - last_used(d) > _IN_USE_S:
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _open_cache_dir(key: str) -> Path | None:
    """Make (or reuse) this key's folder, stamp its use, and prune old keys when it is new."""
    root, prefix = _cache_root()
    fallback = Path(tempfile.gettempdir()) / f"swarmgnc-numba-{os.getuid() if hasattr(os, 'getuid') else 0}"
    for base, pre in ((root, prefix), (fallback, "")):
        folder = base / f"{pre}{key}"
        try:
            new = not folder.is_dir()
            folder.mkdir(parents=True, exist_ok=True)
            (folder / _STAMP).touch()
            if new:
                prune(base, pre, folder.name)
            return folder
        except OSError:
            continue
    return None  # nowhere writable: numba's own locators decide (or no cache)


class _KeyedLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """Puts the cache of a function in ``CACHE_DIR``, mirroring the package's folders."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        rel = Path(py_file).resolve().parent.relative_to(PACKAGE_DIR)
        self._cache_path = str(CACHE_DIR.joinpath(rel))

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if CACHE_DIR is None or not Path(py_file).resolve().is_relative_to(PACKAGE_DIR):
            return None
        return super().from_function(py_func, py_file)


class _KeyedCacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_KeyedLocator] + caching.CompileResultCacheImpl._locator_classes


class _KeyedFunctionCache(caching.FunctionCache):
    _impl_class = _KeyedCacheImpl


_DISABLED = numba.config.DISABLE_JIT
CACHE_KEY = None if _DISABLED else source_key()
CACHE_DIR = None if _DISABLED else _open_cache_dir(CACHE_KEY)


def cache_is_cold() -> bool:
    """Whether this source's keyed cache folder holds no compiled kernel yet (a first run after installing,
    upgrading or editing swarmgnc)."""
    if CACHE_DIR is None:
        return False
    return next(CACHE_DIR.rglob("*.nbi"), None) is None


@contextlib.contextmanager
def compile_lock(what: str):
    """Held around compiling ``what`` (a kernel and its signature): other processes of this cache folder wait
    for it and then load the machine code it saved, instead of compiling the same kernel at the same time
    (a launch's robot processes, test workers, robots sharing one computer). An advisory ``flock`` on a file
    in the cache folder, released by the system if the holder dies; no lock where there is no cache folder or
    no ``fcntl``."""
    try:
        import fcntl
    except ImportError:  # (not POSIX)
        fcntl = None
    if CACHE_DIR is None or fcntl is None:
        yield
        return
    try:
        folder = CACHE_DIR / "locks"
        folder.mkdir(exist_ok=True)
        handle = open(folder / (hashlib.sha256(what.encode()).hexdigest()[:24] + ".lock"), "a")
    except OSError:  # a read-only cache folder: nothing to share either
        yield
        return
    with handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _cached(dispatcher):
    """Give a dispatcher the keyed on-disk cache (numba's ``cache=True`` would pick the file-keyed one)."""
    if isinstance(dispatcher, numba.core.dispatcher.Dispatcher):
        dispatcher._cache = _KeyedFunctionCache(dispatcher.py_func)
    return dispatcher


def njit(fn):
    """Decorator for kernels: ``@njit`` above a function of float64 arrays and scalars."""
    return _cached(numba.njit(nogil=True)(fn))


def njit_parallel(fn):
    """Decorator for batched kernels that loop over robots with ``numba.prange``."""
    return _cached(numba.njit(nogil=True, parallel=True)(fn))


def njit_inline(fn):
    """Decorator for a helper numba inlines into its callers' IR (typed again at each call site)."""
    return _cached(numba.njit(nogil=True, inline="always")(fn))


_COMPILE_NOTICE = ("compiling swarmgnc's kernels: the first run after installing, upgrading or editing swarmgnc takes a "
                   "minute or two for this, once; numba caches them on disk for later runs")
_compile_notice_said = threading.Event()


@contextlib.contextmanager
def compile_notice(enabled: bool = True, after_s: float = 3.0, stream=None):
    """Around work that is quick on a warm kernel cache (building an engine, its first tick): if it takes longer
    than ``after_s``, say on ``stream`` (stderr) that the kernels are compiling, once per process. Without it a
    first run sits silent for a minute before its progress bar appears."""
    if not enabled or _compile_notice_said.is_set():
        yield
        return

    def say():
        if not _compile_notice_said.is_set():
            _compile_notice_said.set()
            print(_COMPILE_NOTICE, file=stream or sys.stderr, flush=True)

    timer = threading.Timer(after_s, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
