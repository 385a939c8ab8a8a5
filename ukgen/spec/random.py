"""Random uncertainty of a spec: ``uncertainty.random`` and ``uncertainty.initial``.

``uncertainty.random`` names variables that ``ukgen sweep`` samples once per plant::

    random:
      dm1: {uniform: [-0.10, 0.20]}
      amp: {normal: {mean: 0.2, std: 0.05}, nominal: 0.2}
      k:   {normal: {mean: 1, std: 0.5, truncate: [0, 2]}}
      mu:  {choice: [0.0, 0.1, 0.3]}

They may appear only in ``uncertainty.dM``, ``dC``, ``dG``, ``df`` (the true plant): the controller never
sees them. ``ukgen simulate`` uses each variable's :attr:`Distribution.nominal` (``nominal:`` if given,
else the midpoint / mean / first choice; it must lie in the support).

``uncertainty.initial`` perturbs the initial state per plant: ``{q: {normal_std: s}, qd: {normal_std:
[s1, ..., sn]}}`` adds ``N(0, s^2)`` to each coordinate (a scalar applies to every coordinate).

Sampling (:func:`draw`) is fixed per plant: one draw per variable in spec order (uniform:
``rng.uniform``; normal: ``rng.normal``, or one ``rng.random()`` through the truncated normal's inverse
CDF; choice: ``rng.integers``), then ``n`` normals for ``q`` and ``n`` for ``qd`` if given.
"""
from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ukgen.core.errors import Location, SpecError
from ukgen.core.limits import MAX_PARAMETERS
from ukgen.spec.yamlnode import Node, _pos

KINDS = ("uniform", "normal", "choice")
#: The sections where random variables may appear.
ALLOWED_IN = ("dM", "dC", "dG", "df")


@dataclass(frozen=True)
class Distribution:
    """One random variable: ``kind`` with ``params`` (uniform: (lo, hi); normal: (mean, std); choice:
    the values), an optional ``truncate`` interval (normal only) and the nominal value."""

    name: str
    kind: str
    params: tuple[float, ...]
    nominal: float
    truncate: tuple[float, float] | None = None
    loc: Location | None = None
    path: str = ""

    def support(self) -> tuple[float, float]:
        """The interval the samples lie in (``(-inf, inf)`` for an untruncated normal with std > 0)."""
        if self.kind == "uniform":
            return self.params[0], self.params[1]
        if self.kind == "choice":
            return min(self.params), max(self.params)
        if self.truncate is not None:
            return self.truncate
        mean, std = self.params
        return (mean, mean) if std == 0 else (-math.inf, math.inf)

    def draw(self, rng: np.random.Generator) -> float:
        """One sample (exactly one call on ``rng``)."""
        if self.kind == "uniform":
            return float(rng.uniform(self.params[0], self.params[1]))
        if self.kind == "choice":
            return float(self.params[int(rng.integers(len(self.params)))])
        mean, std = self.params
        if self.truncate is None:
            return float(rng.normal(mean, std))
        u = float(rng.random())
        if std == 0:
            return mean
        return min(max(_truncated_normal_ppf(u, mean, std, *self.truncate), self.truncate[0]), self.truncate[1])


def _truncated_normal_ppf(u: float, mean: float, std: float, lo: float, hi: float) -> float:
    """The inverse CDF of N(mean, std^2) restricted to [lo, hi] at u in [0, 1). When both bounds lie in
    one tail the interval's CDF values are taken as logarithms (log_ndtr, inverted by ndtri_exp), so a
    window 40 or 1000 standard deviations out neither cancels nor underflows to the far bound."""
    import math

    from scipy.special import log_ndtr, ndtr, ndtri, ndtri_exp

    a, b = (lo - mean) / std, (hi - mean) / std
    if a >= 0 or b <= 0:
        # mirror the upper tail onto the lower one: z in [-b, -a] there, and u counts from the far side
        near, far = (-b, -a) if a >= 0 else (a, b)
        v = 1.0 - u if a >= 0 else u
        la, lb = float(log_ndtr(near)), float(log_ndtr(far))   # la <= lb
        # log(Phi(near) + v (Phi(far) - Phi(near))) = lb + log(e^(la - lb) + v (1 - e^(la - lb)))
        r = math.exp(la - lb)
        inner = r + v * (1.0 - r)
        z = float(ndtri_exp(lb + math.log(inner))) if inner > 0 else near
        return mean - std * z if a >= 0 else mean + std * z
    pa, pb = float(ndtr(a)), float(ndtr(b))
    return mean + std * float(ndtri(pa + u * (pb - pa)))


@dataclass(frozen=True)
class InitialPerturbation:
    """Standard deviations of the normal perturbation added to ``q0`` and ``qd0`` (None: none)."""

    q_std: tuple[float, ...] | None = None
    qd_std: tuple[float, ...] | None = None


def draw(random: dict[str, Distribution], initial: InitialPerturbation | None, n: int,
         rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One plant's sample: (values of the random variables in spec order, dq0, dqd0)."""
    vals = np.array([d.draw(rng) for d in random.values()], dtype=float)
    dq = np.zeros(n)
    dqd = np.zeros(n)
    if initial is not None and initial.q_std is not None:
        dq = rng.normal(0.0, np.asarray(initial.q_std, dtype=float), size=n)
    if initial is not None and initial.qd_std is not None:
        dqd = rng.normal(0.0, np.asarray(initial.qd_std, dtype=float), size=n)
    return vals, dq, dqd


def nominal_values(random: dict[str, Distribution]) -> dict[str, float]:
    """``{name: nominal value}``: what ``ukgen simulate`` and the load-time checks use."""
    return {k: d.nominal for k, d in random.items()}


# ---------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------
def declared_names(uncertainty_value: object) -> set[str]:
    """The names under ``uncertainty.random`` in the raw YAML (before parsing), for error messages."""
    if isinstance(uncertainty_value, dict):
        rnd = uncertainty_value.get("random")
        if isinstance(rnd, dict):
            return {str(k) for k in rnd}
    return set()


_UNKNOWN = re.compile(r"unknown symbol '(\w+)'")


def misuse(exc: SpecError, names: set[str]) -> SpecError:
    """A located "may be used only in uncertainty" error when ``exc`` is an unknown-symbol error on a
    random variable's name; else ``exc`` itself."""
    m = _UNKNOWN.match(exc.message)
    if m and m.group(1) in names:
        return SpecError(f"random variable {m.group(1)!r} may be used only in 'uncertainty' "
                         f"({', '.join(ALLOWED_IN)}): the controller and the constraints never see it",
                         exc.location, exc.path)
    return exc


def parse_random(node: Node, claim: Callable[[str, Node, str], None]) -> dict[str, Distribution]:
    """``uncertainty.random``: ``{name: {uniform|normal|choice: ..., nominal: x}}``. ``claim`` reserves
    each name (the loader's duplicate / reserved-name check)."""
    if node.value is None:
        return {}
    if not node.is_map():
        raise node.error("expected a mapping of random variables ({name: {uniform: [lo, hi]}}, ...)")
    if len(node.value) > MAX_PARAMETERS:
        raise node.error(f"{len(node.value)} random variables: at most {MAX_PARAMETERS} (see 'Limits' in the README)")
    items = node.mapping(optional=[str(k) for k in node.value])
    out: dict[str, Distribution] = {}
    for key, child in items.items():
        kline, kcol = _pos(node.value, key, "key")
        knode = Node(key, child.file, child.path, kline or child.line, kcol or child.col)
        knode.identifier("random variable")
        claim(key, knode, "random variable")
        out[key] = _distribution(key, child)
    return out


def _distribution(name: str, node: Node) -> Distribution:
    if not node.is_map():
        raise node.error(f"random variable {name!r}: expected a mapping with one of {', '.join(KINDS)} "
                         "(e.g. {uniform: [lo, hi]})")
    keys = [str(k) for k in node.value]
    for k in keys:
        if k not in KINDS and k not in ("nominal", "truncate"):
            kline, kcol = _pos(node.value, k, "key")
            raise SpecError(f"unknown distribution {k!r} (one of {', '.join(KINDS)}; optional nominal, truncate)",
                            Location(node.file, kline or node.line, kcol or node.col), f"{node.path}.{k}")
    m = node.mapping(optional=[*KINDS, "nominal", "truncate"])
    kinds = [k for k in KINDS if k in m]
    if len(kinds) != 1:
        raise node.error(f"random variable {name!r}: give exactly one distribution out of {', '.join(KINDS)}")
    kind = kinds[0]
    sub = m[kind]
    truncate = None
    if kind == "uniform":
        lo, hi = (x.number() for x in sub.seq(length=2))
        if lo > hi:
            raise sub.error(f"uniform [lo, hi] needs lo <= hi, got lo = {lo:g} > hi = {hi:g}")
        params: tuple[float, ...] = (lo, hi)
        default = (lo + hi) / 2
    elif kind == "normal":
        nm = sub.mapping(required=["mean", "std"], optional=["truncate"])
        mean = nm["mean"].number()
        std = nm["std"].number()
        if std < 0:
            raise nm["std"].error(f"normal std must be >= 0, got {std:g}")
        if "truncate" in nm and "truncate" in m:
            raise m["truncate"].error("give 'truncate' once (inside 'normal' or next to it)")
        tnode = nm.get("truncate") or m.get("truncate")
        if tnode is not None:
            tlo, thi = (x.number() for x in tnode.seq(length=2))
            if not tlo < thi:
                raise tnode.error(f"truncate [lo, hi] needs lo < hi, got lo = {tlo:g}, hi = {thi:g}")
            if std == 0 and not tlo <= mean <= thi:
                raise tnode.error(f"std is 0 and the mean {mean:g} is outside truncate [{tlo:g}, {thi:g}]")
            truncate = (tlo, thi)
        params = (mean, std)
        default = mean
    else:
        values = [x.number() for x in sub.seq()]
        if not values:
            raise sub.error("choice needs at least one value")
        params = tuple(values)
        default = values[0]
    if kind != "normal" and "truncate" in m:
        raise m["truncate"].error("'truncate' applies to a normal distribution only")
    nominal = m["nominal"].number() if "nominal" in m else default
    dist = Distribution(name, kind, params, nominal, truncate, node.loc, node.path)
    where = m.get("nominal") or sub
    lo, hi = dist.support()
    if kind == "choice" and nominal not in params:
        raise where.error(f"nominal {nominal:g} is not one of the choices")
    if not lo <= nominal <= hi:
        raise where.error(f"nominal {nominal:g} is outside the distribution's support [{lo:g}, {hi:g}]"
                          + ("" if "nominal" in m else " (give 'nominal:')"))
    return dist


def parse_initial(node: Node, n: int) -> InitialPerturbation:
    """``uncertainty.initial``: ``{q: {normal_std: s | [s1..sn]}, qd: {...}}`` (at least one of q, qd)."""
    m = node.mapping(optional=["q", "qd"])
    if not m:
        raise node.error("give 'q' and/or 'qd' (e.g. q: {normal_std: 0.05})")
    out: dict[str, tuple[float, ...]] = {}
    for key, child in m.items():
        sm = child.mapping(required=["normal_std"])
        sn = sm["normal_std"]
        if sn.is_seq():
            stds = tuple(x.number(nonnegative=True) for x in sn.seq(length=n))
        else:
            stds = (sn.number(nonnegative=True),) * n
        out[key] = stds
    return InitialPerturbation(out.get("q"), out.get("qd"))


def names_of(random: dict[str, Distribution]) -> Sequence[str]:
    """The random variables' names in spec order (the order of every value vector)."""
    return list(random)
