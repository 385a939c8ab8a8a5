"""The spec sections for wheeled robots: ``plant_constraints`` (natural constraints that the plant
enforces itself, e.g. no slip) and ``actuators`` (the input matrix ``B(q)``, limits, names).

This module only parses and checks names and shapes; the reader of :mod:`ukgen.spec.loader`
passes itself in (its ``_field``/``_vector``/``_constant``/``_constraints`` helpers), so there is
no import of the loader here. Mathematical checks (rank of ``[B, A_n^T]``, limits > 0 at the
nominal parameters) happen in :mod:`ukgen.symbolic.model`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ukgen.core.errors import SpecError
from ukgen.spec.yamlnode import Node

#: kinds a plant constraint may take (ideal constraints: velocity rows, holonomic servo rows)
PLANT_KINDS = ("velocity", "servo")
ANTI_WINDUP = ("freeze", "none")


@dataclass
class ActuatorSpec:
    """``actuators:``: the generalised force is ``B u`` (B: n x m Fields), ``|u_j| <= limits[j]``."""

    B: list[list[Any]]  # n x m Fields
    names: list[str]
    limits: list[Any] | None  # m constant Fields, or None (no saturation)
    loc: Any
    path: str
    #: formation shorthand (ukgen.spec.unicycle): coordinate -> its reference-point expression,
    #: each robot's two position coordinates, constant fields that must be > 0 (with the reason)
    points: dict[str, Any] = field(default_factory=dict)
    robot_coords: list[list[str]] = field(default_factory=list)
    positive: list[tuple[Any, str]] = field(default_factory=list)

    @property
    def m(self) -> int:
        return len(self.names)


def read_plant_constraints(reader: Any, node: Node | None, control: list[Any]) -> list[Any]:
    """The ``plant_constraints`` list (ConstraintSpec objects, kinds velocity/servo only); a name
    or a row that is also a control constraint is an error."""
    out = list(getattr(reader, "formation_natural", []))  # the shorthand's no-slip rows
    if node is not None and node.value is not None:
        out += reader._constraints(node)
    names = {c.name: c for c in control}
    for pc in out:
        if pc.kind not in PLANT_KINDS:
            raise SpecError(f"plant constraint {pc.name!r}: kind {pc.kind!r} is not a natural constraint "
                            f"(allowed: {', '.join(PLANT_KINDS)})", pc.loc, pc.path)
        if pc.name in names:
            raise SpecError(f"plant constraint {pc.name!r} has the name of a control constraint (a row is "
                            "either enforced by nature or by the controller, not both)", pc.loc, pc.path)
        for cc in control:
            if cc.kind == pc.kind and _same_fields(cc.fields, pc.fields):
                raise SpecError(f"plant constraint {pc.name!r} is also the control constraint {cc.name!r} "
                                "(nature already enforces it: remove it from 'constraints')", cc.loc, cc.path)
    return out


def _same_fields(a: dict, b: dict) -> bool:
    def key(v: object) -> object:
        if isinstance(v, list):
            return tuple(key(x) for x in v)
        return getattr(v, "expr", v)
    return a.keys() == b.keys() and all(key(a[k]) == key(b[k]) for k in a)


def read_actuators(reader: Any, node: Node | None, n: int) -> ActuatorSpec | None:
    """``actuators: {B: n x m matrix, limits: number | [m], names: [m]}``."""
    shorthand = getattr(reader, "formation_actuators", None)
    if shorthand is not None:
        if node is not None:
            raise node.error("a formation with robot models defines its actuators itself: remove 'actuators'")
        return shorthand
    if node is None or node.value is None:
        return None
    m = node.mapping(required=["B"], optional=["limits", "names"])
    names_qt = reader.Q + reader.P + ["t"]
    rows = m["B"].seq(min_len=1)
    if len(rows) != n:
        raise m["B"].error(f"B has {len(rows)} rows: it must be n x m with n = {n} (one row per coordinate)")
    B: list[list[Any]] = []
    width: int | None = None
    for rn in rows:
        if not rn.is_seq():
            raise rn.error("each row of B must be a list of expressions")
        cells = rn.seq(min_len=1)
        if width is None:
            width = len(cells)
        elif len(cells) != width:
            raise rn.error(f"row of B has {len(cells)} entries, the first row has {width} (B must be n x m)")
        B.append([reader._field(c, names_qt) for c in cells])
    assert width is not None
    if width > 4 * n:
        raise m["B"].error(f"B has {width} columns for {n} coordinates: at most 4 n inputs (see 'Limits')")
    if "names" in m:
        nn = m["names"].seq(length=width)
        names = []
        for x in nn:
            nm = x.identifier("input name")
            reader._check_name(nm, x, "input")
            if nm in names:
                raise x.error(f"duplicate input name {nm!r}")
            names.append(nm)
    else:
        names = [f"u{j + 1}" for j in range(width)]
    limits = None
    if "limits" in m:
        ln = m["limits"]
        limits = [reader._constant(x) for x in ln.seq(length=width)] if ln.is_seq() else [reader._constant(ln)] * width
    return ActuatorSpec(B, names, limits, node.loc, node.path)


def read_anti_windup(node: Node | None) -> str:
    """``controller.anti_windup``: ``freeze`` (default: the adaptive growth term is frozen while the
    inputs saturate) or ``none``."""
    if node is None:
        return "freeze"
    value = node.string()
    if value not in ANTI_WINDUP:
        raise node.error(f"anti_windup must be one of {', '.join(ANTI_WINDUP)}, got {value!r}")
    return value
