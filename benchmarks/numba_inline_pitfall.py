"""Two ways numba 0.68.1 deletes stores after inlining an overload (the pitfall core.parts works around).

Its dead-code elimination, run after an overload is inlined, keeps ``a.x[i] = v`` only if its alias analysis
ties the tuple ``a`` to an argument. That analysis is one pass over the blocks in their dict order and knows no
call's result: (1) a tuple returned by an intrinsic (``borrow``) is tied to nothing; (2) after an inlined
function that inlines an overload, the statements defining ``a`` move to a block visited after the loop using
it. Either way ``omega`` keeps its 5s ("WRONG"). core.parts registers its intrinsics' results as aliases of
their argument and inlines glue as overloads (``inline_glue``); both fixes are shown ("ok").

    python benchmarks/numba_inline_pitfall.py
"""

from collections import namedtuple

import numba
import numpy as np
from numba.core import ir_utils
from numba.extending import intrinsic, overload

Ob = namedtuple("Ob", "flag al")
Al = namedtuple("Al", "omega")


def touch(flag):
    pass


@overload(touch, inline="always")
def _touch(flag):
    def impl(flag):
        flag[0] += 1.0
    return impl


@intrinsic
def own(typingctx, tup):  # a stand-in for core.parts.borrow: the same tuple back
    def codegen(context, builder, sig, args):
        context.nrt.incref(builder, sig.args[0], args[0])
        return args[0]
    return tup(tup), codegen


def begin(ob):
    touch(ob.flag)


def stop(ob):
    al = ob.al
    for i in range(al.omega.shape[0]):
        al.omega[i] = 0.0


def as_overload(fn):
    def stub(ob):
        pass
    overload(stub, inline="always")(lambda ob: fn)
    return stub


def run(how, tick):
    ob = Ob(np.zeros(1), Al(np.full(4, 5.0)))
    tick(ob)
    print(f"{how:42s}", "ok" if not ob.al.omega.any() else f"WRONG: omega = {ob.al.omega}")


for how, wrap in (("(2) glue by njit(inline='always')", numba.njit(inline="always")),
                  ("(2) glue inlined as overloads", as_overload), ("(2) glue called", numba.njit)):
    b, s = wrap(begin), wrap(stop)
    run(how, numba.njit(lambda ob: (b(ob), s(ob))))


def intrinsic_tick(ob):
    ob = own(ob)
    touch(ob.flag)
    for i in range(4):
        ob.al.omega[i] = 0.0


run("(1) stores through an intrinsic's result", numba.njit(intrinsic_tick))
ir_utils.alias_func_extensions[("own", __name__)] = (
    lambda lhs, args, alias_map, arg_aliases: ir_utils._add_alias(lhs, args[0].name, alias_map, arg_aliases))
run("(1) the same, its result declared an alias", numba.njit(intrinsic_tick))
