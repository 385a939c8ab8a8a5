"""Stage 2: the model: the plant in general form and each constraint as a scalar error function.

Every constraint kind reduces to one row of ``A(q,t) q' = c(q,t)``:

* ``velocity``: the row and ``c`` are given.
* ``servo`` / ``arrival`` / ``band``: an error ``e = F(u(q,t))`` with an inner
  expression ``u``, an outer function ``F`` (identity, or the barrier
  ``ln[(U^2-u)(u-L^2)]`` for bands) and its derivative ``F'``, and the
  first-order form ``beta = e' + gain (e - target)``. Hence
  ``A = F'(u) du/dq`` and ``c = -(F'(u) du/dt + gain (F(u) - target))``.

The model is backend neutral (:class:`ukgen.spec.expr.Expr`); :mod:`ukgen.symbolic.derivation`
lowers it to SymPy and :mod:`ukgen.symbolic.casadi_check` to CasADi.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ukgen.symbolic.budget import over_budget
from ukgen.core.errors import SpecError, warn
from ukgen.spec.expr import ONE, ZERO, Expr
from ukgen.spec.numeric import evaluate
from ukgen.spec.loader import TIME, ConstraintSpec, Field, Spec


@dataclass
class ConstraintModel:
    """One constraint row. Either ``A_row``/``c`` (raw) or ``u``/``F``/``dF`` (error function)."""

    name: str
    kind: str
    source: ConstraintSpec
    A_row: list[Expr] | None = None
    c: Expr | None = None
    u: Expr | None = None
    F: Expr | None = None  # F(u) as an expression in u
    dF: Expr | None = None  # F'(u)
    gain: Expr = ZERO
    target: Expr = ZERO
    domain: Expr | None = None  # must stay > 0 for the row to be defined

    @property
    def is_raw(self) -> bool:
        return self.A_row is not None

    def error_function(self) -> Expr:
        """e(q, t) = F(u(q, t))."""
        assert self.F is not None and self.u is not None
        return substitute(self.F, {"__u": self.u})


@dataclass
class Model:
    """The plant ``M q'' + C q' + G + f = tau`` with uncertainty, and the constraints."""

    spec: Spec
    name: str
    coordinates: list[str]
    velocities: list[str]
    parameters: dict[str, float]
    M: list[list[Expr]]
    C: list[list[Expr]]
    G: list[Expr]
    f: list[Expr]
    dM: list[list[Expr]]
    dC: list[list[Expr]]
    dG: list[Expr]
    df: list[Expr]
    constraints: list[ConstraintModel]
    #: the first ``n_natural`` rows of ``constraints`` are ``plant_constraints`` (A = [A_n; A_s])
    n_natural: int = 0
    #: ``actuators``: B (n x m), input names, limits (m constants) or None; B is None without actuators
    B: list[list[Expr]] | None = None
    u_names: list[str] | None = None
    limits: list[Expr] | None = None

    @property
    def m(self) -> int:
        """Number of inputs (n without ``actuators``: B = I)."""
        return len(self.u_names) if self.u_names is not None else self.n

    @property
    def n(self) -> int:
        return len(self.coordinates)

    @property
    def k(self) -> int:
        return len(self.constraints)

    @property
    def time(self) -> str:
        return TIME


def substitute(e: Expr, env: dict[str, Expr]) -> Expr:
    """Replace symbols by expressions (iterative, shares unchanged subtrees)."""
    memo: dict[int, Expr] = {}
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        node, ready = stack.pop()
        if id(node) in memo:
            continue
        if node.op == "sym":
            memo[id(node)] = env.get(str(node.value), node)
            continue
        if not node.args:
            memo[id(node)] = node
            continue
        if not ready:
            stack.append((node, True))
            stack.extend((a, False) for a in node.args)
            continue
        memo[id(node)] = Expr(node.op, tuple(memo[id(a)] for a in node.args), node.value)
    return memo[id(e)]


def _matrix(rows: list[list[Field]]) -> list[list[Expr]]:
    return [[f.expr for f in r] for r in rows]


def build_model(spec: Spec) -> Model:
    """Expand a spec into the general model and run the checks that need numbers."""
    n = spec.n
    _check_budget(spec)
    _check_constants(spec)
    zero_m = [[ZERO] * n for _ in range(n)]
    unc = spec.uncertainty
    model = Model(
        spec=spec, name=spec.name, coordinates=list(spec.coordinates), velocities=spec.velocities,
        parameters=dict(spec.parameters), M=_matrix(spec.M), C=_matrix(spec.C),
        G=[f.expr for f in spec.G], f=[f.expr for f in spec.f],
        dM=_matrix(unc["dM"]) if "dM" in unc else zero_m,
        dC=_matrix(unc["dC"]) if "dC" in unc else zero_m,
        dG=[f.expr for f in unc["dG"]] if "dG" in unc else [ZERO] * n,
        df=[f.expr for f in unc["df"]] if "df" in unc else [ZERO] * n,
        constraints=[_constraint(spec, c) for c in spec.plant_constraints + spec.constraints],
        n_natural=len(spec.plant_constraints),
    )
    if model.k > n:
        every = spec.plant_constraints + spec.constraints
        raise SpecError(f"{model.k} constraints for {n} coordinates (plant constraints included): at most {n} "
                        "are allowed (k <= n)", every[n].loc, every[n].path)
    act = spec.actuators
    if act is not None:
        for f, why in act.positive:
            value = _num(f, dict(spec.parameters))
            if not value > 0:
                raise f.error(f"{value:g}: {why}")
        model.B = _matrix(act.B)
        model.u_names = list(act.names)
        if act.limits is not None:
            model.limits = [f.expr for f in act.limits]
            env = dict(spec.parameters)
            for j, f in enumerate(act.limits):
                value = _num(f, env)
                if not value > 0 or not math.isfinite(value):
                    raise f.error(f"limit of input {act.names[j]!r} is {value:g}: a limit must be a finite "
                                  "number > 0")
    _check_initial_state(model)
    return model


def _constraint(spec: Spec, c: ConstraintSpec) -> ConstraintModel:
    fl = c.fields
    u_sym = Expr.sym("__u")
    if c.kind == "velocity":
        return ConstraintModel(c.name, c.kind, c, A_row=[f.expr for f in fl["A"]], c=fl["c"].expr)  # type: ignore[union-attr]
    # formation shorthand: a unicycle's x_i, y_i in servo, band and arrival rows are its reference point
    points = spec.actuators.points if spec.actuators is not None and c not in spec.plant_constraints else {}
    if c.kind == "servo":
        h = substitute(fl["h"].expr, points) if points else fl["h"].expr  # type: ignore[union-attr]
        return ConstraintModel(c.name, c.kind, c, u=h, F=u_sym, dF=ONE, gain=fl["gain"].expr)  # type: ignore[union-attr]
    if c.kind == "arrival":
        dim = spec.dim or 2
        idx = int(fl["robot"])  # type: ignore[arg-type]
        coords = (spec.actuators.robot_coords[idx] if spec.actuators is not None and spec.actuators.robot_coords
                  else spec.coordinates[idx * dim:(idx + 1) * dim])
        target = [f.expr for f in fl["target"]]  # type: ignore[union-attr]
        terms = [(points.get(x, Expr.sym(x)) - xb) ** 2 for x, xb in zip(coords, target)]
        u = terms[0]
        for term in terms[1:]:
            u = u + term
        u = u - fl["radius"].expr ** 2  # type: ignore[union-attr]
        return ConstraintModel(c.name, c.kind, c, u=u, F=u_sym, dF=ONE, gain=fl["gain"].expr)  # type: ignore[union-attr]
    if c.kind == "band":
        lo2 = fl["lower"].expr ** 2  # type: ignore[union-attr]
        hi2 = fl["upper"].expr ** 2  # type: ignore[union-attr]
        F = Expr.call("log", (hi2 - u_sym) * (u_sym - lo2))
        dF = (hi2 + lo2 - 2 * u_sym) / ((hi2 - u_sym) * (u_sym - lo2))
        d = fl["d"].expr  # type: ignore[union-attr]
        d = substitute(d, points) if points else d
        return ConstraintModel(c.name, c.kind, c, u=d, F=F, dF=dF, gain=fl["gain"].expr,  # type: ignore[union-attr]
                               target=fl["target"].expr,  # type: ignore[union-attr]
                               domain=(hi2 - d) * (d - lo2))
    raise AssertionError(c.kind)  # pragma: no cover


def _check_initial_state(model: Model) -> None:
    spec = model.spec
    sim = spec.simulation
    if sim.q0 is None:
        return
    env = dict(spec.parameters)
    env[TIME] = 0.0
    env.update(zip(model.coordinates, sim.q0))
    env.update(zip(model.velocities, sim.qd0 or [0.0] * model.n))
    for cm in model.constraints:
        cs = cm.source
        if cm.kind == "band":
            lo = _num(cs.fields["lower"], env)
            hi = _num(cs.fields["upper"], env)
            if not 0 <= lo < hi:
                raise SpecError(f"band needs 0 <= lower < upper, got lower={lo:g}, upper={hi:g}", cs.loc, cs.path)
            d = _num(Field(cm.u, cs.loc, cs.path), env)  # type: ignore[arg-type]  # reference points substituted
            if not lo * lo < d < hi * hi:
                raise SpecError(
                    f"initial state is outside the band: d = {d:g} is not in ({lo * lo:g}, {hi * hi:g}) "
                    "(lower^2, upper^2); the barrier is undefined there", cs.loc, cs.path)


def _num(f: object, env: dict[str, float]) -> float:
    assert isinstance(f, Field)
    try:
        return evaluate(f.expr, env)
    except (ValueError, ZeroDivisionError, OverflowError, TypeError) as exc:  # TypeError: complex intermediate
        raise f.error(f"cannot evaluate at the initial state: {exc}") from None


def _check_budget(spec: Spec) -> None:
    """Reject, before SymPy runs, a constraint expression whose derivatives would be huge."""
    variables = list(spec.coordinates) + [TIME]
    for cs in spec.plant_constraints + spec.constraints:
        for key in ("h", "d", "A", "c", "target"):
            value = cs.fields.get(key)
            for f in value if isinstance(value, list) else [value]:
                if isinstance(f, Field):
                    why = over_budget(f.expr, variables)
                    if why:
                        raise f.error(why)


def _check_constants(spec: Spec) -> None:
    """Signs of the constant fields at the nominal parameters: a negative gain makes the
    constraint dynamics ``e' = -gain e`` unstable, a negative radius is a typo."""
    env = dict(spec.parameters)
    for cs in spec.plant_constraints + spec.constraints:
        gain = cs.fields.get("gain")
        if isinstance(gain, Field) and cs.kind != "velocity" and (cs.kind != "band" or gain.expr != ZERO):
            g = _num(gain, env)
            if g < 0:
                raise gain.error(f"gain {g:g} < 0: the constraint dynamics e' = -gain e would be unstable "
                                 "(use a gain >= 0)")
        radius = cs.fields.get("radius")
        if isinstance(radius, Field) and _num(radius, env) < 0:
            raise radius.error(f"radius {_num(radius, env):g} < 0 (a radius is a distance >= 0)")
        if cs.kind == "band" and isinstance(gain, Field) and "target" in cs.fields:
            lo, hi = _num(cs.fields["lower"], env), _num(cs.fields["upper"], env)  # type: ignore[arg-type]
            tgt = cs.fields["target"]
            assert isinstance(tgt, Field)
            width = (hi * hi - lo * lo) / 2
            top = 2 * math.log(width) if hi > lo >= 0 and 0 < width < math.inf else math.inf
            if _num(gain, env) > 0 and _num(tgt, env) > top:
                warn(tgt.error(f"target {_num(tgt, env):g} is above the barrier's largest value "
                               f"{top:.4g} (at the band's centre): the band can never reach it"))
    if spec.robots is not None:
        for rb in spec.robots:
            if _num(rb.damping, env) < 0:
                warn(rb.damping.error(f"negative damping {_num(rb.damping, env):g}: the plant gains energy"))
