"""C99 emitter of the TRUE plant: ``NAME_plant.h`` / ``NAME_plant.c``.

The plant is ``(Mb + dM) q'' + (Cb + dC) q' + Gb + dG + fb + df = tau``, the same dynamics as
:class:`ukgen.sim.plant.Plant`, but with every spec parameter and every random variable of the
uncertainty as a field of ``NAME_plant_params`` (so one compiled plant serves every sample of a
robustness campaign). It is simulation-only code: the controller never includes it.

Style and checks as the controller's C: C99, no dynamic memory, no mutable globals, no recursion,
no VLAs; expressions CSE'd by :func:`ukgen.synthesis.kernel.cse` and printed by the strict C
printer through an explicit name table; spec names only ever appear as struct fields.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import sympy as sp

from ukgen.codegen.common import check_identifiers, environment, header_comment
from ukgen.codegen.printers import c_literal, make_printer
from ukgen.core.errors import UkgenError
from ukgen.core.version import __version__
from ukgen.symbolic.derivation import Derivation
from ukgen.synthesis.kernel import cse

#: plant status bits (return value of NAME_plant_accel)
PLANT_SINGULAR = 1


@dataclass
class PlantLayout:
    """What the emitted plant looks like from outside: field order and sizes."""

    name: str
    n: int
    params: tuple[str, ...]        # spec parameters, in spec order
    random: tuple[str, ...]        # random variables, after them
    defaults: tuple[float, ...]    # nominal value of every field
    bands: tuple[str, ...]         # band constraints whose d NAME_plant_band_d evaluates
    diagonal: bool                 # the true mass matrix is structurally diagonal
    nosc: int = 0                  # oscillators sin/cos(a t + b) (NAME_plant_osc), see find_oscillators

    @property
    def fields(self) -> tuple[str, ...]:
        return self.params + self.random


def random_symbols(d: Derivation) -> dict[str, sp.Symbol]:
    """The random variables of a derivation: ``d.random`` when the derivation carries it, else every
    free symbol of ``dM, dC, dG, df`` that is not ``t``, a coordinate, a velocity or a parameter."""
    given = getattr(d, "random", None)
    if given:
        return dict(given)
    known = {d.t, *d.q, *d.qd, *d.params.values()}
    free: set[sp.Symbol] = set()
    for m in (d.dM, d.dC, d.dG, d.df):
        free |= m.free_symbols
    return {s.name: s for s in sorted(free - known, key=lambda s: s.name)}  # type: ignore[attr-defined]


def plant_expressions(d: Derivation) -> tuple[sp.Matrix, sp.Matrix]:
    """The true mass matrix ``Mb + dM`` and ``F = (Cb + dC) q' + Gb + dG + fb + df`` (symbolic)."""
    Mt = d.M + d.dM
    F = (d.C + d.dC) * sp.Matrix(d.qd) + d.G + d.dG + d.f + d.df
    return Mt, F


def find_oscillators(exprs: list[sp.Expr], t: sp.Symbol, state: set[sp.Symbol]) -> list[tuple[sp.Expr, sp.Expr]]:
    """``(u, du/dt)`` for every argument ``u`` of a ``sin`` or ``cos`` in ``exprs`` that is affine in ``t``
    with coefficients free of the state (``w t + phi`` of a disturbance, ``w`` and ``phi`` parameters or
    random variables), in a deterministic order.

    Along a time grid these are rotations: ``(sin u, cos u)`` at ``t + h`` is ``(sin u, cos u)`` at ``t``
    turned by the angle ``h du/dt``, which the chunk kernel uses instead of a libm call per stage.
    """
    args: set[sp.Expr] = set()
    for e in exprs:
        args |= {f.args[0] for f in e.atoms(sp.sin, sp.cos)}
    out = []
    for u in sorted(args, key=sp.default_sort_key):
        if t not in u.free_symbols or u.free_symbols & state:
            continue
        rate = sp.diff(u, t)
        if t in rate.free_symbols or rate.has(sp.Derivative):
            continue
        out.append((u, rate))
    return out


def band_expressions(d: Derivation) -> list[tuple[str, sp.Expr]]:
    """(name, d(q, t)) of every band constraint of the spec (symbolic parameters)."""
    return [(cs.name, d.lower(cs.fields["d"].expr)) for cs in d.model.spec.constraints if cs.kind == "band"]


def emit_plant_c(d: Derivation, random_nominal: Mapping[str, float] | None = None) -> tuple[dict[str, str], PlantLayout]:
    """``({'NAME_plant.h': text, 'NAME_plant.c': text}, layout)`` for the true plant of a derivation.

    ``random_nominal``: the nominal value of each random variable (what ``NAME_plant_default_params``
    fills in); by default the spec's (``uncertainty.random``'s ``nominal``), else 0.
    """
    spec = d.model.spec
    name = spec.name
    n = d.model.n
    if getattr(d, "B", None) is not None or getattr(d.model, "n_natural", 0):
        raise UkgenError(f"{spec.file}: the C plant has no actuators or plant constraints (M q'' + ... = tau "
                         "only); simulate this spec with --controller numpy")
    rand = random_symbols(d)
    if random_nominal is None:
        random_nominal = {k: float(r.nominal) for k, r in getattr(spec, "random", {}).items()}
    random_nominal = dict(random_nominal)
    unknown = sorted(set(random_nominal) - set(rand))
    if unknown:
        raise UkgenError(f"{spec.file}: nominal values for {', '.join(unknown)}, which the uncertainty does not use")
    clash = sorted(set(rand) & set(d.params))
    if clash:
        raise UkgenError(f"{spec.file}: random variable(s) {', '.join(clash)} shadow spec parameters")
    params = tuple(d.params)
    fields = params + tuple(rand)
    check_identifiers([name, *fields])
    defaults = tuple(float(d.model.parameters[p]) for p in params) + tuple(float(random_nominal.get(r, 0.0)) for r in rand)

    Mt, F = plant_expressions(d)
    state_syms = set(d.q) | set(d.qd)
    oscs = find_oscillators([*Mt, *F], d.t, state_syms)
    clocks: list[sp.Symbol] = []  # sin u_0, cos u_0, sin u_1, ...: osc[] of NAME_plant_osc
    osc_sub: dict[sp.Expr, sp.Symbol] = {}
    for j, (u, _) in enumerate(oscs):
        s, c = sp.Symbol(f"osc.s{j}"), sp.Symbol(f"osc.c{j}")  # never a spec identifier
        clocks += [s, c]
        osc_sub[sp.sin(u)], osc_sub[sp.cos(u)] = s, c
    if osc_sub:
        Mt, F = Mt.xreplace(osc_sub), F.xreplace(osc_sub)
    diagonal = all(Mt[i, j] == 0 for i in range(n) for j in range(n) if i != j)
    # a diagonal true mass that depends on the parameters only: qdd_i = r_i * (1 / M_ii), the reciprocal
    # loop-invariant in the chunk kernel's time loop (as BatchPlant multiplies by the inverse)
    timed_or_state = state_syms | {d.t, *clocks}
    constant_mass = diagonal and not any(Mt[i, i].free_symbols & timed_or_state for i in range(n))
    outputs: list[tuple[sp.Symbol, sp.Expr]] = []
    mass_names: dict[tuple[int, int], sp.Symbol] = {}
    for i in range(n):
        for j in range(n):
            if (diagonal and i != j) or (not diagonal and Mt[i, j] == 0):
                continue
            s = sp.Symbol(f"mass_{i}_{j}")
            mass_names[(i, j)] = s
            outputs.append((s, Mt[i, j]))
    force = [sp.Symbol(f"force_{i}") for i in range(n)]
    outputs += list(zip(force, F))
    symbols = {d.t: "t", **{s: f"q[{j}]" for j, s in enumerate(d.q)}, **{s: f"qd[{j}]" for j, s in enumerate(d.qd)},
               **{s: f"p->{nm}" for nm, s in d.params.items()}, **{s: f"p->{nm}" for nm, s in rand.items()}}
    symbols.update({s: f"osc[{i}]" for i, s in enumerate(clocks)})
    taken = set(symbols) | {s for s, _ in outputs}
    kern = cse(outputs, taken)
    names = dict(symbols)
    names.update({s: s.name for s, _ in kern.temps})
    names.update({s: s.name for s, _ in outputs})
    extra = set().union(*[e.free_symbols for _, e in kern.temps + kern.outputs]) - set(names)
    if extra:  # a symbol the plant does not know (cannot happen for a derivation's own symbols)
        raise UkgenError(f"{spec.file}: the true plant uses unknown symbol(s) {', '.join(sorted(map(str, extra)))}")
    time_temps, state_temps, stored = split_time_terms(kern.temps, kern.outputs, d.t, state_syms, clocks)
    time_names = dict(names)
    names.update({s: f"tt[{i}]" for i, s in enumerate(stored)})  # what the state part reads from tt[]
    doprint = make_printer("c", names, "double")
    time_print = make_printer("c", time_names, "double")
    decl = [f"const double {names[s]} = {doprint(e)};" for s, e in state_temps + kern.outputs]
    time_decl = [f"const double {time_names[s]} = {time_print(e)};" for s, e in time_temps]
    time_decl += [f"tt[{i}] = {time_names[s]};" for i, s in enumerate(stored)]
    state_free = set().union(*[e.free_symbols for _, e in state_temps + kern.outputs])
    time_free = set().union(*[e.free_symbols for _, e in time_temps])
    time_free |= {s for s in stored if s in set(clocks)}
    rand_syms = set(d.params.values()) | set(rand.values())

    rhs = dict(kern.outputs)
    first: dict[sp.Expr, str] = {}
    for i in range(n):  # one zero test per distinct diagonal mass (no repeated conditions)
        if (i, i) in mass_names:
            first.setdefault(rhs[mass_names[(i, i)]], names[mass_names[(i, i)]])
    pivots = list(first.values())

    bands = band_expressions(d)
    band_code: list[str] = []
    if bands:
        bsyms = [sp.Symbol(f"band_{i}") for i in range(len(bands))]
        bk = cse(list(zip(bsyms, [e for _, e in bands])), set(symbols) | set(bsyms))
        bnames = dict(symbols)
        bnames.update({s: s.name for s, _ in bk.temps})
        bnames.update({s: f"d[{i}]" for i, s in enumerate(bsyms)})
        bprint = make_printer("c", bnames, "double")
        band_code = [f"const double {bnames[s]} = {bprint(e)};" for s, e in bk.temps]
        band_code += [f"{bnames[s]} = {bprint(e)};" for s, e in bk.outputs]
        uses_qd = set().union(*[e.free_symbols for _, e in bk.temps + bk.outputs]) & set(d.qd)
        if uses_qd:
            raise UkgenError(f"{spec.file}: a band's d uses velocities")
    band_uses = set().union(*[e.free_symbols for _, e in bands]) if bands else set()

    ctx = dict(
        name=name, NAME=name.upper(), n=n, fields=fields, nparams=len(params), nrandom=len(rand),
        defaults=[c_literal(v, "double", f"the nominal value of {f!r}") for f, v in zip(fields, defaults)],
        comment=header_comment(__version__, spec.file, spec.sha256), coordinates=list(spec.coordinates),
        random=list(rand), diagonal=diagonal, body=decl, pivots=pivots,
        mass={(i, j): names[s] for (i, j), s in mass_names.items()}, force=[names[s] for s in force],
        band_names=[b for b, _ in bands], band_code=band_code,
        band_uses_t=d.t in band_uses, band_uses_p=bool(band_uses & (set(d.params.values()) | set(rand.values()))),
        band_uses_q=bool(band_uses & set(d.q)),
        uses_t=d.t in state_free, uses_q=bool(state_free & set(d.q)), uses_qd=bool(state_free & set(d.qd)),
        uses_p=bool(state_free & rand_syms), uses_tt=bool(stored), ntime=len(stored), time_body=time_decl,
        time_uses_t=d.t in time_free, time_uses_p=bool(time_free & rand_syms), time_uses_osc=bool(time_free & set(clocks)),
        nosc=len(oscs), osc_body=osc_code(oscs, symbols),
        singular=PLANT_SINGULAR, constant_mass=constant_mass,
    )
    env = environment()
    files = {
        f"{name}_plant.h": env.get_template("c/plant.h.jinja").render(**ctx),
        f"{name}_plant.c": env.get_template("c/plant.c.jinja").render(**ctx),
    }
    layout = PlantLayout(name, n, params, tuple(rand), defaults, tuple(b for b, _ in bands), diagonal, len(oscs))
    return files, layout



#: One plant's summary row of the chunk kernel, in order (``NAME_CHUNK_<FIELD>`` indices in the C).
CHUNK_SUMMARY = ("completed", "stop", "stop_t", "t_end", "samples", "beta_norm_initial", "beta_norm_final",
                 "beta_norm_max_after_transient", "beta_norm_max_defined_after_transient", "beta_norm_max",
                 "beta_norm_max_t", "tau_abs_max", "tau_norm_max", "status_or", "status_nonzero_samples",
                 "beta_undefined_samples")
#: Why a plant stopped (the ``stop`` field), as the stop events of ``ukgen simulate``.
CHUNK_STOPS = ("none", "nonfinite_control", "nonfinite_state", "plant_singular")


def emit_chunk_c(layout: PlantLayout, spec_file: str, spec_sha256: str) -> dict[str, str]:
    """``{'NAME_chunk.c': text}``: the runtime-only chunk loop that includes ``NAME.c`` (a double build
    of the controller) and ``NAME_plant.c`` (see templates/c/chunk.c.jinja)."""
    check_identifiers([layout.name, *layout.fields])
    ctx = dict(name=layout.name, NAME=layout.name.upper(), fields=layout.fields, nbands=len(layout.bands),
               summary=CHUNK_SUMMARY, stops=CHUNK_STOPS, nosc=layout.nosc, comment=header_comment(__version__, spec_file, spec_sha256))
    return {f"{layout.name}_chunk.c": environment().get_template("c/chunk.c.jinja").render(**ctx)}


def osc_code(oscs: list[tuple[sp.Expr, sp.Expr]], symbols: dict) -> dict[str, list[str]]:
    """C statements of ``NAME_plant_osc`` (``osc[2j] = sin u_j``, ``osc[2j+1] = cos u_j`` at ``t``) and of
    ``NAME_plant_osc_rate`` (``rate[j] = du_j/dt``, parameters only)."""
    if not oscs:
        return {"osc": [], "rate": []}
    outs = []
    for j, (u, _) in enumerate(oscs):
        outs += [(sp.Symbol(f"osc_{2 * j}"), sp.sin(u)), (sp.Symbol(f"osc_{2 * j + 1}"), sp.cos(u))]
    rates = [(sp.Symbol(f"rate_{j}"), r) for j, (_, r) in enumerate(oscs)]
    code = {}
    for key, outputs, target in (("osc", outs, "osc"), ("rate", rates, "rate")):
        kern = cse(outputs, set(symbols) | {s for s, _ in outputs})
        names = {k: v for k, v in symbols.items() if not v.startswith("osc[")}
        names.update({s: s.name for s, _ in kern.temps})
        names.update({s: f"{target}[{i}]" for i, (s, _) in enumerate(outputs)})
        pr = make_printer("c", names, "double")
        code[key] = [f"const double {names[s]} = {pr(e)};" for s, e in kern.temps]
        code[key] += [f"{names[s]} = {pr(e)};" for s, e in kern.outputs]
    return code


def split_time_terms(temps: list[tuple[sp.Symbol, sp.Expr]], outputs: list[tuple[sp.Symbol, sp.Expr]], t: sp.Symbol,
                     state: set[sp.Symbol], clocks: list[sp.Symbol] = ()) -> tuple[list, list, list[sp.Symbol]]:
    """Split CSE temporaries into the part that depends on ``t`` but not on the state (``sin(w t)`` of a
    disturbance: evaluated once per distinct time, RK4's two midpoint stages share it) and the rest.

    ``clocks``: symbols that stand for functions of ``t`` alone (the oscillators' sin and cos), read by
    the time part; the state part gets the ones it uses through ``tt[]`` like time temporaries.

    Returns (time temporaries with the parameter-only ones they need, the state part's temporaries with
    the parameter-only ones it needs, the time temporaries and clocks the state part reads, in order).
    """
    timed = {t, *clocks}
    deps = {s: e.free_symbols for s, e in temps}
    kind: dict[sp.Symbol, str] = {}  # 'Q' state, 'T' time only, 'P' parameters / constants only
    for s, e in temps:
        fs = deps[s]
        if fs & state or any(kind.get(x) == "Q" for x in fs):
            kind[s] = "Q"
        elif fs & timed or any(kind.get(x) == "T" for x in fs):
            kind[s] = "T"
        else:
            kind[s] = "P"

    def closure(roots: set[sp.Symbol], allowed: str) -> set[sp.Symbol]:
        need: set[sp.Symbol] = set()
        stack = [x for x in roots if x in deps]
        while stack:
            x = stack.pop()
            if x in need or kind[x] not in allowed:
                continue
            need.add(x)
            stack.extend(y for y in deps[x] if y in deps)
        return need

    state_roots = set().union(*[e.free_symbols for _, e in outputs]) if outputs else set()
    state_need = closure(state_roots, "QP")
    reads = set().union(state_roots, *[deps[y] for y in state_need])
    stored_set = {x for x in reads if kind.get(x) == "T" or x in clocks}
    time_need = closure(stored_set, "TP")
    stored = [s for s, _ in temps if s in stored_set] + [c for c in clocks if c in stored_set]
    return ([st for st in temps if st[0] in time_need], [st for st in temps if st[0] in state_need], stored)
