"""Stage 1: the YAML spec language, parsed and checked into plain dataclasses.

Everything here is syntax and names: which keys exist, which symbols an
expression may use, sizes of lists. Mathematical checks (symmetry of M, rank,
initial state inside a band) happen in :mod:`ukgen.symbolic.model`.
"""
from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from pathlib import Path

from ukgen.spec.reserved import reserved_name_reason, reserved_spec_name_reason
from ukgen.core.errors import Location, SpecError
from ukgen.core.fsutil import read_problem
from ukgen.spec.expr import CONSTANTS, FUNCTIONS, Expr
from ukgen.core.limits import (MAX_COORDINATES, MAX_FILE_BYTES, MAX_PARAMETERS, MAX_PHI_HAT, MAX_ROBOTS,
                     MAX_SIMULATION_STEPS)
from ukgen.spec.yamlnode import Node, _pos, load_yaml
from ukgen.spec.actuation import ActuatorSpec, read_actuators, read_anti_windup, read_plant_constraints
from ukgen.spec.unicycle import read_model_formation, uses_models
from ukgen.spec.mujoco_section import MujocoSection, parse_mujoco_section
from ukgen.spec.random import Distribution, InitialPerturbation, declared_names, misuse, parse_initial, parse_random

SCHEMA_VERSION = 1
TIME = "t"
VEL_SUFFIX = "_dot"
#: Names that parameters and coordinates may not take.
RESERVED = {TIME, "E", "I", "S", "N", "O", "Q", "oo", "zoo", "nan", "kappa", "lambda", "k1", "k2",
            "alpha0", "gamma", "beta"} | set(FUNCTIONS) | set(CONSTANTS)
#: Names the generated code gives its own symbols (array placeholders like ``A__0__1``, the
#: straight-line solves' ``f1_d0``, ``f2_L2_1`` ..., the tolerances): a spec name may not look like them.
GENERATED_PREFIXES = ("f1_", "f2_")
GENERATED_NAMES = {"RANK_TOL", "FAST_RANK_TOL", "ZERO_TOL", "COND_TOL"}
CONSTRAINT_KINDS = ("velocity", "servo", "arrival", "band")


def velocity_name(coord: str) -> str:
    """The documented naming rule: the velocity of coordinate ``x1`` is ``x1_dot``."""
    return coord + VEL_SUFFIX


@dataclass
class Field:
    """A parsed expression and where it was written."""

    expr: Expr
    loc: Location
    path: str

    def error(self, message: str) -> SpecError:
        return SpecError(message, self.loc, self.path)


@dataclass
class Robot:
    name: str
    mass: Field
    damping: Field
    position: list[float]
    velocity: list[float]


@dataclass
class ConstraintSpec:
    """One entry of ``constraints``; ``fields`` holds the kind's parsed values."""

    name: str
    kind: str
    fields: dict[str, object]
    loc: Location
    path: str


@dataclass
class ControllerSpec:
    kappa: float
    lam: float
    k1: float
    k2: float
    alpha0: list[float]
    phi_hat: list[Field]
    anti_windup: str = "freeze"  # with actuator limits: 'freeze' the adaptive growth while saturated, or 'none'


@dataclass
class SimulationSpec:
    t_final: float = 10.0
    dt: float = 1e-3
    q0: list[float] | None = None
    qd0: list[float] | None = None
    mujoco: MujocoSection | None = None  # simulation.mujoco (issue 18), see ukgen/spec/mujoco_section.py
    tau_limit: float | None = None  # simulation.tau_limit: force_growth event above it (issue 15)


@dataclass
class Spec:
    """A whole spec, every expression parsed, names checked."""

    file: str
    sha256: str
    name: str
    description: str
    version: int
    parameters: dict[str, float]
    coordinates: list[str]
    M: list[list[Field]]
    C: list[list[Field]]
    G: list[Field]
    f: list[Field]
    uncertainty: dict[str, list]  # 'dM','dC' -> matrices of Field, 'dG','df' -> vectors
    constraints: list[ConstraintSpec]
    controller: ControllerSpec
    simulation: SimulationSpec
    robots: list[Robot] | None = None
    dim: int | None = None
    #: ``plant_constraints`` (natural rows, stacked before ``constraints``) and ``actuators``, see
    #: :mod:`ukgen.spec.actuation`
    plant_constraints: list[ConstraintSpec] = field(default_factory=list)
    actuators: ActuatorSpec | None = None
    #: ``uncertainty.random`` (spec order) and ``uncertainty.initial``, see :mod:`ukgen.spec.random`
    random: dict[str, Distribution] = field(default_factory=dict)
    random_initial: InitialPerturbation | None = None
    text: str = field(default="", repr=False, compare=False)  # the YAML source, newlines as \n
    #: where the plain numbers were written, by key path (``parameters.m1``, ``controller.kappa``,
    #: ``controller.alpha0[0]``): the float build's range check (:mod:`ukgen.spec.floatrange`) names them
    locations: dict[str, Location] = field(default_factory=dict, repr=False, compare=False)

    @property
    def velocities(self) -> list[str]:
        return [velocity_name(c) for c in self.coordinates]

    @property
    def n(self) -> int:
        return len(self.coordinates)


def load_spec(path: str | Path) -> Spec:
    """Read and check a spec file (at most :data:`ukgen.core.limits.MAX_FILE_BYTES`, UTF-8)."""
    if str(path) == "":  # Path('') is '.', the current folder: say what was given
        raise SpecError("cannot read spec: the path is empty", Location("''"))
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:  # a directory, a missing or unreadable file: in words, without the errno
        raise SpecError(f"cannot read spec: {read_problem(exc, p)}", Location(str(path))) from None
    if len(raw) > MAX_FILE_BYTES:
        raise SpecError(f"cannot read spec: larger than {MAX_FILE_BYTES} bytes (see 'Limits' in the README)",
                        Location(str(path)))
    return parse_spec(decode_spec(raw, str(path)), str(path), raw=raw)


def decode_spec(raw: bytes, filename: str) -> str:
    """The text of a spec file's bytes: UTF-8, newlines as ``\\n`` (an invalid byte is a located error)."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        head = raw[:exc.start].decode("utf-8", errors="replace")
        line, col = head.count("\n") + 1, len(head) - (head.rfind("\n") + 1) + 1
        raise SpecError(f"cannot read spec: not UTF-8 (byte 0x{raw[exc.start]:02x})",
                        Location(filename, line, col)) from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def parse_spec(text: str, filename: str = "<spec>", raw: bytes | None = None) -> Spec:
    """Parse spec text (``filename`` is used in error messages). ``raw``: the file's bytes, whose
    sha256 the generated headers carry (default: the UTF-8 encoding of ``text``)."""
    if len(text) > MAX_FILE_BYTES:
        raise SpecError(f"spec larger than {MAX_FILE_BYTES} characters (see 'Limits' in the README)",
                        Location(filename))
    root = load_yaml(text, filename)
    spec = _SpecReader(root, raw if raw is not None else text.encode("utf-8")).read()
    spec.text = text
    return spec


class _SpecReader:
    def __init__(self, root: Node, raw: bytes) -> None:
        self.root = root
        self.sha = hashlib.sha256(raw).hexdigest()
        self.taken: dict[str, str] = {}
        self.spec_name = ""
        self.random_names: set[str] = set()
        self.random: dict[str, Distribution] = {}
        self.random_initial: InitialPerturbation | None = None
        self._sets: dict[tuple[str, int, int], frozenset[str]] = {}
        self.locations: dict[str, Location] = {}

    def _number(self, node: Node, **kind: bool) -> float:
        """``node.number(**kind)``, remembering where it was written (:attr:`Spec.locations`)."""
        value = node.number(**kind)
        self.locations[node.path] = node.loc
        return value

    def _names(self, which: str) -> frozenset[str]:
        """The allowed symbols of a field, built once ('QPT': coordinates, parameters, t; 'P': parameters),
        not once per expression: a formation of 1024 robots has over 2000 of them."""
        key = (which, len(self.Q) if which == "QPT" else 0, len(self.P))
        if key not in self._sets:
            self._sets[key] = frozenset(self.Q + self.P + [TIME]) if which == "QPT" else frozenset(self.P)
        return self._sets[key]

    def _claim(self, name: str, node: Node, what: str) -> None:
        if name in RESERVED:
            raise node.error(f"{what} name {name!r} is reserved")
        why = reserved_name_reason(name, self.spec_name)
        if why is not None:
            raise node.error(f"{what} name {name!r} would break the generated code: {why}")
        if "__" in name or name.startswith(GENERATED_PREFIXES) or name in GENERATED_NAMES:
            raise node.error(f"{what} name {name!r} is reserved for names in the generated code "
                             f"(no '__', no prefix {', '.join(GENERATED_PREFIXES)}, "
                             f"not {', '.join(sorted(GENERATED_NAMES))})")
        if name.endswith(VEL_SUFFIX):
            raise node.error(f"{what} name {name!r} may not end in {VEL_SUFFIX!r} (velocity names use it)")
        if name in self.taken:
            raise node.error(f"duplicate name {name!r} (already used as {self.taken[name]})")
        self.taken[name] = what

    def _check_name(self, name: str, node: Node, what: str) -> None:
        why = reserved_name_reason(name, self.spec_name)
        if why is not None:
            raise node.error(f"{what} name {name!r} would break the generated code: {why}")

    def read(self) -> Spec:
        top = self.root.mapping(
            required=["version", "name", "constraints", "controller"],
            optional=["description", "parameters", "formation", "system", "uncertainty", "simulation",
                      "plant_constraints", "actuators"],
        )
        version = top["version"].integer()
        if version != SCHEMA_VERSION:
            raise top["version"].error(f"unsupported spec version {version} (this ukgen reads version {SCHEMA_VERSION})")
        name = top["name"].identifier("spec name")
        why = reserved_spec_name_reason(name)
        if why is not None:
            raise top["name"].error(why)
        self.spec_name = name
        description = top["description"].string() if "description" in top else ""
        self.random_names = declared_names(top["uncertainty"].value) if "uncertainty" in top else set()
        params = self._parameters(top.get("parameters"))
        self.P = list(params)
        if ("formation" in top) == ("system" in top):
            raise self.root.error("give exactly one of 'formation' or 'system'")
        robots = dim = None
        if "formation" in top:
            robots, dim, coords, M, C, G, f = self._formation(top["formation"])
        else:
            coords, M, C, G, f = self._system(top["system"])
        self.Q = coords
        self.V = [velocity_name(c) for c in coords]
        self.robots = robots
        self.dim = dim
        unc = self._uncertainty(top.get("uncertainty"), len(coords))
        constraints = self._constraints(top["constraints"])
        natural = read_plant_constraints(self, top.get("plant_constraints"), constraints)
        actuators = read_actuators(self, top.get("actuators"), len(coords))
        ctrl = self._controller(top["controller"])
        sim = self._simulation(top.get("simulation"), robots)
        return Spec(
            file=self.root.file, sha256=self.sha, name=name, description=description, version=version,
            parameters=params, coordinates=coords, M=M, C=C, G=G, f=f, uncertainty=unc,
            constraints=constraints, controller=ctrl, simulation=sim, robots=robots, dim=dim,
            random=self.random, random_initial=self.random_initial,
            plant_constraints=natural, actuators=actuators, locations=self.locations,
        )

    # -- sections ---------------------------------------------------------
    def _parameters(self, node: Node | None) -> dict[str, float]:
        if node is None or node.value is None:
            return {}
        if isinstance(node.value, dict) and len(node.value) > MAX_PARAMETERS:
            raise node.error(f"{len(node.value)} parameters: at most {MAX_PARAMETERS} (see 'Limits' in the README)")
        items = node.mapping(optional=list(node.value) if isinstance(node.value, dict) else [])
        out: dict[str, float] = {}
        for key, child in items.items():
            kline, kcol = _pos(node.value, key, "key")
            knode = Node(key, child.file, child.path, kline or child.line, kcol or child.col)
            knode.identifier("parameter")
            self._claim(key, knode, "parameter")
            out[str(key)] = self._number(child)
        return out

    def _formation(self, node: Node):
        if uses_models(node):  # robots with 'model: unicycle' (issue 17, ukgen/spec/unicycle.py)
            return read_model_formation(self, node, Robot, Field, ConstraintSpec)
        m = node.mapping(required=["robots"], optional=["dim"])
        dim = m["dim"].integer(2, 3) if "dim" in m else 2
        axes = "xyz"[:dim]
        robots: list[Robot] = []
        coords: list[str] = []
        rnodes = m["robots"].seq(min_len=1)
        if len(rnodes) > MAX_ROBOTS:
            raise m["robots"].error(f"{len(rnodes)} robots: at most {MAX_ROBOTS} (see 'Limits' in the README)")
        for i, rn in enumerate(rnodes, start=1):
            r = rn.mapping(required=["name", "mass", "position"], optional=["damping", "velocity"])
            rname = r["name"].identifier("robot name")
            self._check_name(rname, r["name"], "robot")
            if any(rb.name == rname for rb in robots):
                raise r["name"].error(f"duplicate robot name {rname!r}")
            mass = self._field(r["mass"], self.P)
            damping = self._field(r["damping"], self.P) if "damping" in r else Field(Expr.num(0), rn.loc, rn.path)
            pos = [x.number() for x in r["position"].seq(length=dim)]
            vel = [x.number() for x in r["velocity"].seq(length=dim)] if "velocity" in r else [0.0] * dim
            for a in axes:
                self._claim(f"{a}{i}", r["name"], f"coordinate of robot {rname!r}")
                coords.append(f"{a}{i}")
            robots.append(Robot(rname, mass, damping, pos, vel))
        n = len(coords)
        zero = Field(Expr.num(0), node.loc, node.path)
        M = [[zero] * n for _ in range(n)]
        C = [[zero] * n for _ in range(n)]
        for i, rb in enumerate(robots):
            for a in range(dim):
                j = i * dim + a
                M[j] = M[j][:j] + [rb.mass] + M[j][j + 1:]
                C[j] = C[j][:j] + [rb.damping] + C[j][j + 1:]
        return robots, dim, coords, M, C, [zero] * n, [zero] * n

    def _system(self, node: Node):
        m = node.mapping(required=["coordinates", "M"], optional=["C", "G", "f"])
        coords = []
        cnodes = m["coordinates"].seq(min_len=1)
        if len(cnodes) > MAX_COORDINATES:
            raise m["coordinates"].error(f"{len(cnodes)} coordinates: at most {MAX_COORDINATES} "
                                         "(see 'Limits' in the README)")
        for cn in cnodes:
            c = cn.identifier("coordinate")
            self._claim(c, cn, "coordinate")
            coords.append(c)
        n = len(coords)
        qt = coords + self.P + [TIME]
        qvt = qt + [velocity_name(c) for c in coords]
        M = self._matrix(m["M"], n, qt)
        C = self._matrix(m["C"], n, qvt) if "C" in m else _zeros(n, n, node)
        G = self._vector(m["G"], n, qt) if "G" in m else _zeros(n, 1, node)[0]
        f = self._vector(m["f"], n, qvt) if "f" in m else _zeros(n, 1, node)[0]
        return coords, M, C, G, f

    def _uncertainty(self, node: Node | None, n: int) -> dict[str, list]:
        if node is None or node.value is None:
            return {}
        m = node.mapping(optional=["dM", "dC", "dG", "df", "random", "initial"])
        if "random" in m:
            self.random = parse_random(m.pop("random"), self._claim)
        if "initial" in m:
            self.random_initial = parse_initial(m.pop("initial"), n)
        names = self.Q + self.V + self.P + [TIME] + list(self.random)
        out: dict[str, list] = {}
        for key, child in m.items():
            out[key] = self._matrix(child, n, names) if key in ("dM", "dC") else self._vector(child, n, names)
        return out

    def _constraints(self, node: Node) -> list[ConstraintSpec]:
        out: list[ConstraintSpec] = []
        cnodes = node.seq(min_len=1)
        n = len(self.Q)
        if len(cnodes) > n:  # checked before the rows are parsed: a long list fails at once
            raise cnodes[n].error(f"{len(cnodes)} constraints for {n} coordinates: at most {n} are allowed (k <= n)")
        seen: set[str] = set()
        for cn in cnodes:
            m = cn.mapping(required=["name"], optional=list(CONSTRAINT_KINDS))
            cname = m["name"].identifier("constraint name")
            self._check_name(cname, m["name"], "constraint")
            if cname in seen:
                raise m["name"].error(f"duplicate constraint name {cname!r}")
            seen.add(cname)
            kinds = [k for k in CONSTRAINT_KINDS if k in m]
            if len(kinds) != 1:
                raise cn.error(f"constraint {cname!r} needs exactly one kind key out of {', '.join(CONSTRAINT_KINDS)}")
            kind = kinds[0]
            fields = getattr(self, f"_c_{kind}")(m[kind])
            out.append(ConstraintSpec(cname, kind, fields, m[kind].loc, m[kind].path))
        return out

    def _c_velocity(self, node: Node) -> dict[str, object]:
        m = node.mapping(required=["A", "c"])
        qt = self.Q + self.P + [TIME]
        an = m["A"]
        if an.is_map():
            entries = an.mapping(optional=self.Q)
            row = [self._field(entries[c], qt) if c in entries else Field(Expr.num(0), an.loc, an.path) for c in self.Q]
        else:
            row = self._vector(an, len(self.Q), qt)
        return {"A": row, "c": self._field(m["c"], qt)}

    def _c_servo(self, node: Node) -> dict[str, object]:
        m = node.mapping(required=["h", "gain"])
        return {"h": self._field(m["h"], self._names("QPT")), "gain": self._constant(m["gain"])}

    def _c_arrival(self, node: Node) -> dict[str, object]:
        m = node.mapping(required=["robot", "target", "radius", "gain"])
        if self.robots is None:
            raise node.error("'arrival' constraints need a 'formation' (use 'servo' with a 'system')")
        rname = m["robot"].identifier("robot name")
        idx = next((i for i, r in enumerate(self.robots) if r.name == rname), None)
        if idx is None:
            raise m["robot"].error(f"unknown robot {rname!r} (robots: {', '.join(r.name for r in self.robots)})")
        pt = self.P + [TIME]
        return {
            "robot": idx,
            "target": self._vector(m["target"], self.dim or 2, pt),
            "radius": self._constant(m["radius"]),
            "gain": self._constant(m["gain"]),
        }

    def _c_band(self, node: Node) -> dict[str, object]:
        m = node.mapping(required=["d", "lower", "upper"], optional=["gain", "target"])
        zero = Field(Expr.num(0), node.loc, node.path)
        return {
            "d": self._field(m["d"], self._names("QPT")),
            "lower": self._constant(m["lower"]),
            "upper": self._constant(m["upper"]),
            "gain": self._constant(m["gain"]) if "gain" in m else zero,
            "target": self._constant(m["target"]) if "target" in m else zero,
        }

    def _controller(self, node: Node) -> ControllerSpec:
        m = node.mapping(required=["kappa", "lambda", "k1", "k2", "alpha0"], optional=["phi_hat", "anti_windup"])
        names = self.Q + self.V + self.P + [TIME]
        if "phi_hat" in m and m["phi_hat"].is_seq() and len(m["phi_hat"].value) > MAX_PHI_HAT:
            raise m["phi_hat"].error(f"{len(m['phi_hat'].value)} entries: at most {MAX_PHI_HAT} adaptive "
                                     "parameters (see 'Limits' in the README)")
        phi = self._vector(m["phi_hat"], None, names) if "phi_hat" in m else [Field(Expr.num(1), node.loc, node.path)]
        a0n = m["alpha0"]
        alpha0 = ([self._number(x, positive=True) for x in a0n.seq(length=len(phi))] if a0n.is_seq()
                  else [self._number(a0n, positive=True)] * len(phi))
        return ControllerSpec(
            kappa=self._number(m["kappa"], positive=True), lam=self._number(m["lambda"], positive=True),
            k1=self._number(m["k1"], positive=True), k2=self._number(m["k2"], positive=True), alpha0=alpha0,
            phi_hat=phi,
            anti_windup=read_anti_windup(m.get("anti_windup")),
        )

    def _simulation(self, node: Node | None, robots: list[Robot] | None) -> SimulationSpec:
        sim = SimulationSpec()
        if robots is not None:
            sim.q0 = [x for r in robots for x in r.position]
            sim.qd0 = [x for r in robots for x in r.velocity]
        if node is None or node.value is None:
            if robots is None:
                raise self.root.error("a 'system' spec needs 'simulation.initial' (q and qd)")
            return sim
        m = node.mapping(optional=["t_final", "dt", "initial", "mujoco", "tau_limit"])
        if "tau_limit" in m:
            sim.tau_limit = m["tau_limit"].number(positive=True)
        if "mujoco" in m:
            sim.mujoco = parse_mujoco_section(m["mujoco"], self.Q)
        if "t_final" in m:
            sim.t_final = m["t_final"].number(positive=True)
        if "dt" in m:
            sim.dt = m["dt"].number(positive=True)
        if sim.dt > sim.t_final:
            raise (m.get("dt") or node).error("dt is larger than t_final")
        if sim.t_final / sim.dt > MAX_SIMULATION_STEPS:
            raise (m.get("dt") or m.get("t_final") or node).error(
                f"t_final / dt = {sim.t_final / sim.dt:.3g} steps: at most {MAX_SIMULATION_STEPS} "
                "(see 'Limits' in the README)")
        if "initial" in m:
            im = m["initial"].mapping(required=["q"], optional=["qd"])
            n = len(self.Q)
            sim.q0 = [x.number() for x in im["q"].seq(length=n)]
            sim.qd0 = [x.number() for x in im["qd"].seq(length=n)] if "qd" in im else [0.0] * n
        elif robots is None:
            raise node.error("a 'system' spec needs 'simulation.initial' (q and qd)")
        return sim

    # -- helpers ----------------------------------------------------------
    def _field(self, node: Node, names: list[str] | frozenset[str]) -> Field:
        try:
            return Field(node.expr(names), node.loc, node.path)
        except SpecError as exc:
            raise misuse(exc, self.random_names) from None

    def _constant(self, node: Node) -> Field:
        """A field that must not change with the state: numbers and parameters only."""
        try:
            return self._field(node, self._names("P"))
        except SpecError as exc:
            m = re.match(r"unknown symbol '(\w+)'", exc.message)
            if m and m.group(1) in set(self.Q) | set(self.V) | {TIME}:
                raise SpecError(f"must be constant (numbers and parameters), but uses {m.group(1)!r}",
                                exc.location, exc.path) from None
            raise

    def _vector(self, node: Node, n: int | None, names: list[str] | frozenset[str]) -> list[Field]:
        allowed = frozenset(names)  # once for all entries (a formation of 1024 robots has 2048+ names)
        return [self._field(x, allowed) for x in node.seq(min_len=1, length=n)]

    def _matrix(self, node: Node, n: int, names: list[str] | frozenset[str]) -> list[list[Field]]:
        allowed = frozenset(names)
        if node.is_map():
            m = node.mapping(required=["diag"])
            diag = self._vector(m["diag"], n, allowed)
            zero = Field(Expr.num(0), node.loc, node.path)
            return [[diag[i] if i == j else zero for j in range(n)] for i in range(n)]
        rows = node.seq(length=n)
        return [[self._field(x, allowed) for x in r.seq(length=n)] for r in rows]


def _zeros(rows: int, cols: int, node: Node) -> list[list[Field]]:
    z = Field(Expr.num(0), node.loc, node.path)
    return [[z] * cols for _ in range(rows)] if cols > 1 else [[z] * rows]
