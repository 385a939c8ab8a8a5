"""The map between a spec's coordinates / generalised forces and a MuJoCo model's state / inputs.

Coordinates (``map.coordinates``; the state is read every control step and written at t = 0):

* ``joint:NAME``: ``qpos`` / ``qvel`` of a hinge (rad) or slide (m) joint;
* ``body:NAME:x`` / ``body:NAME:y``: the body frame's origin in the world (``xpos``) and its velocity;
* ``body:NAME:yaw``: the heading of the body's x axis in the world x-y plane, ``atan2(R10, R00)``,
  unwrapped (continuous), and its rate, the world z angular velocity.

Forces (``map.forces``; written every control step and held):

* ``joint:NAME``: ``qfrc_applied`` at the joint's dof (along the joint's own axis);
* ``actuator:NAME``: the actuator's ``ctrl``, unchanged (a motor of gear g exerts g times it; MuJoCo
  clamps it to a ``ctrlrange``, which the run counts).

``body:`` entries need a body MuJoCo can place: one with a free joint (child of the world), or a
planar one whose own joints are a slide along world x, a slide along world y and then a hinge
about z at the body origin (each used only for the axes mapped). Without an entry a coordinate maps
to the hinge or slide joint of the same name, and its generalised force to that joint's
``qfrc_applied``. Missing names, unmapped coordinates or forces, and two coordinates (or forces) on
the same MuJoCo degree of freedom (or actuator) are errors naming the entry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ukgen.core.errors import SpecError, UkgenError
from ukgen.spec.mujoco_section import FORCE_TARGET, STATE_TARGET, MapEntry

HINGE, SLIDE, FREE = 3, 2, 0  # mjtJoint values (mjJNT_FREE = 0, BALL = 1, SLIDE = 2, HINGE = 3)
_JOINT_KIND = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
_AXIS = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "yaw": np.array([0, 0, 1.0])}


class MapError(UkgenError):
    """A map entry that does not fit the model (wrapped into a located SpecError when it came from a spec)."""


def _fail(entry: MapEntry | None, message: str) -> UkgenError:
    if entry is not None and entry.location is not None:
        return SpecError(message, entry.location, entry.path)
    return MapError(message)


def _names(m, objtype: int, count: int) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(m, objtype, i) or f"#{i}" for i in range(count)]


@dataclass
class StateRef:
    coordinate: str
    target: str
    kind: str  # "joint" | "body"
    axis: str | None = None
    qposadr: int = -1
    dofadr: int = -1
    body: int = -1
    dofs: tuple[int, ...] = ()  # the MuJoCo dofs this coordinate sets (the doubly-mapped check)
    free_joint: int = -1  # body on a free joint: its joint id
    planar_joint: int = -1  # body on planar joints: the joint of this axis
    planar_sign: float = 1.0


@dataclass
class ForceRef:
    name: str
    target: str
    kind: str  # "joint" | "actuator"
    index: int  # dof address or actuator id
    ctrlrange: tuple[float, float] | None = None


@dataclass
class CoordinateMap:
    states: list[StateRef]
    forces: list[ForceRef]
    notes: list[str] = field(default_factory=list)
    _yaw_prev: dict[int, float] = field(default_factory=dict)

    # -- reading ------------------------------------------------------------
    def read(self, m, d) -> tuple[np.ndarray, np.ndarray]:
        """The spec's ``q`` and ``q'`` from the MuJoCo state (kinematics must be current: mj_forward /
        after mj_step the body poses are those of the state before the step, so call mj_kinematics)."""
        import mujoco

        n = len(self.states)
        q, qd = np.empty(n), np.empty(n)
        vel = np.empty(6)
        for i, s in enumerate(self.states):
            if s.kind == "joint":
                q[i], qd[i] = d.qpos[s.qposadr], d.qvel[s.dofadr]
                continue
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, s.body, vel, 0)  # [rot, lin], world axes
            if s.axis == "x":
                q[i], qd[i] = d.xpos[s.body, 0], vel[3]
            elif s.axis == "y":
                q[i], qd[i] = d.xpos[s.body, 1], vel[4]
            else:
                R = d.xmat[s.body].reshape(3, 3)
                yaw = math.atan2(R[1, 0], R[0, 0])
                prev = self._yaw_prev.get(i)
                if prev is not None:  # unwrap: the nearest angle to the previous sample
                    yaw += 2 * math.pi * round((prev - yaw) / (2 * math.pi))
                self._yaw_prev[i] = yaw
                q[i], qd[i] = yaw, vel[2]
        return q, qd

    # -- writing the initial state ------------------------------------------
    def place(self, m, d, q0: np.ndarray, qd0: np.ndarray) -> None:
        """Set the MuJoCo state so that :meth:`read` gives ``q0``, ``qd0`` (checked to 1e-9)."""
        import mujoco

        self._yaw_prev.clear()
        mujoco.mj_resetData(m, d)
        free: dict[int, dict[str, tuple[float, float]]] = {}
        for i, s in enumerate(self.states):
            if s.kind == "joint":
                d.qpos[s.qposadr], d.qvel[s.dofadr] = q0[i], qd0[i]
            elif s.free_joint >= 0:
                free.setdefault(s.free_joint, {})[s.axis] = (q0[i], qd0[i])
            else:  # planar: slide x, slide y (world axes), hinge z at the origin; offsets from qpos0
                j = s.planar_joint
                base = _planar_base(m, s)
                d.qpos[m.jnt_qposadr[j]] = s.planar_sign * (q0[i] - base)
                d.qvel[m.jnt_dofadr[j]] = s.planar_sign * qd0[i]
        for j, axes in free.items():
            a, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
            pos, quat = m.qpos0[a:a + 3].copy(), m.qpos0[a + 3:a + 7].copy()
            R0 = np.empty(9)
            mujoco.mju_quat2Mat(R0, quat)
            yaw0 = math.atan2(R0[3], R0[0])
            lin, wz = np.zeros(3), 0.0
            for k, ax in enumerate("xy"):
                if ax in axes:
                    pos[k], lin[k] = axes[ax]
            if "yaw" in axes:
                turn = np.array([math.cos((axes["yaw"][0] - yaw0) / 2), 0, 0, math.sin((axes["yaw"][0] - yaw0) / 2)])
                mujoco.mju_mulQuat(quat, turn, quat.copy())
                wz = axes["yaw"][1]
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, quat)
            d.qpos[a:a + 3], d.qpos[a + 3:a + 7] = pos, quat
            d.qvel[v:v + 3] = lin  # a free joint's linear velocity is in world axes,
            d.qvel[v + 3:v + 6] = R.reshape(3, 3).T @ np.array([0.0, 0.0, wz])  # its angular one in body axes
        mujoco.mj_forward(m, d)
        q, qd = self.read(m, d)
        bad = [(s.coordinate, a, b) for s, a, b in zip(self.states, q, q0)
               if not abs(a - b) <= 1e-9 * max(1.0, abs(b))]
        bad += [(s.coordinate + "_dot", a, b) for s, a, b in zip(self.states, qd, qd0)
                if not abs(a - b) <= 1e-9 * max(1.0, abs(b))]
        if bad:
            c, got, want = bad[0]
            raise MapError(f"cannot place the MuJoCo model at the initial state: {c} reads {got:.12g} after "
                           f"setting {want:.12g} (body entries need a free body or slide x / slide y / hinge z "
                           "joints at the body origin)")

    # -- forces -----------------------------------------------------------------
    def apply(self, d, tau: np.ndarray) -> int:
        """Write the generalised forces; returns how many actuator inputs lie outside their ctrlrange
        (MuJoCo clamps those)."""
        d.qfrc_applied[:] = 0.0
        clamped = 0
        for f, v in zip(self.forces, tau):
            if f.kind == "joint":
                d.qfrc_applied[f.index] += v
            else:
                d.ctrl[f.index] = v
                if f.ctrlrange is not None and not (f.ctrlrange[0] <= v <= f.ctrlrange[1]):
                    clamped += 1
        return clamped

    def describe(self) -> dict[str, Any]:
        return {"coordinates": {s.coordinate: s.target for s in self.states},
                "forces": {f.name: f.target for f in self.forces}}


def _planar_base(m, s: StateRef) -> float:
    """The body origin's coordinate (x, y or yaw) when its planar joints are at 0."""
    b = s.body
    if s.axis == "yaw":
        quat = m.body_quat[b]
        return 2 * math.atan2(quat[3], quat[0])
    return float(m.body_pos[b, 0 if s.axis == "x" else 1])


def _joint_id(m, name: str, entry: MapEntry | None, who: str, joints: list[str]) -> int:
    import mujoco

    j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
    if j < 0:
        raise _fail(entry, f"{who}: the model has no joint {name!r} (its joints: {', '.join(joints) or 'none'})")
    return j


def _state_ref(m, coord: str, entry: MapEntry | None, target: str) -> StateRef:
    import mujoco

    joints = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    mt = STATE_TARGET.match(target)
    if mt is None:
        raise _fail(entry, f"coordinate {coord}: {target!r} is not joint:NAME or body:NAME:x|y|yaw")
    if mt.group(1):
        j = _joint_id(m, mt.group(2), entry, f"coordinate {coord}", joints)
        kind = int(m.jnt_type[j])
        if kind not in (HINGE, SLIDE):
            raise _fail(entry, f"coordinate {coord}: joint {mt.group(2)!r} is a {_JOINT_KIND[kind]} joint; "
                               "joint:NAME takes a hinge or slide joint (map a free body with body:NAME:x|y|yaw)")
        return StateRef(coord, target, "joint", qposadr=int(m.jnt_qposadr[j]), dofadr=int(m.jnt_dofadr[j]),
                        dofs=(int(m.jnt_dofadr[j]),))
    body_name, axis = mt.group(4), mt.group(5)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body_name)
    if b <= 0:
        bodies = _names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody)[1:]
        what = "the world body cannot move" if b == 0 else f"the model has no body {body_name!r}"
        raise _fail(entry, f"coordinate {coord}: {what} (its bodies: {', '.join(bodies) or 'none'})")
    own = [j for j in range(m.njnt) if m.jnt_bodyid[j] == b]
    kinds = [int(m.jnt_type[j]) for j in own]
    ref = StateRef(coord, target, "body", axis=axis, body=b)
    if FREE in kinds:
        if m.body_parentid[b] != 0:
            raise _fail(entry, f"coordinate {coord}: body {body_name!r} has a free joint but is not a child of "
                               "the world")
        j = own[kinds.index(FREE)]
        v = int(m.jnt_dofadr[j])
        ref.free_joint, ref.dofs = j, ((v,) if axis == "x" else (v + 1,) if axis == "y" else (v + 3, v + 4, v + 5))
        return ref
    # planar: the joint that moves this axis, a slide along world x / y or a hinge about z at the origin
    want = SLIDE if axis != "yaw" else HINGE
    found = []
    for j in own:
        ax = m.jnt_axis[j]
        if int(m.jnt_type[j]) == want and abs(abs(float(np.dot(ax, _AXIS[axis]))) - 1) < 1e-12:
            if want == HINGE and np.linalg.norm(m.jnt_pos[j]) > 1e-12:
                continue
            found.append(j)
    if len(found) != 1 or m.body_parentid[b] != 0 or not np.allclose(m.body_quat[b][1:3], 0):
        raise _fail(entry, f"coordinate {coord}: body {body_name!r} is neither on a free joint nor on planar "
                           f"joints with a single {'slide along world ' + axis if want == SLIDE else 'hinge about z'}"
                           " (child of the world); map its joints with joint:NAME")
        # the read-back check in CoordinateMap.place catches joint orders that rotate the slides
    j = found[0]
    ref.planar_joint, ref.planar_sign = j, float(np.sign(np.dot(m.jnt_axis[j], _AXIS[axis])))
    ref.dofs = (int(m.jnt_dofadr[j]),)
    return ref


def _force_ref(m, name: str, entry: MapEntry | None, target: str) -> ForceRef:
    import mujoco

    mt = FORCE_TARGET.match(target)
    if mt is None:
        raise _fail(entry, f"force {name}: {target!r} is not joint:NAME or actuator:NAME")
    kind, obj = mt.group(1), mt.group(2)
    if kind == "joint":
        j = _joint_id(m, obj, entry, f"force {name}", _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt))
        if int(m.jnt_type[j]) not in (HINGE, SLIDE):
            raise _fail(entry, f"force {name}: joint {obj!r} is a {_JOINT_KIND[int(m.jnt_type[j])]} joint "
                               "(a force goes to a hinge or slide joint, or to an actuator)")
        return ForceRef(name, target, "joint", int(m.jnt_dofadr[j]))
    a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, obj)
    if a < 0:
        acts = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)
        raise _fail(entry, f"force {name}: the model has no actuator {obj!r} (its actuators: "
                           f"{', '.join(acts) or 'none'})")
    rng = tuple(float(x) for x in m.actuator_ctrlrange[a]) if m.actuator_ctrllimited[a] else None
    return ForceRef(name, target, "actuator", a, rng)


def build_map(m, coordinates: list[str], states: dict[str, MapEntry] | None = None,
              forces: dict[str, MapEntry] | None = None, source: str = "the MuJoCo model",
              inputs: list[str] | None = None, defaults: dict[str, str] | None = None) -> CoordinateMap:
    """Resolve a map against a model. ``states``: entries by coordinate, a missing one is the joint of
    the coordinate's name. ``forces``: entries by coordinate (a missing one: the qfrc_applied of the
    coordinate's joint), or, for a spec with ``actuators``, by input name (``inputs``; a missing one:
    the actuator of the input's name). ``defaults``: targets for coordinates that have neither an entry
    nor a joint of their name (a formation robot's ``x_i, y_i, th_i``: the body of the robot's name),
    used when that body exists."""
    import mujoco

    states, forces = dict(states or {}), dict(forces or {})
    force_keys = coordinates if inputs is None else inputs
    for what, table, keys in (("coordinates", states, coordinates), ("forces", forces, force_keys)):
        extra = [k for k in table if k not in keys]
        if extra:
            kind = "coordinate" if keys is coordinates else "actuator input"
            raise _fail(table[extra[0]], f"map.{what}: {extra[0]!r} is not {'a' if kind[0] == 'c' else 'an'} "
                                         f"{kind} of the spec ({', '.join(keys)})")
    joints = _names(m, mujoco.mjtObj.mjOBJ_JOINT, m.njnt)
    refs: list[StateRef] = []
    for c in coordinates:
        entry = states.get(c)
        target = entry.target if entry else f"joint:{c}"
        if entry is None:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, c)
            fallback = (defaults or {}).get(c)
            if (j < 0 or int(m.jnt_type[j]) not in (HINGE, SLIDE)) and fallback is not None and \
                    mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, fallback.split(":")[1]) > 0:
                target = fallback
            elif j < 0 or int(m.jnt_type[j]) not in (HINGE, SLIDE):
                why = ("has no joint of that name" if j < 0
                       else f"has a {_JOINT_KIND[int(m.jnt_type[j])]} joint of that name, not a hinge or slide")
                if fallback is not None:
                    why += f" nor a body {fallback.split(':')[1]!r} (the coordinate's robot)"
                raise MapError(f"coordinate {c!r} is not mapped: no map.coordinates entry and {source} {why} "
                               f"(its joints: {', '.join(joints) or 'none'})")
        refs.append(_state_ref(m, c, entry, target))
    seen: dict[int, str] = {}
    for r in refs:
        for dof in r.dofs:
            if dof in seen:
                raise _fail(states.get(r.coordinate), f"coordinates {seen[dof]} and {r.coordinate} both map to "
                                                       f"MuJoCo dof {dof} ({r.target}): each coordinate once")
            seen[dof] = r.coordinate
    frefs: list[ForceRef] = []
    if inputs is None:
        for r in refs:
            entry = forces.get(r.coordinate)
            if entry is None and r.kind != "joint":
                raise MapError(f"force of {r.coordinate!r} is not mapped: a {r.target} coordinate has no joint "
                               "of its own; give map.forces." + r.coordinate + " (joint:NAME or actuator:NAME)")
            frefs.append(_force_ref(m, r.coordinate, entry, entry.target if entry else r.target))
    else:
        for u in inputs:
            entry = forces.get(u)
            if entry is None and mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, u) < 0:
                acts = _names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)
                raise MapError(f"input {u!r} is not mapped: no map.forces entry and {source} has no actuator of "
                               f"that name (its actuators: {', '.join(acts) or 'none'})")
            frefs.append(_force_ref(m, u, entry, entry.target if entry else f"actuator:{u}"))
    used: dict[tuple[str, int], str] = {}
    for f in frefs:
        key = (f.kind, f.index)
        if key in used:
            raise _fail(forces.get(f.name), f"forces of {used[key]} and {f.name} both go to {f.target}: "
                                            "each MuJoCo input once")
        used[key] = f.name
    return CoordinateMap(refs, frefs)
