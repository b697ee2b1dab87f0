"""A ground-robot controller as a part (``core.parts``): a named tuple ``(gains, mem, out)`` of its own class,
and ``ugv_control(ctrl, meas, ref, dt)``, which runs the law of the part's class for one controller tick
(interface of the laws: ``ugv_kanayama``'s docstring). Each controller module declares its class with
``controller_part`` and its code with ``@implements(ugv_control, Cls)``; the registry (``robot_kinds``,
the ground kind's ``controllers``) names its parameters class, whose ``part()`` builds the part.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from swarmgnc.core.parts import part_function

FIELDS = ("gains", "mem", "out")  # gains: params.to_array(); mem (the law's MEMORY layout): zeros at start; out (OUT.size,)


def controller_part(name: str, module: str):
    """The named-tuple class ``name`` of a ground controller's part (``gains``, ``mem``, ``out``), defined in
    ``module`` (the caller's ``__name__``: the class must be importable from there, or the kernel cache, which
    pickles it by reference, would take it for a new class in every process and compile again)."""
    return namedtuple(name, FIELDS, module=module)


def new_part(cls, params, memory=None):
    """A fresh part of class ``cls`` for the parameters ``params`` (zero memory laid out by ``memory``, none
    without; zero held command)."""
    from swarmgnc.control.ugv_kanayama import OUT  # the controllers' interface (imports this module)

    return cls(np.ascontiguousarray(params.to_array(), dtype=float), np.zeros(0 if memory is None else memory.size),
               np.zeros(OUT.size))


@part_function
def ugv_control(ctrl, meas, ref, dt):
    """One controller tick: meas [x, y, ψ, ω], ref [x_d, y_d, ψ_d, v_d, ω_d], dt the controller period (s);
    writes ``ctrl.out`` = [v_c, ω_c, mode, V] and updates ``ctrl.mem``."""
