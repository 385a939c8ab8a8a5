"""Formation shorthand for differential-drive robots (``model: unicycle``), mixed with point masses.

A unicycle robot ``i`` has coordinates ``x_i, y_i, th_i``, ``M = diag(m, m, J)``, optional damping
``diag(c, c, c_yaw)`` (on the speed, as the velocity is along the heading, and the yaw rate), the
natural no-slip row ``x' sin th - y' cos th = 0`` and wheel torques ``u = [tau_R, tau_L]`` with

    B = [[cos th / r, cos th / r], [sin th / r, sin th / r], [b / r, -b / r]]

(``r`` wheel radius, ``b`` half axle). ``arrival``, ``band`` and ``servo`` refer to its *reference
point* ``p = (x + L cos th, y + L sin th)`` (``lookahead: L > 0``): in those constraints ``x_i``
and ``y_i`` stand for ``p``. A point-mass robot (``model: point``, the default) has ``x_i, y_i``
and two force inputs ``f_x, f_y`` (B = I). The robots' coordinates are numbered by robot as in
any formation (``x1, y1, th1, x2, y2, ...``). Only ``dim: 2``.
"""
from __future__ import annotations

import math
from typing import Any

from ukgen.spec.actuation import ActuatorSpec
from ukgen.spec.expr import Expr
from ukgen.spec.yamlnode import Node

MODELS = ("point", "unicycle")
LOOKAHEAD_WHY = ("the reference point must lie ahead of the axle (lookahead L > 0). At L = 0 it is the axle's "
                 "centre, which cannot move sideways: its rows and the no-slip row are dependent (the stacked A "
                 "loses rank) and no controller can follow a path with it")
_UNI_REQUIRED = ["name", "model", "mass", "inertia", "wheel_radius", "half_axle", "lookahead", "position"]
_UNI_OPTIONAL = ["torque_limit", "heading", "speed", "yaw_rate", "damping", "yaw_damping"]


def uses_models(node: Node) -> bool:
    """True when a formation's robots name a ``model`` (then this module reads the formation)."""
    robots = node.value.get("robots") if isinstance(node.value, dict) else None
    return isinstance(robots, list) and any(isinstance(r, dict) and "model" in r for r in robots)


def read_model_formation(reader: Any, node: Node, Robot: type, Field: type, ConstraintSpec: type):
    """``(robots, dim, coords, M, C, G, f)`` as the loader's ``_formation``; the natural rows, the
    actuators and the reference points go to ``reader.formation_natural`` and
    ``reader.formation_actuators`` (an :class:`ActuatorSpec` with ``points``)."""
    m = node.mapping(required=["robots"], optional=["dim"])
    dim = m["dim"].integer(2, 3) if "dim" in m else 2
    if dim != 2:
        raise m["dim"].error("unicycle robots move in the plane: use dim: 2")
    rnodes = m["robots"].seq(min_len=1)
    robots: list[Any] = []
    coords: list[str] = []
    diag_m: list[Any] = []
    diag_c: list[Any] = []
    B_cols: list[tuple[int, list[tuple[int, Expr]]]] = []  # per input: [(coordinate index, entry)]
    names: list[str] = []
    limits: list[Any] = []
    limited: list[bool] = []
    natural: list[dict] = []
    points: dict[str, Expr] = {}
    robot_coords: list[list[str]] = []
    positive: list[tuple[Any, str]] = []
    zero = Field(Expr.num(0), node.loc, node.path)
    for i, rn in enumerate(rnodes, start=1):
        kind = rn.value.get("model", "point") if isinstance(rn.value, dict) else "point"
        if kind not in MODELS:
            raise rn.mapping(optional=list(rn.value))["model"].error(
                f"unknown robot model {kind!r} (models: {', '.join(MODELS)})")
        if kind == "point":
            r = rn.mapping(required=["name", "mass", "position"],
                           optional=["model", "damping", "velocity", "force_limit"])
        else:
            r = rn.mapping(required=_UNI_REQUIRED, optional=_UNI_OPTIONAL)
        rname = r["name"].identifier("robot name")
        reader._check_name(rname, r["name"], "robot")
        if any(rb.name == rname for rb in robots):
            raise r["name"].error(f"duplicate robot name {rname!r}")
        mass = reader._field(r["mass"], reader.P)
        damping = reader._field(r["damping"], reader.P) if "damping" in r else Field(Expr.num(0), rn.loc, rn.path)
        pos = [x.number() for x in r["position"].seq(length=2)]
        own = [f"x{i}", f"y{i}"] + ([f"th{i}"] if kind == "unicycle" else [])
        for c in own:
            reader._claim(c, r["name"], f"coordinate of robot {rname!r}")
        base = len(coords)
        coords += own
        robot_coords.append(own[:2])
        limit_key = "torque_limit" if kind == "unicycle" else "force_limit"
        limit = reader._constant(r[limit_key]) if limit_key in r else None
        if kind == "point":
            vel = [x.number() for x in r["velocity"].seq(length=2)] if "velocity" in r else [0.0, 0.0]
            robots.append(Robot(rname, mass, damping, pos, vel))
            diag_m += [mass, mass]
            diag_c += [damping, damping]
            for a, ax in enumerate("xy"):
                B_cols.append((base, [(base + a, Expr.num(1))]))
                names.append(f"{rname}_f{ax}")
            limits += [limit, limit]
            limited += [limit is not None] * 2
            continue
        L = reader._constant(r["lookahead"])
        positive.append((L, LOOKAHEAD_WHY))
        for key in ("wheel_radius", "half_axle", "inertia"):
            positive.append((reader._constant(r[key]), f"{key} must be > 0"))
        heading = r["heading"].number() if "heading" in r else 0.0
        speed = r["speed"].number() if "speed" in r else 0.0
        yaw_rate = r["yaw_rate"].number() if "yaw_rate" in r else 0.0
        robots.append(Robot(rname, mass, damping, pos + [heading],
                            [speed * math.cos(heading), speed * math.sin(heading), yaw_rate]))
        J = reader._field(r["inertia"], reader.P)
        diag_m += [mass, mass, J]
        yd = reader._field(r["yaw_damping"], reader.P) if "yaw_damping" in r else Field(Expr.num(0), rn.loc, rn.path)
        diag_c += [damping, damping, yd]
        x, y, th = (Expr.sym(c) for c in own)
        rw = reader._field(r["wheel_radius"], reader.P).expr
        hb = reader._field(r["half_axle"], reader.P).expr
        cos, sin = Expr.call("cos", th), Expr.call("sin", th)
        for side, sign in (("R", 1), ("L", -1)):
            B_cols.append((base, [(base, cos / rw), (base + 1, sin / rw), (base + 2, (hb / rw) * sign)]))
            names.append(f"{rname}_tau_{side}")
        limits += [limit, limit]
        limited += [limit is not None] * 2
        natural.append((f"{rname}_no_slip", {base: sin, base + 1: -cos}, rn.loc, rn.path))
        points[own[0]] = x + L.expr * cos
        points[own[1]] = y + L.expr * sin
    if any(limited) and not all(limited):
        raise m["robots"].error("give a limit (torque_limit, force_limit) for every robot or for none")
    n = len(coords)
    M = [[diag_m[i] if i == j else zero for j in range(n)] for i in range(n)]
    C = [[diag_c[i] if i == j else zero for j in range(n)] for i in range(n)]
    B = [[zero for _ in B_cols] for _ in range(n)]
    for col, (_, entries) in enumerate(B_cols):
        for j, e in entries:
            B[j][col] = Field(e, node.loc, node.path)
    reader.formation_actuators = ActuatorSpec(B, names, limits if all(limited) else None, node.loc, node.path,
                                              points=points, robot_coords=robot_coords, positive=positive)
    reader.formation_natural = [
        ConstraintSpec(nm, "velocity", {"A": [Field(row.get(j, Expr.num(0)), loc, path) for j in range(n)],
                                        "c": Field(Expr.num(0), loc, path)}, loc, path)
        for nm, row, loc, path in natural]
    return robots, dim, coords, M, C, [zero] * n, [zero] * n


def robot_coordinates(spec: Any) -> list[list[str]]:
    """Each formation robot's position coordinates (``x_i, y_i`` of a unicycle's ``x_i, y_i, th_i``)."""
    act = getattr(spec, "actuators", None)
    if act is not None and act.robot_coords:
        return [list(c) for c in act.robot_coords]
    dim = spec.dim or 2
    return [list(spec.coordinates[i * dim:(i + 1) * dim]) for i in range(len(spec.robots or []))]


def robot_positions(spec: Any, symbols: list[Any]) -> list[list[Any]]:
    """:func:`robot_coordinates` as the given coordinate symbols (matched by name)."""
    by_name = {str(s): s for s in symbols}
    return [[by_name[c] for c in cs] for cs in robot_coordinates(spec)]
