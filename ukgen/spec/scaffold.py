"""``ukgen scaffold formation``: write a valid formation spec for N robots on a chain, ring or grid.

The generated spec has, per robot, a mass ``m<i>``, a viscous damping ``c<i>``, an
initial position and velocity, and an arrival target ``(xt<i>, yt<i>[, zt<i>])``; per
neighbour pair of the topology a spacing band on the squared distance
``d = |p_i - p_j|^2`` with shared bounds ``d_min < |p_i - p_j| < d_max``.

Layout (all numbers deterministic, no randomness):

* initial positions on the topology's natural shape with neighbour spacing close to
  ``SPACING`` = 2 (chain: a zig-zag line, ring: a regular polygon, grid: a lattice
  with a small deterministic jitter so no configuration is degenerate), so every
  initial spacing is well inside the band ``(d_min, d_max) = (1, 4)``;
* targets are the initial formation turned by 30 degrees about its centroid and
  translated by a fixed offset (a rigid motion), so neighbour target distances equal
  the initial spacings; with the arrival radius 0.25 the spacing on arrival stays
  within ``2 +- 0.6``, inside the band. The turn keeps ``A`` at full row rank.

ukgen needs ``k <= n`` (constraints <= coordinates = dim * N). Bands come first;
if bands plus one arrival per robot exceed ``n`` (a 2-D grid of more than a
2 x 2 block), arrival constraints are dropped for evenly spread robots until
``k = n``, and the spec's description says which robots keep theirs.
"""
from __future__ import annotations

import math
import re

from ukgen.core.errors import UkgenError

TOPOLOGIES = ("chain", "ring", "grid")
SPACING = 2.0
D_MIN, D_MAX = 1.0, 4.0
ARRIVAL_RADIUS = 0.25
ARRIVAL_GAIN = 0.5
OFFSET = (6.0, 4.0, 2.0)
TURN = math.pi / 6  # targets: the formation turned by 30 degrees about its centroid, then moved by OFFSET
AXES = "xyz"


def _grid_shape(n_robots: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n_robots))
    rows = math.ceil(n_robots / cols)
    return rows, cols


def formation_layout(n_robots: int, topology: str, dim: int = 2
                     ) -> tuple[list[list[float]], list[tuple[int, int]]]:
    """Initial positions (``dim`` numbers per robot) and neighbour edges ``(i, j)``, ``i < j``, 0-based."""
    if topology not in TOPOLOGIES:
        raise UkgenError(f"unknown topology {topology!r} ({', '.join(TOPOLOGIES)})")
    if dim not in (2, 3):
        raise UkgenError(f"dim must be 2 or 3, got {dim}")
    if n_robots < 2:
        raise UkgenError(f"a formation needs at least 2 robots, got {n_robots}")
    pos: list[list[float]] = []
    edges: list[tuple[int, int]] = []
    if topology == "chain":
        for i in range(n_robots):
            pos.append([SPACING * i, 0.3 * (i % 2)])
        edges = [(i, i + 1) for i in range(n_robots - 1)]
    elif topology == "ring":
        if n_robots == 2:
            pos = [[0.0, 0.0], [SPACING, 0.0]]
            edges = [(0, 1)]
        else:
            radius = SPACING / (2.0 * math.sin(math.pi / n_robots))
            for i in range(n_robots):
                a = 2.0 * math.pi * i / n_robots
                pos.append([radius * math.cos(a), radius * math.sin(a)])
            edges = [(i, i + 1) for i in range(n_robots - 1)] + [(0, n_robots - 1)]
    else:
        rows, cols = _grid_shape(n_robots)
        index = {}
        for i in range(n_robots):
            r, c = divmod(i, cols)
            index[(r, c)] = i
            # a small deterministic jitter keeps the lattice generic (no exactly collinear rows)
            pos.append([SPACING * c + 0.1 * ((i * 7) % 3 - 1), SPACING * r + 0.1 * ((i * 5) % 3 - 1)])
        for (r, c), i in sorted(index.items(), key=lambda kv: kv[1]):
            for nb in ((r, c + 1), (r + 1, c)):
                if nb in index:
                    edges.append((i, index[nb]))
    if dim == 3:
        pos = [p + [0.2 * (i % 3)] for i, p in enumerate(pos)]
    return [[round(x, 6) for x in p] for p in pos], edges


def formation_targets(pos: list[list[float]]) -> list[list[float]]:
    """The initial formation turned by ``TURN`` about its centroid (about z in 3-D) and moved by ``OFFSET``.

    A rigid motion keeps every neighbour distance; the turn makes the arrival rows
    ``2 (p_i - target_i)`` point in different directions, so together with the bands they
    have full rank (with a pure translation they would all be parallel and leave the
    translation across ``OFFSET`` unconstrained).
    """
    dim = len(pos[0])
    c = [sum(p[a] for p in pos) / len(pos) for a in range(dim)]
    co, si = math.cos(TURN), math.sin(TURN)
    out = []
    for p in pos:
        x, y = p[0] - c[0], p[1] - c[1]
        t = [c[0] + co * x - si * y + OFFSET[0], c[1] + si * x + co * y + OFFSET[1]]
        if dim == 3:
            t.append(p[2] + OFFSET[2])
        out.append([round(v, 6) for v in t])
    return out


def _check_name(name: str) -> None:
    """The spec loader's own rule for a spec name (C and Python keywords, reserved names, length).

    The loader reads ``name`` right after ``version``, so a minimal document is enough (parsing the
    whole scaffold would cost seconds for hundreds of robots); errors elsewhere in it are ignored.
    """
    from ukgen.core.errors import SpecError
    from ukgen.spec.loader import parse_spec

    try:
        parse_spec(f"version: 1\nname: {name}\nsystem: {{}}\nconstraints: []\ncontroller: {{}}\n", "--name")
    except SpecError as exc:
        if exc.path == "name":
            raise UkgenError(f"--name {name!r}: {exc.message}") from None


def _fmt(x: float) -> str:
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


def scaffold_formation(n_robots: int, topology: str = "chain", dim: int = 2, name: str | None = None) -> str:
    """The YAML text of a valid formation spec (see the module docstring for the layout)."""
    pos, edges = formation_layout(n_robots, topology, dim)
    name = name or f"formation_{topology}_{n_robots}_{dim}d"
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):  # keeps the YAML below well-formed
        raise UkgenError(f"spec name {name!r} is not an identifier (letters, digits, underscores)")
    _check_name(name)
    axes = AXES[:dim]
    n = dim * n_robots
    if len(edges) > n:  # cannot happen for these topologies; kept as a guard
        raise UkgenError(f"{len(edges)} bands exceed the {n} coordinates")
    keep = min(n_robots, n - len(edges))
    if keep == n_robots:
        arrivals = list(range(n_robots))
    else:
        arrivals = sorted({round(j * n_robots / keep) % n_robots for j in range(keep)})
        j = 0
        while len(arrivals) < keep:  # rounding collisions: fill with the lowest free indices
            if j not in arrivals:
                arrivals.append(j)
            j += 1
        arrivals.sort()
    dropped = [i for i in range(n_robots) if i not in arrivals]

    desc = [
        f"Scaffold: {n_robots} point-mass robots in {dim}-D on a {topology} "
        f"(ukgen scaffold formation --robots {n_robots} --topology {topology} --dim {dim}).",
        f"{len(edges)} spacing bands d_min < |p_i - p_j| < d_max on neighbour pairs, "
        f"{len(arrivals)} arrival constraints; targets = the initial formation turned by 30 degrees about "
        f"its centroid and moved by ({', '.join(_fmt(o) for o in OFFSET[:dim])}).",
    ]
    if topology == "ring" and n_robots == 2:
        desc.append("A ring of 2 robots has a single neighbour pair (the same as a chain).")
    if dropped:
        desc.append(
            f"k <= n: {len(edges)} bands + {n_robots} arrivals would exceed the {n} coordinates, so the "
            f"arrival constraints of robots {', '.join(f'r{i + 1}' for i in dropped)} were dropped "
            f"(robots {', '.join(f'r{i + 1}' for i in arrivals)} keep theirs).")

    out: list[str] = [
        f"# Generated by `ukgen scaffold formation --robots {n_robots} --topology {topology} --dim {dim}`.",
        "version: 1",
        f"name: {name}",
        "description: >",
    ]
    out += [f"  {line}" for line in desc]
    out += ["", "parameters:"]
    for i in range(n_robots):
        out.append(f"  m{i + 1}: {_fmt(20 + (i % 3))}")
    for i in range(n_robots):
        out.append(f"  c{i + 1}: {_fmt(1.1)}")
    out.append(f"  d_min: {_fmt(D_MIN)}       # spacing band: d_min < |p_i - p_j| < d_max")
    out.append(f"  d_max: {_fmt(D_MAX)}")
    targets = formation_targets(pos)
    for i in arrivals:
        tgt = targets[i]
        out += [f"  {ax}t{i + 1}: {_fmt(v)}" for ax, v in zip(axes, tgt)]
    out.append(f"  s_arr: {_fmt(ARRIVAL_RADIUS)}      # arrival radius")
    out.append(f"  l_arr: {_fmt(ARRIVAL_GAIN)}       # arrival gain")
    out += ["", "formation:", f"  dim: {dim}", "  robots:"]
    for i in range(n_robots):
        vel = [0.5 * math.cos(0.7 * i + a) for a in range(dim)]
        out.append(f"    - {{name: r{i + 1}, mass: m{i + 1}, damping: c{i + 1}, "
                   f"position: [{', '.join(_fmt(x) for x in pos[i])}], "
                   f"velocity: [{', '.join(_fmt(round(v, 4)) for v in vel)}]}}")
    out += ["", "uncertainty:", "  df: [" + ", ".join(["0.2*sin(5*t)"] * n) + "]", "", "constraints:"]
    for i, j in edges:
        d = " + ".join(f"({ax}{i + 1} - {ax}{j + 1})**2" for ax in axes)
        out.append(f"  - name: band_{i + 1}_{j + 1}")
        out.append(f"    band: {{d: {d}, lower: d_min, upper: d_max}}")
    for i in arrivals:
        out.append(f"  - name: arrive_r{i + 1}")
        out.append(f"    arrival: {{robot: r{i + 1}, target: [{', '.join(f'{ax}t{i + 1}' for ax in axes)}], "
                   f"radius: s_arr, gain: l_arr}}")
    out += [
        "",
        "controller:",
        "  kappa: 50",
        "  lambda: 0.1",
        "  k1: 1",
        "  k2: 0.3",
        "  alpha0: 5",
        "  phi_hat: [1]",
        "",
        "simulation:",
        "  t_final: 20",
        "  dt: 0.001",
        "",
    ]
    return "\n".join(out)
