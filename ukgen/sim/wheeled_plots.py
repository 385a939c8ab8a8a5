"""Plots of a simulation with actuators (issue 17): robot paths with unicycles drawn as oriented
triangles, and the inputs against their limits."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: triangles drawn along each unicycle's path
TRIANGLES = 12
#: beyond this many robots / inputs: no legend entry per robot, the inputs as an envelope
MAX_LINES = 12


def plot_wheeled(res: Any, out: Path, figure, save) -> dict[str, Path]:
    """``paths.png`` (formations) and ``inputs.png``; ``figure``/``save`` are the report's helpers."""
    files: dict[str, Path] = {}
    t = res.t
    if not len(t):
        return files
    if res.robots and getattr(res, "robot_index", None):
        fig, ax = figure(1, 1, (7, 6))
        a = ax[0, 0]
        span = float(np.ptp(res.q[:, [i for ix, iy, _ in res.robot_index for i in (ix, iy)]]) or 1.0)
        size = 0.03 * span
        many = len(res.robots) > MAX_LINES
        for r, (name, (ix, iy, ith)) in enumerate(zip(res.robots, res.robot_index)):
            label = f"{name}" + (" (axle centre)" if ith is not None else "")
            line, = a.plot(res.q[:, ix], res.q[:, iy], lw=0.8 if many else 1.2,
                           label=(f"{len(res.robots)} robots" if r == 0 else None) if many else label)
            color = line.get_color()
            if ith is not None:
                if getattr(res, "points", None) is not None:
                    a.plot(res.points[:, r, 0], res.points[:, r, 1], ls="--", lw=0.8, color=color, alpha=0.7,
                           label=("reference points" if r == 0 else None) if many else f"{name} reference point")
                for k in np.linspace(0, len(t) - 1, TRIANGLES).astype(int):
                    x, y, th = res.q[k, ix], res.q[k, iy], res.q[k, ith]
                    c, s = np.cos(th), np.sin(th)
                    tri = np.array([[2.0, 0.0], [-1.0, 0.8], [-1.0, -0.8]]) * size
                    rot = tri @ np.array([[c, s], [-s, c]]) + [x, y]
                    a.fill(rot[:, 0], rot[:, 1], color=color, alpha=0.8 if k in (0, len(t) - 1) else 0.45, lw=0)
            else:
                a.plot(res.q[0, ix], res.q[0, iy], "o", color=color, ms=6)
                a.plot(res.q[-1, ix], res.q[-1, iy], "s", color=color, ms=5)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("x")
        a.set_ylabel("y")
        a.set_title(f"paths of {res.name}: unicycles as oriented triangles ({TRIANGLES} poses), dashed: "
                    "reference points", fontsize=9)
        a.legend(fontsize=7)
        files["plot_paths"] = save(fig, out / "paths.png")
    U = res.u
    fig, ax = figure(1, 1, (8, 4))
    a = ax[0, 0]
    limits = getattr(res, "u_limits", None)
    if len(res.u_names) > MAX_LINES:  # the envelope over every input and the limits
        a.fill_between(t, np.nanmin(U, axis=1), np.nanmax(U, axis=1), color="0.7",
                       label=f"min..max over {len(res.u_names)} inputs")
        for lim in sorted(set(float(x) for x in limits)) if limits is not None else []:
            for sgn in (1, -1):
                a.axhline(sgn * lim, color="r", ls=":", lw=0.8)
    else:
        for j, nm in enumerate(res.u_names):
            line, = a.plot(t, U[:, j], lw=0.9, label=nm)
            if limits is not None:
                for sgn in (1, -1):
                    a.axhline(sgn * limits[j], color=line.get_color(), ls=":", lw=0.8)
    sat = (np.asarray(res.status) & 64) != 0
    if sat.any():
        a.fill_between(t, 0, 1, where=sat, transform=a.get_xaxis_transform(), color="0.85", zorder=0,
                       label="SATURATED")
    a.set_xlabel("t [s]")
    a.set_ylabel("u")
    a.set_title(f"inputs of {res.name} (dotted: limits)", fontsize=9)
    a.legend(fontsize=7, ncol=3)
    files["plot_inputs"] = save(fig, out / "inputs.png")
    return files
