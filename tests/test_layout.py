"""core.layout: offsets generated from one declaration, the same in compiled kernels and in Python."""

from dataclasses import dataclass

import numpy as np
import pytest

from swarmgnc.core.jit import njit
from swarmgnc.core.layout import WXYZ, XYZ, Layout, concat, pack, params_layout, unpack

STATE = Layout("test_state", q=WXYZ, bias=XYZ, time=1)


@dataclass
class _Params:
    mass: float
    inertia: tuple = (0.1, 0.2, 0.3)
    armed: bool = True
    name: str = "x"


@njit
def _write(s):
    s[STATE.bias + 2] = 5.0
    s[STATE.time] = STATE.size
    return s[STATE.q]


def test_offsets_columns_and_views():
    assert (STATE.q, STATE.bias, STATE.time, STATE.size) == (0, 4, 7, 8)
    assert STATE.columns() == ["q.w", "q.x", "q.y", "q.z", "bias.x", "bias.y", "bias.z", "time"]
    s = STATE.zeros()
    s[0] = 1.0
    assert _write(s) == 1.0  # the kernel reads the layout as constants
    view = STATE.view(s)
    np.testing.assert_array_equal(view["bias"], [0.0, 0.0, 5.0])
    assert view["time"] == 8.0
    assert s[STATE.span_of("bias")].tolist() == [0.0, 0.0, 5.0]
    with pytest.raises(ValueError, match="expected 8 values"):
        STATE.view(np.zeros(7))


def test_params_pack_by_name_and_back():
    lay = params_layout(_Params, labels={"inertia": XYZ})
    assert lay.field_names() == ("mass", "inertia", "armed")  # the name is not a number: left out
    a = pack(lay, _Params(mass=2.0))
    np.testing.assert_array_equal(a, [2.0, 0.1, 0.2, 0.3, 1.0])
    assert unpack(lay, a) == {"mass": 2.0, "inertia": (0.1, 0.2, 0.3), "armed": 1.0}
    with pytest.raises(ValueError, match="expected 3 values, got 2"):
        pack(lay, _Params(mass=1.0, inertia=(1.0, 2.0)))


def test_concat_addresses_parts():
    whole = concat("whole", state=STATE, extra=2)
    assert (whole.state, whole.extra, whole.size) == (0, 8, 10)


@pytest.mark.parametrize("bad", [dict(size=1), dict(count=2), dict(_x=1), dict(p=0), dict(p=("x", "x"))])
def test_bad_declarations_are_refused(bad):
    with pytest.raises(ValueError):
        Layout("bad", **bad)


def test_concat_gives_the_offsets_of_nested_parts():
    inner = Layout("inner", a=2, b=3)
    mid = concat("mid", x=inner, y=4)
    outer = concat("outer", head=1, m=mid)
    assert (mid.x, mid.y, mid.size) == (0, 5, 9)
    assert (outer.m, outer.m_x, outer.m_y, outer.size) == (1, 1, 6, 10)
    assert outer.field_names() == ("head", "m")  # the aliases name no columns of their own
    assert len(outer.columns()) == outer.size
    with pytest.raises(ValueError, match="names both"):
        concat("clash", m=mid, m_y=1)
