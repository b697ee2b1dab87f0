"""core.parts: code chosen by a part's class when the caller is typed, fleets stacked and read row by row."""

from collections import namedtuple

import numpy as np
import pytest

from swarmgnc.core.jit import njit
from swarmgnc.core.parts import (
    borrow, entry_point, implements, inline_glue, part_function, row_views, rows, signature, stack)

Doubler = namedtuple("Doubler", "x out")
Adder = namedtuple("Adder", "x y out")
Robot = namedtuple("Robot", "part state")


@part_function
def apply(part, gain):
    """out = f(x) by the part's class."""


@implements(apply, Doubler)
def _apply_doubler(part, gain):
    for i in range(part.x.shape[0]):
        part.out[i] = 2.0 * gain * part.x[i]


@implements(apply, Adder)
def _apply_adder(part, gain):
    for i in range(part.x.shape[0]):
        part.out[i] = gain * (part.x[i] + part.y[i])


@njit
def _run(robot, gain):
    part = robot.part  # by attribute: never unpacked from a tuple (core.parts)
    apply(part, gain)
    robot.state[0] += part.out[0]


@njit
def _fleet(block, gain):
    for i in range(block.state.shape[0]):
        _run(rows(block, i), gain)


def _doubler(x):
    return Robot(Doubler(np.array([x, 1.0]), np.zeros(2)), np.zeros(1))


def test_each_class_runs_its_own_code_compiled_and_in_python():
    d, a = _doubler(3.0), Robot(Adder(np.array([3.0, 1.0]), np.array([0.5, 0.0]), np.zeros(2)), np.zeros(1))
    _run(d, 2.0)
    _run(a, 2.0)
    assert d.part.out.tolist() == [12.0, 4.0] and a.part.out.tolist() == [7.0, 2.0]
    assert d.state[0] == 12.0 and a.state[0] == 7.0
    assert len(_run.signatures) == 2  # one specialisation per part class
    py = _doubler(5.0)  # called from Python, the stub dispatches on the class itself
    apply(py.part, 1.0)
    assert py.part.out.tolist() == [10.0, 2.0]
    with pytest.raises(TypeError, match="no code for a part of class Robot"):
        apply(py, 1.0)


def test_code_must_take_the_stubs_arguments():
    with pytest.raises(TypeError, match="arguments must be those of apply"):
        implements(apply, Robot)(lambda part, k: None)


def test_a_fleet_block_is_stacked_and_its_rows_are_the_robots():
    robots = [_doubler(float(i)) for i in range(4)]
    block = stack(robots)
    assert block.part.x.shape == (4, 2) and isinstance(block.part, Doubler)
    _fleet(block, 1.0)
    assert block.state[:, 0].tolist() == [0.0, 2.0, 4.0, 6.0]  # each robot's row, written in place
    views = [row_views(block, i) for i in range(4)]
    views[2].state[0] = -1.0
    assert block.state[2, 0] == -1.0  # numpy row views share the block
    call = entry_point(_fleet, block, 1.0)
    call(block, 1.0)
    assert block.state[:, 0].tolist() == [0.0, 4.0, 3.0, 12.0]


def test_robots_of_other_classes_or_shapes_do_not_stack():
    other = Robot(Adder(np.zeros(2), np.zeros(2), np.zeros(2)), np.zeros(1))
    assert signature(_doubler(1.0)) != signature(other)
    with pytest.raises(ValueError, match="differ"):
        stack([_doubler(1.0), other])
    longer = Robot(Doubler(np.zeros(3), np.zeros(3)), np.zeros(1))
    with pytest.raises(ValueError, match="differ"):
        stack([_doubler(1.0), longer])


def test_part_classes_must_be_importable_where_they_say():
    from collections import namedtuple as nt

    stray = nt("Stray", "x out", module="swarmgnc.core.parts")  # not an attribute there
    with pytest.raises(TypeError, match="importable as swarmgnc.core.parts.Stray"):
        implements(apply, stray)(_apply_doubler)


Gain = namedtuple("Gain", "k")
Offset = namedtuple("Offset", "c")


@part_function
def combine(part, by, out):
    """out = part.x combined with ``by`` by the classes of both."""


@implements(combine, Doubler, Gain)
def _doubler_gain(part, by, out):
    for i in range(out.shape[0]):
        out[i] = 2.0 * part.x[i] * by.k[0]


@implements(combine, Doubler, Offset)
def _doubler_offset(part, by, out):
    for i in range(out.shape[0]):
        out[i] = 2.0 * part.x[i] + by.c[0]


@njit
def _combine(part, by, out):
    combine(part, by, out)


def test_code_chosen_by_the_classes_of_two_arguments():
    d = Doubler(np.array([1.0, 3.0]), np.zeros(2))
    for by, expected in ((Gain(np.array([5.0])), [10.0, 30.0]), (Offset(np.array([5.0])), [7.0, 11.0])):
        compiled, python = np.zeros(2), np.zeros(2)
        _combine(d, by, compiled)
        combine(d, by, python)
        assert compiled.tolist() == expected and python.tolist() == expected
    with pytest.raises(TypeError, match="no code for a part of class Doubler"):
        combine(d, d, np.zeros(2))
    with pytest.raises(TypeError, match="registered twice"):
        implements(combine, Doubler, Gain)(_doubler_gain)


Pair = namedtuple("Pair", "first second")


def test_an_array_two_parts_share_stays_one_array_in_the_block():
    def robot(v):
        shared = np.full(2, v)
        return Pair(Doubler(shared, np.zeros(2)), Adder(np.zeros(2), shared, np.zeros(2)))

    block = stack([robot(1.0), robot(2.0), robot(3.0)])
    assert block.first.x is block.second.y and block.first.x.shape == (3, 2)
    block.first.x[1, 0] = -7.0  # written through one part, read through the other
    assert block.second.y[1, 0] == -7.0
    unshared = Pair(Doubler(np.zeros(2), np.zeros(2)), Adder(np.zeros(2), np.zeros(2), np.zeros(2)))
    assert signature(unshared) != signature(robot(1.0))  # the same shapes, shared otherwise: another block
    with pytest.raises(ValueError, match="shared arrays"):
        stack([robot(1.0), unshared])


Motors = namedtuple("Motors", "omega")
Vehicle = namedtuple("Vehicle", "part motors")


@inline_glue
def _begin(vehicle):
    apply(vehicle.part, 1.0)  # part code inlined into glue inlined into the caller


@inline_glue
def _stop(vehicle):
    motors = vehicle.motors
    for i in range(motors.omega.shape[0]):
        motors.omega[i] = 0.0


@njit
def _begin_then_stop(vehicle):
    _begin(vehicle)
    _stop(vehicle)


def test_glue_inlined_after_glue_that_inlines_part_code_keeps_its_statements():
    # with both glue functions numba.njit(inline="always") the loop's stores are lost (numba 0.68.1;
    # benchmarks/numba_inline_pitfall.py): inline_glue inlines them as overloads
    vehicle = Vehicle(Doubler(np.array([1.0, 2.0]), np.zeros(2)), Motors(np.full(4, 5.0)))
    _begin_then_stop(vehicle)
    assert vehicle.part.out.tolist() == [2.0, 4.0] and vehicle.motors.omega.tolist() == [0.0] * 4
    with pytest.raises(TypeError, match="compiled glue"):
        _stop(vehicle)


@njit
def _store_through_borrowed(vehicle):
    vehicle = borrow(vehicle)  # a call's result: numba's dead-code elimination must know it aliases the argument
    apply(vehicle.part, 1.0)  # an inlined overload: after it numba eliminates stores it cannot tie to an argument
    for i in range(4):
        vehicle.motors.omega[i] = 0.0


def test_stores_through_a_borrowed_tree_survive_inlined_part_code():
    vehicle = Vehicle(Doubler(np.array([1.0, 2.0]), np.zeros(2)), Motors(np.full(4, 5.0)))
    _store_through_borrowed(vehicle)
    assert vehicle.part.out.tolist() == [2.0, 4.0] and vehicle.motors.omega.tolist() == [0.0] * 4


@njit
def _corner(a):
    return a[0, 1]


def test_entry_points_are_found_again_by_the_arguments_types():
    c = np.arange(6.0).reshape(2, 3)
    f = np.asfortranarray(c)
    ro = c.copy()
    ro.flags.writeable = False
    assert entry_point(_corner, c) is entry_point(_corner, c.copy())  # same types: the cached entry point
    # another layout or writeability is another compiled function; each reads its own array right
    assert entry_point(_corner, f) is not entry_point(_corner, c)
    assert entry_point(_corner, ro) is not entry_point(_corner, c)
    assert [entry_point(_corner, a)(a) for a in (c, f, ro, c[:, ::2])] == [1.0, 1.0, 1.0, 2.0]
    robots = [_doubler(float(i)) for i in range(2)]
    block = stack(robots)
    assert entry_point(_fleet, block, 1.0) is entry_point(_fleet, stack(robots), 2.0)
    other = Robot(Adder(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2))), np.zeros((2, 1)))
    assert entry_point(_fleet, other, 1.0) is not entry_point(_fleet, block, 1.0)  # the part's class counts
