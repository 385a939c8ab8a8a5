"""The findings of ``ukgen check`` at the initial state, for velocity rows and for vanishing rows."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ukgen.analysis.check.solve import Solution
from ukgen.analysis.check.types import COND_WARN, VANISH_TOL, Finding, _g, _names

def initial_findings(ck: Any, findings: list[Finding]) -> dict[str, Any]:
    prob = ck.prob
    A, c = prob.abc()(prob.q0, 0.0)
    A = np.array(A, dtype=float).reshape(ck.k, prob.n)
    c = np.array(c, dtype=float).ravel()
    beta = A @ prob.qd0 - c
    s = np.linalg.svd(A, compute_uv=False)
    cond = float((s[0] / s[-1]) ** 2) if s[-1] > 0 else math.inf
    zero = [r.name for r, a in zip(prob.rows, A) if np.linalg.norm(a) <= VANISH_TOL * r.scale]
    bands = {}
    for i, r in enumerate(prob.rows):
        if r.kind == "band":
            d = float(prob.quantity(i)(prob.q0, 0.0))
            inside = r.lower2 < d < r.upper2  # type: ignore[operator]
            bands[r.name] = {"d": d, "lower2": r.lower2, "upper2": r.upper2, "inside": inside}
            if not inside:
                findings.append(Finding("error", r.name, f"initial d = {_g(d)} outside ({_g(r.lower2)}, "
                                                          f"{_g(r.upper2)})"))
    for name in zero:
        findings.append(Finding("warning", name, "the row is zero at the initial state: the controller drops it "
                                                  "there (status bit 1/2, rank loss)"))
    if cond > COND_WARN:
        findings.append(Finding("warning", None, f"cond(A A^T) = {_g(cond)} at the initial state (above "
                                                 f"{COND_WARN:g})"))
    findings.append(Finding("info", None, f"initial state: ||beta(0)|| = {_g(float(np.linalg.norm(beta)))}, "
                            f"cond(A A^T) = {_g(cond)}" + "".join(
                                f", {n} d = {_g(b['d'])} in ({_g(b['lower2'])}, {_g(b['upper2'])})"
                                for n, b in bands.items())))
    return {"q": [float(x) for x in prob.q0], "qd": [float(x) for x in prob.qd0],
            "beta_norm": float(np.linalg.norm(beta)), "beta": [float(x) for x in beta], "cond_AAT": cond,
            "zero_rows": zero, "bands": bands}


def velocity_findings(ck: Any, good: list[tuple[float, Solution]], findings: list[Finding]) -> None:
    """Raw velocity rows at the consistent configurations: q' = 0, or a q' from the rank test."""
    raw = [i for i, r in enumerate(ck.prob.rows) if r.is_raw]
    if not raw:
        return
    names = _names([ck.prob.rows[i].name for i in raw])
    everything = set(range(ck.k))
    at_rest = []
    where = None
    for t, s in good:
        z = ck.sol.solve_rest(s.q, t, everything, True, qd_zero=True)
        at_rest.append(z.worst <= ck.tol)
        where = z.q if where is None else where
    if all(at_rest):
        findings.append(Finding("info", names, "the rest velocity q' = 0 satisfies A q' = c of the velocity "
                                               "row(s) at a consistent configuration (q = "
                                               f"[{', '.join(_g(x) for x in where)}]"
                                               f"{'' if len(good) == 1 else ' at t = 0; one at every time sample'})"))
        return
    t, s = good[at_rest.index(False)]
    A, c = ck.prob.abc()(s.q, t)
    A = np.array(A, dtype=float).reshape(ck.k, ck.prob.n)
    c = np.array(c, dtype=float).ravel()
    r1 = int(np.linalg.matrix_rank(A, tol=1e-9 * max(1.0, float(np.abs(A).max()))))
    r2 = int(np.linalg.matrix_rank(np.column_stack([A, c]), tol=1e-9 * max(1.0, float(np.abs(A).max()))))
    findings.append(Finding("info", names, f"q' = 0 does not satisfy the velocity row(s) at the rest "
                                           f"configuration{'' if len(ck.times) == 1 else ' at t = ' + _g(t)}; "
                                           f"the rows leave a solution q' of A q' = c there (rank A = {r1} = "
                                           f"rank [A | c] = {r2})"))


def vanishing_findings(ck: Any, extra: list[np.ndarray], findings: list[Finding]) -> list[dict[str, Any]]:
    out = []
    prob = ck.prob
    for i, u, q in ck.vanishing(extra):
        row = prob.rows[i]
        qname, rest = ck._rest_display(row)
        v = ck._display(row, u)
        span = max(1.0, abs(v))
        at_rest = any(abs(v - r) <= 1e-4 * span for r in rest)
        locus = f"{qname} = {_g(v)}"
        where = {name: float(x) for name, x in zip(prob.model.coordinates, q)}
        what = ("the row is zero there: the controller drops it (status bit 1/2, rank loss; "
                "the row's force vanishes)")
        if row.kind == "band":
            text = (f"the band row vanishes on the whole level set {locus} (the centre of the band, "
                    f"(lower^2 + upper^2)/2, where the barrier is largest): every trajectory through the band's "
                    f"middle crosses it; {what}")
        else:
            text = f"the row's gradient vanishes at {locus} (q = [{', '.join(_g(x) for x in q)}]); {what}"
        if at_rest:
            text += "; this is on the row's rest set: the controller would converge to a rank loss"
        findings.append(Finding("warning" if at_rest else "info", row.name, text))
        out.append({"constraint": row.name, "locus": locus, "at": where})
    return out
