"""``ukgen scaffold formation``: write a well-posed formation spec for N robots on a chain, ring or grid.

The spec has, per robot, a mass ``m<i>``, an initial position and velocity and a target
``(xt<i>, yt<i>[, zt])`` (one viscous damping ``damping`` and, in 3-D, one target height ``zt``
for all: a 1024-robot 3-D scaffold has 3078 parameters, within the loader's 4096); per neighbour pair of the topology a spacing
band ``d_min < |p_i - p_j| < d_max`` on ``d = |p_i - p_j|^2``; an arrival constraint
``|p_i - target_i| -> s_arr`` for the robots listed in ``arrival_robots`` (below).

What a scaffold guarantees (checked independently by tests/test_scaffold.py for several N):

* **Layout.** Every neighbour spacing is in [1.43, 2.48] at ``q0`` (N = 2..1024), well
  inside the band (1, 4) and away from its centre ``sqrt((1 + 16) / 2) = 2.92`` where the band row
  vanishes. Chain: a zig-zag whose bars meet at right angles. Ring (N >= 4): a crown (radii
  alternating ``R +- h``); N = 3 is a triangle. Grid: a square
  lattice (spacing 2) filled row by row.
* **Targets.** ``target_i = p_i(0) + OFFSET``: the initial formation translated, so at every state
  the formation reaches by translation, with each arrival robot on its arrival circle, every band
  distance equals its initial value (the bands are feasible on the target set), and the arrival
  rows are parallel to ``OFFSET``. All robots start at rest relative to each other (one common
  velocity), so the bands start with ``d' = 0``.
* **Chain and ring: well-posed for every N, at q0 and on the whole target set.** Arrivals at every
  second robot (r2, r4, ...): every band has an end without an arrival constraint at which the two
  bands meet at an angle phi with ``|cos phi| <= c``. Then for the row-normalised ``A`` (each row
  divided by its norm at that state), ``sigma_min >= sqrt((1 - c) / 6)`` whatever the arrival
  rows' directions (proof: ``|A^T y|`` at a robot without arrival bounds the two band
  coefficients there by ``(1 - c)``; an arrival coefficient is then bounded by the bands at its
  robot). ``c`` at q0 is written into the spec (0 for chains; rings: 0.86 at N = 4, 0.78 at 5,
  <= 0.71 from N = 6: bound >= 0.15, >= 0.22 from N = 6);
  an arrival robot off its formation place by ``s_arr = 0.25`` turns a band by at most asin(0.25/1.43) = 10 degrees,
  so the bound holds on the target set with ``c`` evaluated there.
* **Grid: full row rank at q0 and along the translation, sigma_min decaying like N^-0.7.** Bars
  on the exact lattice act on x along rows and on y along columns only; their null space is the
  rows' x-shifts and the columns' y-shifts. Arrival robots are row 0 and column 0 (an "L"), a
  spanning tree of the row/column graph, so with arrival rows along OFFSET (both components
  nonzero) the only null vector of ``A^T`` is zero (k = n - 1 for a full lattice: the free
  direction is the translation perpendicular to OFFSET). sigma_min of the row-normalised A is
  0.106 at N = 16, 0.041 at 64, 0.015 at 256, 0.0055 at 1024 (a pull on one robot moves a whole
  lattice row or column, so the arrival rows lie mostly in the bars' row space).

ukgen needs ``k <= n`` (constraints <= coordinates); every scaffold has ``k < n``.
"""
from __future__ import annotations

import math
import re

from ukgen.core.errors import UkgenError

TOPOLOGIES = ("chain", "ring", "grid")
SPACING = 2.0
SPACING_MIN = 1.43
D_MIN, D_MAX = 1.0, 4.0
ARRIVAL_RADIUS = 0.25
ARRIVAL_GAIN = 0.5
OFFSET = (6.0, 4.0, 2.0)
VELOCITY = (0.2, 0.1, 0.05)  # the common initial velocity of every robot
CROWN = 0.7  # ring: radii R +- CROWN
AXES = "xyz"


def _grid_shape(n_robots: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n_robots))
    rows = math.ceil(n_robots / cols)
    return rows, cols


def _ring(n: int) -> list[list[float]]:
    if n == 3:
        r = SPACING / math.sqrt(3.0)
        return [[r * math.cos(2 * math.pi * i / 3), r * math.sin(2 * math.pi * i / 3)] for i in range(3)]
    th = 2.0 * math.pi / n
    # alternating radii R +- h with the chord between them = SPACING:
    # (R+h)^2 + (R-h)^2 - 2 (R^2 - h^2) cos th = SPACING^2
    big = math.sqrt((SPACING ** 2 - 2 * CROWN ** 2 * (1 + math.cos(th))) / (2 * (1 - math.cos(th))))
    # odd n: robots n-1 and 0 are both outer (their band is a chord of the outer circle)
    return [[(big + CROWN * (1 if i % 2 == 0 else -1)) * math.cos(th * i),
             (big + CROWN * (1 if i % 2 == 0 else -1)) * math.sin(th * i)] for i in range(n)]


def formation_layout(n_robots: int, topology: str, dim: int = 2
                     ) -> tuple[list[list[float]], list[tuple[int, int]]]:
    """Initial positions (``dim`` numbers per robot) and neighbour edges ``(i, j)``, ``i < j``, 0-based."""
    if topology not in TOPOLOGIES:
        raise UkgenError(f"unknown topology {topology!r} ({', '.join(TOPOLOGIES)})")
    if dim not in (2, 3):
        raise UkgenError(f"dim must be 2 or 3, got {dim}")
    if n_robots < 2:
        raise UkgenError(f"a formation needs at least 2 robots, got {n_robots}")
    pos: list[list[float]]
    edges: list[tuple[int, int]] = []
    step = SPACING / math.sqrt(2.0)
    if topology == "chain" or (topology == "ring" and n_robots == 2):
        pos = [[step * i, step * (i % 2)] for i in range(n_robots)]  # bars at +-45 degrees: right angles
        edges = [(i, i + 1) for i in range(n_robots - 1)]
    elif topology == "ring":
        pos = _ring(n_robots)
        edges = [(i, i + 1) for i in range(n_robots - 1)] + [(0, n_robots - 1)]
    else:
        rows, cols = _grid_shape(n_robots)
        index = {}
        pos = []
        for i in range(n_robots):
            r, c = divmod(i, cols)
            index[(r, c)] = i
            pos.append([SPACING * c, SPACING * r])
        for (r, c), i in sorted(index.items(), key=lambda kv: kv[1]):
            for nb in ((r, c + 1), (r + 1, c)):
                if nb in index:
                    edges.append((i, index[nb]))
    if dim == 3:
        pos = [p + [0.0] for p in pos]
    return [[round(x, 6) + 0.0 for x in p] for p in pos], edges


def arrival_robots(n_robots: int, topology: str) -> list[int]:
    """The 0-based robots with an arrival constraint (see the module docstring)."""
    if topology == "grid":
        _, cols = _grid_shape(n_robots)
        return [i for i in range(n_robots) if i < cols or i % cols == 0]
    return list(range(1, n_robots, 2))


def formation_targets(pos: list[list[float]]) -> list[list[float]]:
    """The initial formation translated by ``OFFSET``."""
    return [[round(x + o, 6) for x, o in zip(p, OFFSET)] for p in pos]


def band_angle_cos(pos: list[list[float]], edges: list[tuple[int, int]], arrivals: list[int]) -> float:
    """max |cos| of the angle between the two bands at a robot without arrival (0 for one band)."""
    nbrs: dict[int, list[int]] = {}
    for i, j in edges:
        nbrs.setdefault(i, []).append(j)
        nbrs.setdefault(j, []).append(i)
    worst = 0.0
    free = set(range(len(pos))) - set(arrivals)
    for j in sorted(free):
        nb = nbrs.get(j, [])
        if len(nb) < 2:
            continue
        assert len(nb) == 2, "chain and ring robots have at most two bands"
        u = [[a - b for a, b in zip(pos[k], pos[j])] for k in nb]
        dot = sum(a * b for a, b in zip(*u))
        worst = max(worst, abs(dot) / math.sqrt(sum(a * a for a in u[0]) * sum(b * b for b in u[1])))
    return worst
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


def guarantee_lines(n_robots: int, topology: str, pos: list[list[float]], edges: list[tuple[int, int]],
                    arrivals: list[int]) -> list[str]:
    """What this scaffold guarantees (written as comments at the top of the spec)."""
    if topology == "grid":
        return [
            "Guarantee (grid): A has full row rank at q0 and along the translation to the targets (the",
            "lattice bars act on x along rows and y along columns; the arrival robots, row 0 and column 0,",
            "tie every row and column); sigma_min of the row-normalised A decays like N^-0.7",
            "(0.041 at N = 64, 0.0055 at N = 1024). Bands: every spacing is 2 at q0 and on the targets.",
        ]
    c = band_angle_cos(pos, edges, arrivals)
    return [
        f"Guarantee ({topology}): every band has an end without arrival, where the two bands meet with",
        f"|cos| <= {c:.3f} at q0; then sigma_min(row-normalised A) >= sqrt((1 - c)/6) = "
        f"{math.sqrt((1 - c) / 6):.3f} at q0,",
        "for every N and every direction of the arrival rows; on the target set (arrival robots on their",
        "circles, bands at their initial spacing) c is that of a band turned by at most asin(s_arr/1.43).",
    ]


def scaffold_formation(n_robots: int, topology: str = "chain", dim: int = 2, name: str | None = None) -> str:
    """The YAML text of a well-posed formation spec (see the module docstring for what it guarantees)."""
    pos, edges = formation_layout(n_robots, topology, dim)
    name = name or f"formation_{topology}_{n_robots}_{dim}d"
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):  # keeps the YAML below well-formed
        raise UkgenError(f"spec name {name!r} is not an identifier (letters, digits, underscores)")
    _check_name(name)
    axes = AXES[:dim]
    n = dim * n_robots
    arrivals = arrival_robots(n_robots, topology)
    if len(edges) + len(arrivals) >= n:  # cannot happen for these topologies; kept as a guard
        raise UkgenError(f"{len(edges)} bands + {len(arrivals)} arrivals do not leave k < {n} coordinates")
    cmd = f"ukgen scaffold formation --robots {n_robots} --topology {topology} --dim {dim}"
    who = ("row 0 and column 0 of the lattice" if topology == "grid" else "every second robot, r2, r4, ...")
    desc = [
        f"Scaffold: {n_robots} point-mass robots in {dim}-D on a {topology} ({cmd}).",
        f"{len(edges)} spacing bands d_min < |p_i - p_j| < d_max on neighbour pairs; {len(arrivals)} arrival "
        f"constraints on {who}; targets = the initial formation moved by "
        f"({', '.join(_fmt(o) for o in OFFSET[:dim])}); the other robots follow through the bands.",
    ]
    if topology == "ring" and n_robots == 2:
        desc.append("A ring of 2 robots has a single neighbour pair (the same as a chain).")

    out: list[str] = [f"# Generated by `{cmd}`."]
    out += [f"# {line}" for line in guarantee_lines(n_robots, topology, pos, edges, arrivals)]
    out += ["version: 1", f"name: {name}", "description: >"]
    out += [f"  {line}" for line in desc]
    out += ["", "parameters:"]
    for i in range(n_robots):
        out.append(f"  m{i + 1}: {_fmt(20 + (i % 3))}")
    out.append(f"  damping: {_fmt(1.1)}   # every robot's viscous damping")
    out.append(f"  d_min: {_fmt(D_MIN)}       # spacing band: d_min < |p_i - p_j| < d_max")
    out.append(f"  d_max: {_fmt(D_MAX)}")
    targets = formation_targets(pos)
    for i in range(n_robots):  # every robot's place in the moved formation; arrival robots steer to theirs
        out += [f"  {ax}t{i + 1}: {_fmt(v)}" for ax, v in zip("xy", targets[i])]
    if dim == 3:  # the formation is planar: one target height for all
        out.append(f"  zt: {_fmt(targets[0][2])}         # every robot's target height")
    out.append(f"  s_arr: {_fmt(ARRIVAL_RADIUS)}      # arrival radius")
    out.append(f"  l_arr: {_fmt(ARRIVAL_GAIN)}       # arrival gain")
    out += ["", "formation:", f"  dim: {dim}", "  robots:"]
    vel = ", ".join(_fmt(v) for v in VELOCITY[:dim])
    for i in range(n_robots):
        out.append(f"    - {{name: r{i + 1}, mass: m{i + 1}, damping: damping, "
                   f"position: [{', '.join(_fmt(x) for x in pos[i])}], velocity: [{vel}]}}")
    out += ["", "uncertainty:", "  df: [" + ", ".join(["0.2*sin(5*t)"] * n) + "]", "", "constraints:"]
    for i, j in edges:
        d = " + ".join(f"({ax}{i + 1} - {ax}{j + 1})**2" for ax in axes)
        out.append(f"  - name: band_{i + 1}_{j + 1}")
        out.append(f"    band: {{d: {d}, lower: d_min, upper: d_max}}")
    for i in arrivals:
        out.append(f"  - name: arrive_r{i + 1}")
        out.append(f"    arrival: {{robot: r{i + 1}, target: [{', '.join(f'{ax}t{i + 1}' if ax != 'z' else 'zt' for ax in axes)}], "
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
