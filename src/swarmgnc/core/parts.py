"""Robots built from parts (issue 11, item 2), for every robot kind: a part is a named tuple of its own class
holding its arrays (``BsController(gains, mem, out)``); a robot is a named tuple of parts; compiled code picks a
part's code by its class when it is typed, so a part a robot does not have is never compiled.

- ``part_function``: decorates a stub ``f(part, ...)``; ``implements(f, Cls)`` decorates ``f``'s code for parts
  of class ``Cls`` (``implements(f, A, B)``: for a first argument of class A with a second of class B, as a
  controller whose law depends on its reference's kind). Compiled callers see one
  ``numba.extending.overload`` per registration, inlined at numba's level (numba chooses when it types the
  caller; the caller's machine code is cached across processes, which a function passed as a first-class
  argument is not); plain Python (``NUMBA_DISABLE_JIT=1``) dispatches on the classes of the arguments.
- ``stack(trees)``: a fleet's block, each array of the robots' trees stacked (robot index first); an array a
  robot's parts share (the same object in two places) stays one array in the block. ``tree_map``,
  ``signature`` (the classes, shapes, dtypes and sharing a block needs equal), ``row_views``.
- ``entry_point(kernel, *args)``: a kernel's compiled code for fixed argument types, without the dispatcher.
- ``borrow(tree)`` (compiled): the same arrays without owners (no reference counts on their views).
- ``rows(tree, i)`` (compiled): robot ``i``'s row of every array of a block, as borrowed views (no owner: no
  reference counts); only for views that do not outlive the call.

Callers borrow their parts (``rows`` in a fleet kernel, ``borrow``): a part's code makes views of its arrays on
every step, and on owned arrays each view costs an atomic reference count up and down.

A numba pitfall (docs/dev/architecture.md, "A numba pitfall"; benchmarks/numba_inline_pitfall.py): after it
inlines an overload, numba deletes a store ``a.x[i] = v`` whose tuple ``a`` its alias analysis cannot tie to an
argument. Hence the results of ``rows`` and ``borrow`` are declared aliases of their argument (below), and glue
that calls part functions is inlined as an overload (``inline_glue``), never with ``njit(inline="always")``.
"""

from __future__ import annotations

import inspect
import sys

import numpy as np
from numba import types
from numba.core import cgutils
from numba.core import config as _numba_config
from numba.core.ir_utils import _add_alias, alias_func_extensions
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array

from swarmgnc.core import jit

_JIT_OPTIONS = {"nogil": True}


def part_function(stub):
    """Decorator: ``stub(part, ...)`` runs the code registered for the class of ``part`` (and of the arguments
    after it, for code registered on several classes) with ``implements``."""
    impls = {}  # (class of the first argument, ...) -> code

    def dispatch(*args):
        for classes, impl in impls.items():
            if all(type(a) is c for a, c in zip(args, classes)):
                return impl(*args)
        raise TypeError(f"{stub.__name__}: no code for a part of class {type(args[0]).__name__}")

    dispatch.__name__ = dispatch.__qualname__ = stub.__name__
    dispatch.__module__ = stub.__module__
    dispatch.__doc__ = stub.__doc__
    dispatch.__signature__ = inspect.signature(stub)
    dispatch.impls = impls
    return dispatch


def implements(stub, *classes):
    """Decorator: the function below is ``stub``'s code for arguments of classes ``classes`` (the first, or the
    first few, arguments; same argument names as the stub)."""
    if not classes:
        raise TypeError(f"implements({stub.__name__}): name the part class(es)")

    def register(impl):
        for cls in classes:
            if getattr(sys.modules.get(cls.__module__), cls.__name__, None) is not cls:
                # the kernel cache pickles a part's class by reference: elsewhere it is a new class in every process
                raise TypeError(f"{cls.__name__}: a part class must be importable as {cls.__module__}.{cls.__name__}")
        if list(inspect.signature(impl).parameters) != list(stub.__signature__.parameters):
            raise TypeError(f"{impl.__name__}: arguments must be those of {stub.__name__}{stub.__signature__}")
        if classes in stub.impls:
            raise TypeError(f"{stub.__name__}: code for {', '.join(c.__name__ for c in classes)} registered twice")
        stub.impls[classes] = impl
        if not _numba_config.DISABLE_JIT:
            def typer(*args):
                ok = all(getattr(a, "instance_class", None) is c for a, c in zip(args, classes))
                return impl if ok else None

            typer.__signature__ = stub.__signature__  # numba checks the code's arguments against it
            # inlined at numba's level: a part's code is glue around its kernels (compiled once each), and a call
            # would pass the part's arrays field by field on every step
            overload(stub, jit_options=_JIT_OPTIONS, inline="always")(typer)
        return impl

    return register


def inline_glue(fn):
    """Decorator for glue code that calls part functions (``onboard_step``): compiled callers inline it as an
    overload (numba's typed inliner), as they inline the part code it calls. Not ``njit(inline="always")``: with
    numba 0.68.1 a function inlined that way which itself calls an inlined overload can lose statements of
    the code inlined after it (docs/dev/architecture.md, "A numba pitfall"). Python callers call it through a
    compiled function of their own (or, with NUMBA_DISABLE_JIT, as Python)."""
    if _numba_config.DISABLE_JIT:
        return fn

    def stub(*args):
        raise TypeError(f"{fn.__name__}: compiled glue, call it from compiled code")

    stub.__name__ = stub.__qualname__ = fn.__name__
    stub.__module__ = fn.__module__
    stub.__doc__ = fn.__doc__
    stub.__signature__ = inspect.signature(fn)

    def typer(*args):
        return fn

    typer.__signature__ = stub.__signature__
    overload(stub, jit_options=_JIT_OPTIONS, inline="always")(typer)
    return stub


def is_tree(obj) -> bool:
    return isinstance(obj, tuple)


def tree_map(fn, tree):
    """The same (named) tuple structure with ``fn(array)`` at each leaf."""
    if not is_tree(tree):
        return fn(tree)
    items = [tree_map(fn, x) for x in tree]
    return type(tree)(*items) if hasattr(tree, "_fields") else tuple(items)


def leaves(tree) -> list:
    if not is_tree(tree):
        return [tree]
    return [a for x in tree for a in leaves(x)]


def _shapes(tree) -> tuple:
    if not is_tree(tree):
        a = np.asarray(tree)
        return (a.shape, a.dtype.str)
    return (type(tree).__name__, tuple(_shapes(x) for x in tree))


def _sharing(tree) -> tuple:
    """For each leaf, the index of the first leaf that is the same array (its own index if none)."""
    first: dict[int, int] = {}
    return tuple(first.setdefault(id(a), k) for k, a in enumerate(leaves(tree)))


def signature(tree) -> tuple:
    """What robots of one block must share: the part classes, every array's shape and dtype, which arrays
    are one."""
    return (_shapes(tree), _sharing(tree))


def stack(trees):
    """One block from equal-signature trees: each leaf the C-contiguous stack of the robots' arrays (an array
    shared within a robot's tree stacked once, and shared likewise in the block)."""
    first = trees[0]
    if any(signature(t) != signature(first) for t in trees):
        raise ValueError("stack: the robots' parts differ in class, array shapes or shared arrays")
    done: dict[int, np.ndarray] = {}

    def build(items):
        if not is_tree(items[0]):
            key = id(items[0])
            if key not in done:
                done[key] = np.ascontiguousarray(np.stack([np.asarray(a) for a in items]))
            return done[key]
        out = [build([t[k] for t in items]) for k in range(len(items[0]))]
        return type(items[0])(*out) if hasattr(items[0], "_fields") else tuple(out)

    return build(list(trees))


def row_views(block, i: int):
    """Robot ``i``'s tree: a numpy view of row ``i`` of every array of ``block``."""
    return tree_map(lambda a: a[i], block)


_ENTRY_POINTS: dict = {}  # (kernel, the arguments' type keys) -> compiled entry point


def _type_key(value):
    """What numba's ``typeof(value)`` depends on, found without building numba types: an array's class, dtype,
    ndim, C/F contiguity and writeability; a tuple's class and its items' keys; a scalar's numba type."""
    if isinstance(value, np.ndarray):
        flags = value.flags
        return type(value), value.dtype, value.ndim, flags.c_contiguous, flags.f_contiguous, flags.writeable
    if isinstance(value, tuple):
        return type(value), tuple([_type_key(x) for x in value])
    from numba import typeof

    return typeof(value)


def entry_point(kernel, *args):
    """``kernel``'s compiled code for the types of ``args`` (compiled or loaded from the cache now), callable
    with arguments of those types: it skips the dispatcher's type resolution, which numba does in Python for a
    named tuple on every call (a fleet's parts: microseconds per call). Found again by a key of the arguments'
    types (``_type_key``): numba's typing of a robot's ~40 arrays was most of a new robot's first call
    (docs/dev/kernels.md, "Speed against 648d3f2")."""
    if _numba_config.DISABLE_JIT:
        return kernel
    key = (kernel, tuple([_type_key(a) for a in args]))
    call = _ENTRY_POINTS.get(key)
    if call is None:
        from numba import typeof

        sig = tuple(typeof(a) for a in args)
        if sig not in kernel.overloads:  # (compile() looks in the disk cache first: what another process saved)
            with jit.compile_lock(f"{kernel.py_func.__module__}.{kernel.py_func.__qualname__}{sig}"):
                kernel.compile(sig)
        call = _ENTRY_POINTS[key] = kernel.overloads[sig].entry_point
    return call


def _row_type(ty):
    if isinstance(ty, types.Array):
        if ty.ndim < 2 or ty.layout != "C":
            return None
        return ty.copy(ndim=ty.ndim - 1, layout="C")
    if isinstance(ty, types.BaseTuple):
        items = [_row_type(t) for t in ty.types]
        if any(t is None for t in items):
            return None
        return types.BaseTuple.from_types(items, getattr(ty, "instance_class", tuple))
    return None


def _row_value(context, builder, ty, rowty, value, i):
    if isinstance(ty, types.Array):
        src = make_array(ty)(context, builder, value=value)
        shape = cgutils.unpack_tuple(builder, src.shape)
        strides = cgutils.unpack_tuple(builder, src.strides)
        data = cgutils.pointer_add(builder, src.data, builder.mul(i, strides[0]))
        dst = make_array(rowty)(context, builder)
        context.populate_array(dst, data=data, shape=cgutils.pack_array(builder, shape[1:]),
                               strides=cgutils.pack_array(builder, strides[1:]), itemsize=src.itemsize, meminfo=None)
        return dst._getvalue()
    out = context.get_constant_undef(rowty)
    for k, (t, rt) in enumerate(zip(ty.types, rowty.types)):
        item = _row_value(context, builder, t, rt, builder.extract_value(value, k), i)
        out = builder.insert_value(out, item, k)
    return out


@intrinsic
def rows(typingctx, tree, i):
    """Row ``i`` of every C-contiguous array (ndim ≥ 2) of a (named) tuple tree, borrowed; no bounds check."""
    rowty = _row_type(tree)
    if rowty is None or not isinstance(i, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        index = context.cast(builder, args[1], sig.args[1], types.intp)
        return _row_value(context, builder, sig.args[0], sig.return_type, args[0], index)

    return rowty(tree, i), codegen


def _borrowed_value(context, builder, ty, value):
    if isinstance(ty, types.Array):
        src = make_array(ty)(context, builder, value=value)
        dst = make_array(ty)(context, builder)
        context.populate_array(dst, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                               meminfo=None)
        return dst._getvalue()
    out = context.get_constant_undef(ty)
    for k, t in enumerate(ty.types):
        out = builder.insert_value(out, _borrowed_value(context, builder, t, builder.extract_value(value, k)), k)
    return out


def _all_arrays(ty) -> bool:
    if isinstance(ty, types.Array):
        return True
    return isinstance(ty, types.BaseTuple) and all(_all_arrays(t) for t in ty.types)


@intrinsic
def borrow(typingctx, tree):
    """The same tree of arrays without owners: views and calls on them count no references (the caller keeps
    the arrays alive for the call)."""
    if not _all_arrays(tree):
        return None

    def codegen(context, builder, sig, args):
        return _borrowed_value(context, builder, sig.args[0], args[0])

    return tree(tree), codegen


def _result_aliases_first_argument(lhs, args, alias_map, arg_aliases):
    _add_alias(lhs, args[0].name, alias_map, arg_aliases)


# numba's dead-code elimination (run after it inlines an overload) keeps a store ``a.x[i] = v`` only if its
# alias analysis ties ``a`` to an argument; a call's result is tied to nothing unless told, and without this
# stores through borrowed parts were deleted (benchmarks/numba_inline_pitfall.py)
for _fn in (rows, borrow):
    alias_func_extensions[(_fn._name, __name__)] = _result_aliases_first_argument

if _numba_config.DISABLE_JIT:
    def rows(tree, i):  # noqa: F811 (plain Python: numpy views)
        return row_views(tree, i)

    def borrow(tree):  # noqa: F811
        return tree
