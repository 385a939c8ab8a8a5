"""The text form of a ``ukgen check`` report (the JSON form is :meth:`CheckReport.as_dict`)."""
from __future__ import annotations

from ukgen.analysis.check.types import CheckReport, _g


def format_text(rep: CheckReport) -> str:
    """A readable report: spec, rest values, findings (errors first), the summary line."""
    times = (f"{len(rep.times)} time samples over [0, {_g(rep.times[-1])}]" if len(rep.times) > 1
             else "time-independent rows (one sample)")
    out = [f"{rep.spec} ({rep.name}): {times}, q0 and {rep.starts} seeded starts (seed {rep.seed})"
           + (", fast path" if rep.fast else "")]
    rest = ", ".join(f"{k} {'(velocity row)' if v is None else _g(v)}" for k, v in rep.rest_values.items())
    out.append(f"  rest values e*: {rest}")
    for f in rep.findings:
        who = f" [{f.constraint}]" if f.constraint else ""
        out.append(f"  {f.level}{who}: {f.message}")
    out.append(f"  summary: {rep.summary_line()}")
    return "\n".join(out) + "\n"
