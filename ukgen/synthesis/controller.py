"""Stage 4: controller synthesis (the paper's eqs. 15-23) as a backend-neutral plan.

The plan holds straight-line SymPy expressions that the emitters print:

* a *kernel* (CSE'd, :mod:`ukgen.synthesis.kernel`): entries of A, b, c, the nominal mass
  matrix (or its inverse when ``Mb`` is diagonal), ``w = Cb q' + Gb + fb``,
  ``phi_hat`` and the domain guards of barrier constraints;
* *sparse products* over placeholder symbols that name kernel results
  (``A__i__j`` and so on), written only where the structure is non-zero:
  ``beta = A q' - c``, ``S1 = A Mb^-1 A^T`` with ``r = b + A Mb^-1 w``,
  ``S2 = A A^T``, then ``p1 = A^T x``, ``u = A^T y``, ``v = Mb u``, and the
  ``tail`` ``tau = p1 - gain v`` (for a diagonal ``Mb`` directly
  ``tau_j = sum_i A_ij (x_i - gain m_j y_i)``, without p1, u or v).

Between the two, the emitted code factors ``S1`` and ``S2`` (k x k, Cholesky
with a rank-loss threshold and a damped fallback) and, for a configuration
dependent non-diagonal ``Mb``, factors ``Mb`` at run time. The control is then

    tau = p1 - (kappa + gamma phi^2) v,    phi = alpha_hat . phi_hat,
    gamma = 1/(||beta|| phi) if ||beta|| phi > lambda else 1/lambda,
    alpha_hat' = k1 phi_hat ||beta|| - k2 alpha_hat,

i.e. ``p1 = A^T (A Mb^-1 A^T)^+ [b + A Mb^-1 (Cb q' + Gb + fb)]`` (eq. 16 with the
identity ``X^+ = X^T (X X^T)^+`` and ``Mb^-1`` where the paper prints ``M^-1``),
``p2 = -kappa Mb A^T (A A^T)^-1 beta`` (eq. 17) and
``p3 = -gamma Mb A^T (A A^T)^-1 beta phi^2`` (eq. 21-22).
"""
from __future__ import annotations

import random
from dataclasses import dataclass, field

import sympy as sp

from ukgen.core.version import __version__
from ukgen.synthesis.allocation import Allocation, plan_allocation
from ukgen.synthesis.conditioning import row_scales
from ukgen.symbolic.canonical import canonical
from ukgen.symbolic.derivation import Derivation
from ukgen.synthesis.kernel import Kernel, count_ops, cse
from ukgen.synthesis.linalg import SolveProgram, SparsePattern, fill_reducing_order, permute, solve_program, sparse_pattern

#: the placeholder for kappa + gamma phi^2, computed by the emitted code before ``Plan.tail``
GAIN = sp.Symbol("gain__")  # "__": no spec name can be this symbol

STATUS_FLAGS = [
    ("RANK_LOSS_AMA", 1, "the constraint rows were (nearly) dependent or vanishing: A Mb^-1 A^T was regularised (p1 is a damped least-squares force)"),
    ("RANK_LOSS_AAT", 2, "the constraint rows were (nearly) dependent or vanishing: A A^T was regularised (p2, p3 are damped)"),
    ("MASS_NOT_PD", 4, "the nominal mass matrix was not positive definite: outputs are zero"),
    ("NONFINITE_INPUT", 8, "an input (t, q, qd, alpha_hat or a parameter) was NaN or infinite: outputs are zero"),
    ("OUTSIDE_DOMAIN", 16, "the state is outside a band (a barrier is undefined there): outputs are zero"),
    ("NONFINITE_OUTPUT", 32, "a computed value was not finite: outputs are zero"),
    ("ILL_CONDITIONED", 256, "the equilibrated k x k systems were ill conditioned: the promised accuracy of tau is not guaranteed (outputs valid)"),
]


def ref(kind: str, *idx: int) -> sp.Symbol:
    """A placeholder symbol standing for element ``kind[idx]`` of an emitted array."""
    return sp.Symbol("__".join([kind, *map(str, idx)]))


def parse_ref(sym: sp.Symbol) -> tuple[str, tuple[int, ...]] | None:
    parts = sym.name.split("__")
    if len(parts) < 2 or not all(p.isdigit() for p in parts[1:]):
        return None
    return parts[0], tuple(int(p) for p in parts[1:])


def matrix_entries(stmts: list[tuple[sp.Symbol, sp.Expr]], kind: str) -> list[tuple[tuple[int, int], sp.Symbol]]:
    """``((i, l), placeholder)`` of the statements that define entries of matrix ``kind`` (S1, S2)."""
    out = []
    for lhs, _ in stmts:
        r = parse_ref(lhs)
        if r is not None and r[0] == kind:
            out.append(((r[1][0], r[1][1]), lhs))
    return out


@dataclass
class Plan:
    """Everything an emitter needs for one spec."""

    name: str
    spec_file: str
    spec_sha256: str
    version: str
    coordinates: list[str]
    constraints: list[str]
    param_names: list[str]
    defaults: dict[str, float]
    alpha0: list[float]
    n: int
    k: int
    nalpha: int
    mass_mode: str  # 'diag' | 'symbolic' (block adjugate inverse) | 'runtime' (Cholesky per call)
    t: sp.Symbol
    q: list[sp.Symbol]
    qd: list[sp.Symbol]
    alpha: list[sp.Symbol]
    params: dict[str, sp.Symbol]
    control_kernel: Kernel
    constraints_kernel: Kernel
    nguard: int
    A_nz: list[tuple[int, int]]
    #: number of positive-definiteness tests of Mb (leading principal minors, symbolic mode)
    nmpd: int = 0
    pre: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    post: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    #: straight-line solves of S1 (into x) and S2 (into y), None where too large
    fast: dict[str, SolveProgram | None] = field(default_factory=dict)
    #: elimination order of S1 and S2 (shared by the straight-line solve and the looped routine)
    order: dict[str, list[int]] = field(default_factory=dict)
    #: structure of L (fill included) of S1 and S2 in their elimination orders, for the looped routine
    pattern: dict[str, SparsePattern] = field(default_factory=dict)
    #: after the gain (placeholder ``gain``) is known: tau = p1 - gain Mb u, as tau__j
    tail: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    #: diagonal Mb: the coordinate whose local mass__j__j stands for coordinate j's (equal masses)
    mass_rep: list[int] = field(default_factory=list)
    #: ROW_SCALE of each row of A (VANISH times its typical norm): the floor of its equilibration scale
    row_scale: list[float] = field(default_factory=list)
    #: ``actuators``: allocation [B, A_n^T] [u; lambda_n] = tau and saturation (None: tau is the output)
    alloc: Allocation | None = None

    def den_entries(self, kind: str) -> list[tuple[sp.Symbol, float]]:
        """Per position of ``kind``'s elimination order: (the S2 diagonal entry of that row,
        ROW_SCALE^2); the equilibration of both solves is ``max(S2_ii, ROW_SCALE_i^2)``."""
        diag = dict(matrix_entries(self.pre, "S2"))
        return [(diag[(i, i)], self.row_scale[i] ** 2) for i in self.order[kind]]

    def permuted_entries(self, kind: str) -> list[tuple[tuple[int, int], sp.Symbol]]:
        """Lower-triangle entries of S1 or S2 at their positions in the elimination order: the
        looped routine factors the permuted matrix (its right-hand side is permuted alike)."""
        return list(permute(dict(matrix_entries(self.pre, kind)), self.order[kind]).items())

    @property
    def gains(self) -> list[str]:
        return ["kappa", "lambda", "k1", "k2"]

    def op_count(self) -> int:
        """Operations in the straight-line parts (kernel, sparse products, k x k solves and
        tau = p1 - gain Mb u), after CSE."""
        stmts = self.pre + self.post + self.tail
        for prog in self.fast.values():
            if prog is not None:
                stmts = stmts + prog.factor + prog.solve
        return self.control_kernel.op_count() + sum(count_ops(e) for _, e in stmts)


def synthesize(d: Derivation) -> Plan:
    """Build the controller plan from a derivation."""
    m = d.model
    spec = m.spec
    n, k = m.n, m.k
    alpha = [sp.Symbol(f"alpha__{a}") for a in range(len(d.phi_hat))]
    Arows = d.A_rows()
    A_nz = [(i, j) for i in range(k) for j in Arows[i]]
    mass_mode, Minv, minors = _mass_mode(d)
    minors = list(dict.fromkeys(minors))  # equal leading minors (repeated blocks) are tested once
    spec_symbols = {d.t, *d.q, *d.qd, *d.params.values()}
    guards = [g for _, g in d.domains]

    abc: list[tuple[sp.Symbol, sp.Expr]] = [(ref("A", i, j), Arows[i][j]) for i, j in A_nz]
    abc += [(ref("b", i), d.b[i]) for i in range(k)] + [(ref("c", i), d.c[i]) for i in range(k)]
    guard_out = [(ref("guard", g), e) for g, e in enumerate(guards)]
    # w = Cb q' + Gb + fb over the non-zero entries of Cb (an n x n product was quadratic)
    ccols: list[list[int]] = [[] for _ in range(n)]
    for (i, j) in sorted(d.C.todok()):
        if d.C[i, j] != 0:
            ccols[i].append(j)
    w = [sp.Add(*[d.C[j, l] * d.qd[l] for l in ccols[j]]) + d.G[j] + d.f[j] for j in range(n)]
    dyn: list[tuple[sp.Symbol, sp.Expr]] = [(ref("w", j), w[j]) for j in range(n)]
    # diagonal Mb: coordinates with equal masses (a robot's x and y) share one local mass__r__r and
    # one minv__r, r = mass_rep[j] the first of them
    first: dict[sp.Expr, int] = {}
    mass_rep = [first.setdefault(d.M[j, j], j) for j in range(n)] if mass_mode == "diag" else []
    if mass_mode == "diag":
        dyn += [(ref("mass", r, r), d.M[r, r]) for r in first.values()]
        dyn += [(ref("minv", r), 1 / d.M[r, r]) for r in first.values()]
    else:
        dyn += [(ref("mass", i, j), d.M[i, j]) for i in range(n) for j in range(i + 1) if d.M[i, j] != 0]
    if mass_mode == "symbolic":
        dyn += [(ref("minv", i, j), Minv[i, j]) for i in range(n) for j in range(i + 1) if Minv[i, j] != 0]
        dyn += [(ref("mpd", g), e) for g, e in enumerate(minors)]
    dyn += [(ref("ph", a), d.phi_hat[a]) for a in range(len(alpha))]
    alloc, k_entries = plan_allocation(d, ref)
    dyn += k_entries

    plan = Plan(
        name=m.name, spec_file=spec.file, spec_sha256=spec.sha256, version=__version__,
        coordinates=list(m.coordinates), constraints=[c.name for c in m.constraints],
        param_names=list(m.parameters), defaults={**m.parameters, "kappa": spec.controller.kappa,
                                                  "lambda": spec.controller.lam, "k1": spec.controller.k1,
                                                  "k2": spec.controller.k2},
        alpha0=list(spec.controller.alpha0), n=n, k=k, nalpha=len(alpha), mass_mode=mass_mode,
        t=d.t, q=list(d.q), qd=list(d.qd), alpha=alpha, params=dict(d.params),
        control_kernel=Kernel([], []), constraints_kernel=cse(abc + guard_out, spec_symbols),
        nguard=len(guards), A_nz=A_nz, nmpd=len(minors), mass_rep=mass_rep, row_scale=row_scales(d),
        alloc=alloc,
    )
    _sparse_products(plan, d, Minv)
    # Only what the products and checks read goes into the control kernel: a coordinate that no
    # constraint touches needs neither its w_j nor its Mb^-1 entry (and unused C locals are errors).
    used: set[sp.Basic] = set()
    for _, e in plan.pre + plan.post + plan.tail:
        used |= e.free_symbols
    always = {"guard", "ph", "mpd", "K"} | ({"mass"} if mass_mode != "symbolic" else set())
    if mass_mode == "runtime":
        always |= {"w", "A"}  # read by the run-time solves Mb^-1 [A^T, w]
    needed = [(lhs, e) for lhs, e in abc + guard_out + dyn
              if lhs in used or (parse_ref(lhs) or ("",))[0] in always]
    plan.control_kernel = cse(needed, spec_symbols)
    return plan


#: Largest diagonal block of Mb inverted symbolically (by its adjugate), for a constant Mb and
#: for a configuration-dependent one.
MAX_CONSTANT_BLOCK = 4
MAX_MOVING_BLOCK = 3


def _mass_mode(d: Derivation) -> tuple[str, sp.Matrix | None, list[sp.Expr]]:
    """Diagonal Mb: symbolic 1/m. Mb whose diagonal blocks are small (<= 4 if constant, <= 3 if it
    depends on q or t): symbolic block inverse adj(B)/det(B), positive definiteness checked at run
    time by the leading principal minors (Sylvester). Anything else: Cholesky per call."""
    n = d.model.n
    M = d.M
    if all(i == j or e == 0 for (i, j), e in M.todok().items()):
        return "diag", None, []
    moving = set(d.q) | {d.t}
    limit = MAX_MOVING_BLOCK if any(e.free_symbols & moving for e in M) else MAX_CONSTANT_BLOCK
    blocks = M.get_diag_blocks()
    if max(b.shape[0] for b in blocks) > limit:
        return "runtime", None, []
    inverses, minors = [], []
    for b in blocks:
        m = b.shape[0]
        minors += [b[:j, :j].det(method="berkowitz") for j in range(1, m + 1)]
        inverses.append(b.adjugate() / minors[-1] if m > 1 else sp.Matrix([[1 / b[0, 0]]]))
    return "symbolic", sp.diag(*inverses), minors


def _sparse_products(plan: Plan, d: Derivation, Minv: sp.Matrix | None) -> None:
    n, k = plan.n, plan.k
    mode = plan.mass_mode
    # A row often holds +-1 multiples of one entry (a spacing constraint depends on q_i - q_j):
    # those are written as the signed entry, so the kernel computes each magnitude once and the
    # products share it (A_i0 A_i0 = A_i2 A_i2 when A_i2 = -A_i0). Run-time Mb solves read all of A.
    same = {} if mode == "runtime" else signed_duplicates(d.A_rows(), plan.A_nz)
    rows: list[dict[int, sp.Expr]] = [{} for _ in range(k)]
    for i, j in plan.A_nz:
        j0, sign = same.get((i, j), (j, 1))
        rows[i][j] = sign * ref("A", i, j0)
    pre: list[tuple[sp.Symbol, sp.Expr]] = []
    for i in range(k):
        beta = sp.Add(*[a * plan.qd[j] for j, a in rows[i].items()])
        pre.append((ref("beta", i), sp.collect(beta, sorted(beta.free_symbols - set(plan.qd), key=str)) - ref("c", i)))
    if mode == "diag":
        pre += _diag_products(plan, rows)
    else:
        pre += _general_products(plan, rows, Minv)
    for i in range(k):
        pre.append((ref("y", i), ref("beta", i)))
    cols: list[list[tuple[int, sp.Expr]]] = [[] for _ in range(n)]
    for i, j in plan.A_nz:
        cols[j].append((i, rows[i][j]))
    post: list[tuple[sp.Symbol, sp.Expr]] = []
    tail: list[tuple[sp.Symbol, sp.Expr]] = []
    if mode == "diag":
        # tau = p1 - gain Mb u = A^T x - gain Mb A^T y; with m_j equal within a group g,
        # tau_j = sum_i A_ij z_ig with z_ig = x_i - (gain m_g) y_i: one product per non-zero of A
        # instead of two, and neither p1 nor u is kept across a solve.
        group = mass_groups(plan)
        pairs = sorted({(i, group[plan.mass_rep[j]]) for i, j in plan.A_nz})
        used = {g for _, g in pairs}  # a group no row touches has no gm (an unused local in C)
        for r, g in group.items():
            if g in used:
                tail.append((ref("gm", g), GAIN * ref("mass", r, r)))
        for i, g in pairs:
            tail.append((ref("z", i, g), ref("x", i) - ref("gm", g) * ref("y", i)))
        for j in range(n):
            g = group[plan.mass_rep[j]]
            tail.append((ref("tau", j), sp.Add(*[a * ref("z", i, g) for i, a in cols[j]])))
    else:
        for j in range(n):
            post.append((ref("p1", j), sp.Add(*[a * ref("x", i) for i, a in cols[j]])))
            post.append((ref("u", j), sp.Add(*[a * ref("y", i) for i, a in cols[j]])))
        for j in range(n):
            terms = []
            for l in range(n):
                a, b = max(j, l), min(j, l)
                if d.M[a, b] != 0:
                    terms.append(ref("mass", a, b) * ref("u", l))
            post.append((ref("v", j), sp.Add(*terms)))
            tail.append((ref("tau", j), ref("p1", j) - GAIN * ref("v", j)))
    plan.pre = pre
    plan.post = post
    plan.tail = tail
    for name, rhs in (("S1", "x"), ("S2", "y")):
        entries = dict(matrix_entries(pre, name))
        plan.order[name] = fill_reducing_order(entries, k)
        plan.pattern[name] = sparse_pattern(permute(entries, plan.order[name]), k)
        floor = [r ** 2 for r in plan.row_scale] if name == "S2" else None
        plan.fast[name] = solve_program(f"f{name[1]}_", entries, [ref(rhs, i) for i in range(k)], plan.order[name],
                                        floor)


def signed_duplicates(A: "sp.Matrix | list[dict[int, sp.Expr]]", nz: list[tuple[int, int]]
                      ) -> dict[tuple[int, int], tuple[int, int]]:
    """Entries of a row of ``A`` that are exactly +-1 times an earlier entry of the same row:
    ``{(i, j): (j0, sign)}``. Candidates must agree numerically at a random point (30 digits);
    only a symbolic proof, ``expand(A_ij - sign A_ij0) == 0``, makes them equal. An entry that
    cannot be proved equal is simply kept (no wrong answer, one missed saving). Decided once per
    form of a row (:mod:`ukgen.symbolic.canonical`): a formation's rows repeat a few forms."""
    rows: dict[int, list[int]] = {}
    for i, j in nz:
        rows.setdefault(i, []).append(j)
    cache: dict[object, list[tuple[int, int, int]]] = {}
    out: dict[tuple[int, int], tuple[int, int]] = {}
    for i, js in rows.items():
        entries = tuple(A[i][j] if isinstance(A, list) else A[i, j] for j in js)
        c = canonical(entries)
        if c is None:
            pairs = _row_duplicates(entries)
        else:
            key = (c[0], tuple(sorted(c[1].values(), key=lambda s: s.name)))
            pairs = cache.get(key)
            if pairs is None:
                pairs = cache[key] = _row_duplicates(c[0])
        for a, a0, sign in pairs:
            out[(i, js[a])] = (js[a0], sign)
    return out


def _row_duplicates(entries: tuple[sp.Expr, ...]) -> list[tuple[int, int, int]]:
    """``(a, a0, sign)``: entry ``a`` of the row is ``sign`` times the earlier entry ``a0``."""
    rng = random.Random(20221)
    symbols = sorted(set().union(*[e.free_symbols for e in entries]), key=lambda s: s.name)
    point = {s: sp.Float(rng.uniform(0.5, 2.0), 30) for s in symbols}
    value: list[sp.Expr | None] = []
    for e in entries:
        try:
            v = e.evalf(30, subs=point)
        except (ArithmeticError, TypeError, ValueError):  # pragma: no cover - evalf rarely raises
            v = None
        value.append(v if v is not None and v.is_real and v.is_finite and v != 0 else None)
    out: list[tuple[int, int, int]] = []
    seen: list[int] = []
    for a, e in enumerate(entries):
        va = value[a]
        found = False
        for a0 in seen if va is not None else []:
            v0 = value[a0]
            if v0 is None or e.free_symbols != entries[a0].free_symbols:
                continue
            for sign in (1, -1):
                if abs(va - sign * v0) <= sp.Float("1e-20") * abs(v0) and sp.expand(e - sign * entries[a0]) == 0:
                    out.append((a, a0, sign))
                    found = True
                    break
            if found:
                break
        if not found:
            seen.append(a)
    return out


def _general_products(plan: Plan, rows: list[dict[int, sp.Expr]],
                      Minv: sp.Matrix | None) -> list[tuple[sp.Symbol, sp.Expr]]:
    """S1, x and S2 for a non-diagonal Mb: W = A Mb^-1 (sparse, from the symbolic block inverse
    ``Minv``) is shared by S1 and x; with a run-time Mb the solves Z = Mb^-1 [A^T, w] stand in."""
    n, k = plan.n, plan.k
    runtime = plan.mass_mode == "runtime"
    pre: list[tuple[sp.Symbol, sp.Expr]] = []
    W: list[dict[int, sp.Expr]] = [{} for _ in range(k)]
    if not runtime:
        assert Minv is not None
        for i in range(k):
            for m in sorted({m for j in rows[i] for m in range(n) if Minv[j, m] != 0}):
                e = sp.Add(*[a * ref("minv", max(j, m), min(j, m)) for j, a in rows[i].items() if Minv[j, m] != 0])
                if e != 0:
                    W[i][m] = ref("W", i, m)
                    pre.append((W[i][m], e))
    for i in range(k):
        for l in range(i + 1):
            if runtime:
                s1 = sp.Add(*[rows[i][j] * ref("Z", j, l) for j in sorted(rows[i])])
            else:
                s1 = sp.Add(*[W[i][m] * rows[l][m] for m in sorted(W[i]) if m in rows[l]])
            if s1 != 0:
                pre.append((ref("S1", i, l), s1))
    for i in range(k):
        if runtime:
            r = ref("b", i) + sp.Add(*[a * ref("Z", j, k) for j, a in rows[i].items()])
        else:
            r = ref("b", i) + sp.Add(*[W[i][m] * ref("w", m) for m in sorted(W[i])])
        pre.append((ref("x", i), r))
    for i in range(k):
        for l in range(i + 1):
            common = rows[i].keys() & rows[l].keys()
            s2 = sp.Add(*[rows[i][j] * rows[l][j] for j in sorted(common)])
            if s2 != 0:
                pre.append((ref("S2", i, l), s2))
    return pre


def mass_groups(plan: Plan) -> dict[int, int]:
    """Diagonal Mb: representative coordinate -> group number (groups in order of appearance)."""
    return {r: g for g, r in enumerate(sorted(set(plan.mass_rep)))}


def _diag_products(plan: Plan, rows: list[dict[int, sp.Expr]]) -> list[tuple[sp.Symbol, sp.Expr]]:
    """S2 = A A^T, S1 = A Mb^-1 A^T and x = b + A Mb^-1 w for a diagonal Mb.

    Coordinates with the same nominal mass (a robot's x and y, say) form a group sharing one
    ``1/m``. Each entry of S2 is a sum of per-group partial sums G_g of products A_ik A_lk, and
    the same partial sums give S1 = sum_g G_g / m_g: the products are formed once for both.
    """
    k = plan.k
    groups = mass_groups(plan)
    group = {j: groups[r] for j, r in enumerate(plan.mass_rep)}
    rep = sorted(groups)  # rep[g]: the coordinate whose Mb^-1 entry stands for group g
    out: list[tuple[sp.Symbol, sp.Expr]] = []
    s1: list[tuple[sp.Symbol, sp.Expr]] = []
    named: dict[sp.Expr, sp.Expr] = {}  # a partial sum written once, however many groups share it
    for i in range(k):
        for l in range(i + 1):
            parts: dict[int, list[sp.Expr]] = {}
            for j in sorted(rows[i].keys() & rows[l].keys()):
                parts.setdefault(group[j], []).append(rows[i][j] * rows[l][j])
            if not parts:
                continue
            # equal partial sums (signed duplicate entries make them so) are added once:
            # S2 = sum_s count_s G_s, S1 = sum_s G_s (sum of 1/m over the groups with sum s)
            minv: dict[sp.Expr, list[sp.Expr]] = {}
            for g, terms in parts.items():
                minv.setdefault(sp.Add(*terms), []).append(ref("minv", rep[g]))
            S2 = ref("S2", i, l)
            if len(minv) == 1 and len(parts) == 1:
                (e, (mi,)), = minv.items()
                out.append((S2, e))
                s1.append((ref("S1", i, l), mi * S2))
                continue
            sums: list[tuple[sp.Expr, list[sp.Expr]]] = []
            for g, (e, ms) in enumerate(minv.items()):
                if not e.is_Add:
                    sums.append((e, ms))
                    continue
                if e not in named:
                    named[e] = ref("G", i, l, g)
                    out.append((named[e], e))
                sums.append((named[e], ms))
            out.append((S2, sp.Add(*[len(ms) * e for e, ms in sums])))
            s1.append((ref("S1", i, l), sp.Add(*[e * sp.Add(*ms) for e, ms in sums])))
    xs = []
    for i in range(k):
        parts = {}
        for j, a in sorted(rows[i].items()):
            parts.setdefault(group[j], []).append(a * ref("w", j))
        xs.append((ref("x", i), ref("b", i) + sp.Add(*[ref("minv", rep[g]) * sp.factor_terms(sp.Add(*t))
                                                         for g, t in parts.items()])))
    return out + s1 + xs
