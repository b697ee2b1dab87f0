"""Robots built from parts: each part's arrays a named tuple of its own class, chosen when a loop is typed.

A part (a controller, a state source, a reference, ...) is a ``part_class``: a ``collections.namedtuple`` of
float64 (or uint64) arrays. A compiled loop calls a generic ``Stub`` (``controller_step(ctrl, ...)``) and each
part class brings its code as an implementation registered on the stub (``@controller_step.implement``: a
``numba.extending.overload`` template that answers for its own class and returns None for others). numba picks
the implementation when it types the loop, so a loop is compiled only with the parts it is given, and the
choice is cached on disk like any kernel (a first-class function argument would not be: its type holds the
function's address). With ``NUMBA_DISABLE_JIT=1`` a stub picks the same implementation from ``numba.typeof``
of its arguments and runs it as Python.

A fleet stacks a part's arrays along a leading robot axis (the same class holds the stacked arrays);
``part_row(part, i)`` is robot i's part, views of its rows, for any part class or named tuple of parts.
"""

from __future__ import annotations

import inspect
from collections import namedtuple

import numpy as np
from numba import config as _numba_config
from numba import typeof as _typeof
from numba.core import types as _types
from numba.extending import intrinsic as _intrinsic
from numba.extending import overload as _overload
from numba.np.arrayobj import make_array as _make_array

from swarmgnc.core.jit import njit


def part_class(name: str, fields: str):
    """A part's class: a named tuple of arrays with the given space-separated field names."""
    return namedtuple(name, fields)


def is_part(ty, cls) -> bool:
    """Whether the numba type ``ty`` is that of a ``cls`` named tuple (for an implementation's typing test)."""
    return getattr(ty, "instance_class", None) is cls


class Stub:
    """A generic step that part classes implement: calling it in compiled code resolves, at typing time, to the
    first registered implementation that accepts the argument types."""

    def __init__(self, name: str, doc: str):
        self.__name__ = self.__qualname__ = name
        self.__doc__ = doc
        self._templates = []
        self._python = {}

    def implement(self, template):
        """Register ``template(*arg_types) -> impl | None`` (a ``numba.extending.overload`` template)."""
        _overload(self, jit_options={"nogil": True})(template)
        self._templates.append(template)
        return template

    def of(self, cls):
        """Decorator: ``fn`` is this step's implementation for the part class ``cls`` (its first argument)."""

        def register(fn):
            def template(first, *rest):
                return fn if is_part(first, cls) else None

            template.__signature__ = inspect.signature(fn)  # numba checks it against the implementation's
            self.implement(template)
            return fn

        return register

    def __call__(self, *args):  # plain Python (NUMBA_DISABLE_JIT): the same choice, from numba.typeof
        key = tuple(_typeof(a) for a in args)
        impl = self._python.get(key)
        if impl is None:
            for template in self._templates:
                impl = template(*key)
                if impl is not None:
                    break
            else:
                raise TypeError(f"{self.__name__}: no implementation for {key[0]}")
            self._python[key] = impl
        return impl(*args)


def _leaf_types_ok(ty) -> bool:
    if isinstance(ty, _types.Array):
        return True
    return isinstance(ty, _types.BaseTuple) and all(_leaf_types_ok(t) for t in ty)


def _borrow(context, builder, ty, value):
    if isinstance(ty, _types.Array):
        src = _make_array(ty)(context, builder, value=value)
        dst = _make_array(ty)(context, builder)
        context.populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                               meminfo=None)
        return dst._getvalue()
    out = value
    for i, t in enumerate(ty):
        out = builder.insert_value(out, _borrow(context, builder, t, builder.extract_value(value, i)), i)
    return out


@_intrinsic
def borrowed(typingctx, arrays):
    """The (nested) tuple of arrays ``arrays`` with each array's owner (numba's meminfo) dropped: the same memory,
    which the caller keeps alive for the call. Every view of an array (``x[i]``, ``x[0:3]``) and every array
    handed to a compiled function costs an atomic reference count up and down on its owner; on borrowed arrays
    these find no owner and do nothing. Only for arrays that do not outlive the call.

    numba's ``prange`` loops run their bodies on such arrays already: that was why the 2-thread fleet cost less
    CPU in total than the serial one, in the same machine code (docs/dev/kernels.md has the figures)."""
    if not isinstance(arrays, _types.BaseTuple) or not _leaf_types_ok(arrays):
        return None

    def codegen(context, builder, sig, args):
        return _borrow(context, builder, sig.args[0], args[0])

    return arrays(arrays), codegen


def _part_row_py(part, i):
    if isinstance(part, np.ndarray):
        return part[i]
    return type(part)(*(_part_row_py(f, i) for f in part))


def part_row(part, i):
    """Robot ``i``'s part of a fleet's stacked part (row views, recursively through named tuples of parts)."""
    return _part_row_py(part, i)


def _row_source(ty, expr: str, names: dict) -> str:
    """Source of the expression building robot i's value of type ``ty`` from ``expr`` (its fleet value)."""
    if isinstance(ty, _types.Array):
        return f"{expr}[i]"
    cls = getattr(ty, "instance_class", tuple)
    key = f"C{len(names)}"
    names[key] = cls
    items = ", ".join(_row_source(t, f"{expr}[{k}]", names) for k, t in enumerate(ty))
    return f"{key}({items})" if cls is not tuple else f"({items},)"


@_overload(part_row, jit_options={"nogil": True})
def _part_row_impl(part, i):
    if not _leaf_types_ok(part) or isinstance(part, _types.Array):
        return None
    names: dict = {}
    body = _row_source(part, "part", names)
    scope = dict(names)
    exec(f"def impl(part, i):\n    return {body}\n", scope)  # noqa: S102 - generated from the part's type only
    return scope["impl"]


if _numba_config.DISABLE_JIT:
    def borrowed(arrays):  # noqa: F811 (plain Python has no reference counts to save)
        return arrays


def stack_parts(parts: list, shared: dict | None = None):
    """One part (or named tuple of parts) of the same class holding every robot's arrays stacked along a leading
    axis, C-contiguous. An array shared by two parts of a robot (the same object) stays one array in the
    stack; ``shared`` maps id(robot 0's array) → its stack (filled here)."""
    shared = {} if shared is None else shared
    first = parts[0]
    if isinstance(first, np.ndarray):
        key = id(first)
        if key not in shared:
            shared[key] = np.ascontiguousarray(np.stack([np.asarray(p) for p in parts]))
        return shared[key]
    return type(first)(*(stack_parts([p[k] for p in parts], shared) for k in range(len(first))))


@njit
def estimate_into(a, o_p, o_v, o_q, o_w, p, v, q, w):
    """p, v, q, ω (3, 3, 4, 3) from the array ``a`` at the offsets given (an estimate's or a state's layout)."""
    for i in range(3):
        p[i] = a[o_p + i]
        v[i] = a[o_v + i]
        w[i] = a[o_w + i]
    for i in range(4):
        q[i] = a[o_q + i]


def part_kinds(part) -> tuple:
    """The classes of a (nested) part, for grouping robots that can share a fleet."""
    if isinstance(part, np.ndarray):
        return ()
    return (type(part).__name__, *(k for f in part for k in part_kinds(f)))


# ---- the quadrotor's onboard parts: the generic steps its loop calls ---------------------------------------
controller_step = Stub("controller_step", """controller_step(ctrl, ref, x, t, dt, mass, J, T_min, T_max, landed,
sat_flags, wrench, out, R) -> V: one control step of the controller part ``ctrl`` on the state ``x`` (13: p, v, q,
ω as the plant's state) following the reference part ``ref``; writes the wrench [T, τ] (N, N·m, body FRD) and
returns the Lyapunov value V (0 where the law has none). ``out`` and ``R`` (3, 3) are work arrays.""")
reference_begin = Stub("reference_begin", "reference_begin(ref): before a control step (a reference model's jet).")
reference_end = Stub("reference_end", "reference_end(ref, dt): after a control step (a reference model's step).")
reference_sample = Stub("reference_sample", """reference_sample(ref, t, dt, p, v): the reference's jet in
``ref.jet`` for a controller that does not fuse the reference into its law (the path's timing law advances).""")
source_begin = Stub("source_begin", "source_begin(src): at the start of a loop call (caches rebuilt).")
source_update = Stub("source_update", """source_update(src, t, dt, landed): one physics step of the state source
``src`` on the sensor samples in its arrays (``landed``: the land detector's flag).""")
source_holds = Stub("source_holds", """source_holds(src, t) -> bool: the rotor commands are held (navigation
aligning).""")
source_measure = Stub("source_measure", "source_measure(src, x): the state the controller flies on into x (13).")
source_log = Stub("source_log", """source_log(src) -> (p, v, q, degraded): the source's estimate as the log
records it (raw: before a first mocap sample, its zeros).""")
source_estimate = Stub("source_estimate", """source_estimate(src, x, p, v, q, w): what the onboard computer
believes into p, v, q, w (the plant's state ``x`` where the source has none yet).""")
sensors_sample = Stub("sensors_sample", """sensors_sample(sensors, x, spec_force, t, step, control_now): the
simulator samples the sensors from the plant's true state ``x`` and specific force into the source's sample
arrays (the ones the onboard step reads).""")
