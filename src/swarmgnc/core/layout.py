"""Array layouts declared once: a part's parameters, state, work space or log row as named fields of a flat
float64 array, with the offsets generated from the declaration.

A compiled kernel reads a layout as a global named tuple of ints, which numba freezes into constants, so
``s[ATT.bias + 1]`` costs what ``s[5]`` costs; Python code uses the same object to pack, unpack and name the
columns (log files, MCAP fields, tables). No index constant is written by hand::

    ATT = Layout("attitude_state", q=WXYZ, bias=XYZ, time=1)
    ATT.q, ATT.bias, ATT.time, ATT.size         # 0, 4, 7, 8
    ATT.columns()                               # ['q.w', 'q.x', 'q.y', 'q.z', 'bias.x', ..., 'time']
    s = ATT.zeros(); ATT.view(s)["bias"][:] = 1

A parameter dataclass gets its layout from its fields (``params_layout``) and is packed by name (``pack``).
"""

from __future__ import annotations

import dataclasses
import keyword
from collections import namedtuple

import numpy as np

XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")
NE = ("n", "e")

# names a layout's fields cannot take: the offsets' tuple has these already, or Python does
_RESERVED = {"size", "count", "index", "columns", "view", "zeros", "width_of", "span_of", "field_names"}


def _components(name: str, spec) -> tuple[str, ...]:
    """The component labels of one field: an int n gives n labels (none for n == 1), a tuple its own."""
    if isinstance(spec, bool):
        raise TypeError(f"layout field {name!r}: width must be an int or a tuple of labels, got {spec!r}")
    if isinstance(spec, int):
        if spec < 1:
            raise ValueError(f"layout field {name!r}: width must be >= 1, got {spec}")
        return ("",) if spec == 1 else tuple(str(i) for i in range(spec))
    labels = tuple(str(s) for s in spec)
    if not labels or len(set(labels)) != len(labels):
        raise ValueError(f"layout field {name!r}: labels must be distinct and non-empty, got {spec!r}")
    return labels


class _LayoutMethods:
    """The Python side of a layout (numba sees only the ints)."""

    __slots__ = ()
    _name: str
    _widths: dict
    _labels: dict

    def width_of(self, field: str) -> int:
        return self._widths[field]

    def span_of(self, field: str) -> slice:
        start = getattr(self, field)
        return slice(start, start + self._widths[field])

    def field_names(self) -> tuple[str, ...]:
        return tuple(self._widths)

    def columns(self, prefix: str = "") -> list[str]:
        """One name per array element: ``field`` for a scalar, ``field.label`` for a vector's components."""
        out = []
        for f, labels in self._labels.items():
            out += [f"{prefix}{f}" if lab == "" else f"{prefix}{f}.{lab}" for lab in labels]
        return out

    def zeros(self, *leading: int) -> np.ndarray:
        return np.zeros((*leading, self.size))

    def view(self, array: np.ndarray) -> dict[str, np.ndarray]:
        """Each field of ``array`` (last axis laid out by this layout) as a view: scalars as (...,) arrays."""
        if array.shape[-1] != self.size:
            raise ValueError(f"{self._name}: expected {self.size} values on the last axis, got {array.shape[-1]}")
        out = {}
        for f, w in self._widths.items():
            start = getattr(self, f)
            out[f] = array[..., start] if w == 1 else array[..., start:start + w]
        return out

    def __repr__(self) -> str:
        body = ", ".join(f"{f}={getattr(self, f)}" + (f":{w}" if w > 1 else "") for f, w in self._widths.items())
        return f"Layout {self._name}({body}; size={self.size})"


def Layout(name: str, **fields) -> tuple:  # noqa: N802 - it reads as a type at the call sites
    """A layout named ``name`` with fields in the order given, each an int width or a tuple of component
    labels (``XYZ``, ``WXYZ``). Returns an immutable named tuple of the fields' offsets and ``size``."""
    if not fields:
        raise ValueError(f"layout {name!r}: no fields")
    widths, labels, offsets = {}, {}, []
    at = 0
    for f, spec in fields.items():
        if f in _RESERVED or f.startswith("_") or keyword.iskeyword(f):
            raise ValueError(f"layout {name!r}: {f!r} cannot be a field name")
        labels[f] = _components(f, spec)
        widths[f] = len(labels[f])
        offsets.append(at)
        at += widths[f]
    return _layout(name, dict(zip(fields, offsets)), at, widths, labels)


def _layout(name: str, offsets: dict, size: int, widths: dict, labels: dict, parts: dict | None = None) -> tuple:
    """The layout object: a named tuple of ``offsets`` (field → offset; aliases beside the columns' fields) and
    ``size``; ``widths`` and ``labels`` name the columns, ``parts`` the offsets a ``concat`` passes on."""
    base = namedtuple(f"{name}_offsets", [*offsets, "size"])
    cls = type(f"{name}_layout", (_LayoutMethods, base), {"__slots__": (), "_name": name, "_widths": widths,
                                                          "_labels": labels, "_parts": parts or {}})
    return cls(*offsets.values(), size)


def concat(name: str, **parts) -> tuple:
    """A layout made of other layouts (or widths) one after another: each part's field holds its offset.
    ``L.part + SUB.field`` then addresses a field of a part; a part that is itself a ``concat`` also gives its
    own parts' offsets as ``part_sub`` (``GS.nav_est``), so nested packings need no derived constants."""
    base = Layout(name, **{k: (v.size if hasattr(v, "_widths") else v) for k, v in parts.items()})
    aliases = {}
    for k, v in parts.items():
        for sub, offset in getattr(v, "_parts", {}).items():  # a plain Layout passes none on
            alias = f"{k}_{sub}"
            if alias in parts or alias in aliases:
                raise ValueError(f"layout {name!r}: {alias!r} names both a part and a part of {k!r}")
            aliases[alias] = getattr(base, k) + offset
    offsets = {**{k: getattr(base, k) for k in parts}, **aliases}
    return _layout(name, offsets, base.size, base._widths, base._labels, parts=offsets)


# ---------------------------------------------------------------------------------------------- parameters


def _field_width(f: dataclasses.Field) -> int | None:
    """How many floats a dataclass field packs into: 1 for a number or flag, the declared or default length
    for a tuple, None for what is not numeric (a name)."""
    if "width" in f.metadata:
        return f.metadata["width"]
    kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    if kind in ("str", "Optional[str]", "str | None"):
        return None
    if f.default is not dataclasses.MISSING and isinstance(f.default, (tuple, list)):
        return len(f.default)
    if kind.startswith("tuple"):
        raise TypeError(f"{f.name}: a tuple field needs a default or metadata={{'width': n}} to be laid out")
    return 1


def params_layout(cls, name: str | None = None, labels: dict | None = None) -> tuple:
    """The layout of a parameter dataclass: its numeric fields in declaration order (strings left out).
    ``labels`` may name a vector field's components, e.g. ``{"inertia": XYZ}``."""
    labels = labels or {}
    spec = {}
    for f in dataclasses.fields(cls):
        w = _field_width(f)
        if w is not None:
            spec[f.name] = labels.get(f.name, w)
    return Layout(name or cls.__name__, **spec)


def pack(layout, obj, out: np.ndarray | None = None, **values) -> np.ndarray:
    """``obj``'s attributes named as ``layout``'s fields into a float64 array (``out`` if given), flags as
    1.0/0.0; a field given in ``values`` (a converted unit, a code for a name) takes that value instead."""
    unknown = set(values) - set(layout._widths)
    if unknown:
        raise ValueError(f"{layout._name}: no field {sorted(unknown)[0]!r}")
    a = np.zeros(layout.size) if out is None else out
    for f, w in layout._widths.items():
        value = values[f] if f in values else getattr(obj, f)
        start = getattr(layout, f)
        if w == 1:
            a[start] = float(value)
        else:
            flat = np.asarray(value, dtype=float).ravel()
            if flat.size != w:
                raise ValueError(f"{layout._name}.{f}: expected {w} values, got {flat.size}")
            a[start:start + w] = flat
    return a


def unpack(layout, array: np.ndarray) -> dict[str, float | tuple]:
    """The inverse of ``pack`` as a dict (vectors as tuples of floats)."""
    out = {}
    for f, v in layout.view(np.asarray(array, dtype=float)).items():
        out[f] = float(v) if np.ndim(v) == 0 else tuple(float(x) for x in v)
    return out

