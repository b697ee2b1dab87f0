"""The numba inlining pitfall core.parts avoids (numba 0.68.1): a function inlined with njit(inline="always")
that itself calls an inlined overload, followed by another njit(inline="always") function with a loop, loses
that loop's stores: ``omega`` keeps its 5s. Inlined as overloads (core.parts.inline_glue) or called, it is right.

    python benchmarks/numba_inline_pitfall.py   # njit: WRONG ...; overload: ok; call: ok
"""

from collections import namedtuple

import numba
import numpy as np
from numba.extending import overload

Src = namedtuple("Src", "a b")
Al = namedtuple("Al", "omega")
Ob = namedtuple("Ob", "source al")


def src_begin(source):
    pass


@overload(src_begin, inline="always")
def _src_begin(source):
    def impl(source):
        source.b[0] = source.a[0]
    return impl


def _begin(ob):
    src_begin(ob.source)


def _step(ob):
    al = ob.al
    for i in range(al.omega.shape[0]):
        al.omega[i] = 0.0


def as_overload(fn):
    def stub(ob):
        pass
    overload(stub, inline="always")(lambda ob: fn)
    return stub


for how, wrap in (("njit", numba.njit(inline="always")), ("overload", as_overload), ("call", numba.njit)):
    begin, step = wrap(_begin), wrap(_step)

    @numba.njit
    def tick(ob):
        begin(ob)
        step(ob)

    ob = Ob(Src(np.zeros(1), np.zeros(1)), Al(np.full(4, 5.0)))
    tick(ob)
    print(f"{how:8s}", "ok" if not ob.al.omega.any() else f"WRONG: omega = {ob.al.omega} (should be zeros)")
