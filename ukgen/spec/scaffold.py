"""``ukgen scaffold formation``: write a well-posed formation spec for N robots on a chain, ring or grid.

The robots are point masses (``--model point``, the default) or differential-drive robots
(``--model unicycle``, issue 17: wheel torques with limits, the no-slip row as a plant constraint,
the rows below on each robot's reference point). Per robot the spec has a target ``(xt<i>, yt<i>[,
zt])``; per neighbour pair of the topology a spacing band ``d_min < |p_i - p_j| < d_max`` on
``d = |p_i - p_j|^2`` with a gain and as target the barrier at the initial spacing (so a band
error is corrected, not only frozen); and linear servo rows that move *anchors* to their targets:

* a **pin** (two servo rows ``x_i - xt_i``, ``y_i - yt_i``) on every second robot of a chain or
  ring (r1, r3, ...; never on two neighbours, whose band would then repeat the pins' rows), the
  robots between two pins being held by their two bands;
* a **half pin** (one servo row along the normal of its band) where one robot would otherwise hang
  on one band (the last robot of a chain with even N) or two free robots would form a four-bar
  linkage (a ring with odd N: on r(N));
* on a grid (square lattice, bands on every lattice edge) one ``x`` servo per lattice row and one
  ``y`` servo per lattice column, on the robot nearest the middle of that row / column;
* in 3-D one ``z`` servo per robot (the formation is planar).

What a scaffold guarantees (checked independently by tests/test_scaffold.py, and in closed loop by
tests/test_scaffold_closed_loop.py):

* **k = n: the rows fix every robot's motion**, and ``A`` is square and invertible at q0 with
  margin. Chain and ring: eliminating the pins and half pins (a half pin is along the normal of
  its robot's one other band) leaves each other robot with two band rows that meet at right
  angles (the ring is a zig-zag bent round, see ``_ring``; N = 3 is a triangle, 60 degrees), so
  the row-normalised ``A`` has a sigma_min that does not depend on N: 0.541 for every chain
  (N = 2..1024), rings 0.348 at N = 3 (the triangle), >= 0.35 from N = 4 (every N up to 160,
  and 256, 1024 measured), 0.540 at 1024. Grid: the
  lattice bars fix x along rows and y along columns, the servos the remaining x-shift of each row
  and y-shift of each column; sigma_min decays like N^-0.4 (up to half a lattice row between a
  robot and its row's servo): 0.354 at N = 16, 0.214 at 64, 0.121 at 256.
* **The nominal trajectory is a translation, so the margin holds along it and at the target.**
  Every servo has the same gain and starts with the same offset (``target_i = p_i(0) + OFFSET``)
  and every robot the same velocity: the one motion satisfying every row is the rigid translation
  ``p_i(t) = p_i(0) + s(t) OFFSET``, on which ``A(q(t)) = A(q0)`` (the rows depend on differences
  of positions and on constants). The target set is the single state ``p_i = target_i``.
* **Feasible bands.** Every neighbour spacing is 2 at q0, along the translation and at the target,
  inside the band (1, 4) and away from its centre ``sqrt((1 + 16) / 2) = 2.92``, where the band row
  vanishes; a band's target is its barrier at that spacing.

Layout: chain, a zig-zag whose bars meet at right angles; ring (N >= 4), a crown (radii
alternating ``R +- h``), N = 3 a triangle; grid, a square lattice (spacing 2) filled row by row.
"""
from __future__ import annotations

import math
import re

from ukgen.core.errors import UkgenError

TOPOLOGIES = ("chain", "ring", "grid")
MODELS = ("point", "unicycle")
SPACING = 2.0
D_MIN, D_MAX = 1.0, 4.0
PIN_GAIN = 0.5  # every servo's gain: the anchors' offset decays like exp(-PIN_GAIN t)
BAND_GAIN = 1.0
OFFSET = (6.0, 4.0, 2.0)
VELOCITY = (0.2, 0.1, 0.05)  # the common initial velocity of every point robot
AXES = "xyz"
#: a differential-drive robot of the scaffold (issue 17 shorthand; numbers of specs/wheeled/)
UNICYCLE = {"mass": 4.0, "inertia": 0.06, "wheel_radius": 0.05, "half_axle": 0.12, "lookahead": 0.15,
            "torque_limit": 2.0, "damping": 0.5, "yaw_damping": 0.01}
UNICYCLE_PIN_GAIN = 0.3  # slower than the point masses': the wheel torques stay within their limits after ~1 s


def _grid_shape(n_robots: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(n_robots))
    rows = math.ceil(n_robots / cols)
    return rows, cols


def _circle_radius(chords: list[float]) -> float:
    """The radius of the circle on which consecutive chords of these lengths close a convex polygon."""
    lo, hi = max(chords) / 2 * (1 + 1e-12), 1e6
    for _ in range(200):  # the angles 2 asin(c / 2R) sum to 2 pi: decreasing in R
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if sum(2 * math.asin(c / (2 * mid)) for c in chords) > 2 * math.pi else (lo, mid)
    return (lo + hi) / 2


def _ring(n: int) -> list[list[float]]:
    """A zig-zag bent into a ring: the anchors (r1, r3, ...) on a circle, 2 sqrt(2) apart, and between
    two anchors a free robot at the apex of a right isosceles triangle (legs SPACING) outside it, so
    the two bands of every free robot meet at right angles as in a chain. Odd N: the last robot is a
    vertex of the polygon too, SPACING from r1 (it carries the half pin). N = 3: a triangle."""
    if n == 3:
        r = SPACING / math.sqrt(3.0)
        return [[r * math.cos(2 * math.pi * i / 3), r * math.sin(2 * math.pi * i / 3)] for i in range(3)]
    long = SPACING * math.sqrt(2.0)
    m = n // 2 if n % 2 == 0 else (n + 1) // 2  # polygon vertices: the anchors (and, odd n, the last robot)
    chords = [long] * (m if n % 2 == 0 else m - 1) + ([] if n % 2 == 0 else [SPACING])
    if m == 2:  # n = 4: two anchors and two apexes make a square
        verts = [[-long / 2, 0.0], [long / 2, 0.0]]
    else:
        R = _circle_radius(chords)
        angles = [0.0]
        for c in chords[:-1]:
            angles.append(angles[-1] + 2 * math.asin(c / (2 * R)))
        verts = [[R * math.cos(a), R * math.sin(a)] for a in angles]
    pos: list[list[float]] = []
    for k in range(m):
        a, b = verts[k], verts[(k + 1) % m]
        pos.append(a)
        if n % 2 and k == m - 1:  # the last robot and r1: one band, no apex
            break
        if n % 2 == 0 and m == 2 and k == 1:  # the square's second apex is on the other side
            pos.append([0.0, -long / 2])
            break
        mid = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]
        out = [mid[0], mid[1]] if m > 2 else [0.0, 1.0]  # outwards from the centre
        norm = math.hypot(*out)
        pos.append([mid[0] + long / 2 * out[0] / norm, mid[1] + long / 2 * out[1] / norm])
    assert len(pos) == n, (n, len(pos))
    return pos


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


def _normal(pos: list[list[float]], i: int, j: int) -> tuple[float, float]:
    """The unit normal (in the plane) of the band between robots i and j, rounded to 6 digits."""
    dx, dy = pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]
    r = math.hypot(dx, dy)
    return round(-dy / r, 6) + 0.0, round(dx / r, 6) + 0.0


def servo_rows(n_robots: int, topology: str, pos: list[list[float]], dim: int = 2
               ) -> list[tuple[int, tuple[float, ...], str]]:
    """The servo rows ``(robot, direction, tag)``: the row is ``h = direction . (p_robot - target)``
    (0-based robot; ``tag`` x, y, z or n for a half pin along a band's normal). See the module
    docstring for which robots get which."""
    out: list[tuple[int, tuple[float, ...], str]] = []
    unit = {ax: tuple(1.0 if a == ax else 0.0 for a in AXES[:dim]) for ax in AXES[:dim]}
    if topology == "grid":
        rows, cols = _grid_shape(n_robots)
        length = [min(cols, n_robots - r * cols) for r in range(rows)]  # robots in each lattice row
        for r in range(rows):  # x of each row: its middle robot
            out.append((r * cols + length[r] // 2, unit["x"], "x"))
        for c in range(cols):  # y of each column: its middle robot
            height = sum(1 for r in range(rows) if c < length[r])
            out.append(((height // 2) * cols + c, unit["y"], "y"))
    else:
        ring = topology == "ring" and n_robots > 2
        last = n_robots - 1
        anchors = [i for i in range(0, n_robots, 2) if not (ring and i == last)]
        if ring and n_robots % 2:  # r(N-1) and r(N) between r(N-2) and r1 would be a four-bar linkage
            anchors = [i for i in anchors if i < last - 1] if n_robots > 3 else [0]
        for i in anchors:
            out += [(i, unit["x"], "x"), (i, unit["y"], "y")]
        if not ring and n_robots % 2 == 0:  # the chain's last robot hangs on one band
            out.append((last, _normal(pos, last - 1, last) + (0.0,) * (dim - 2), "n"))
        if ring and n_robots % 2:
            out.append((last, _normal(pos, 0, last) + (0.0,) * (dim - 2), "n"))
    out.sort(key=lambda r: (r[0], "xynz".index(r[2])))
    if dim == 3:
        out += [(i, unit["z"], "z") for i in range(n_robots)]
    return out


def formation_targets(pos: list[list[float]]) -> list[list[float]]:
    """The initial formation translated by ``OFFSET``."""
    return [[round(x + o, 6) for x, o in zip(p, OFFSET)] for p in pos]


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


def guarantee_lines(topology: str, n_robots: int) -> list[str]:
    """What this scaffold guarantees (written as comments at the top of the spec)."""
    if topology == "grid":
        margin = ("grid: bars fix x along lattice rows and y along columns, one x servo per row and one y "
                  "servo per column the rest; sigma_min(row-normalised A) ~ N^-0.4 (0.214 at N = 64).")
    else:
        margin = (f"{topology}: pins on r1, r3, ..., the others held by two bands at right angles (a half pin "
                  "where one band);" if topology == "chain" or n_robots > 3 else
                  f"{topology}: a pin on r1, a half pin on r3, r2 held by two bands;")
        margin += " sigma_min(row-normalised A) independent of N (>= 0.34)."
    return [
        "Guarantee: k = n, the rows fix every robot's motion; A is square and invertible at q0 with margin:",
        margin,
        "Every servo has one gain and one offset (targets = q0 + OFFSET), every robot one velocity: the",
        "nominal motion is the translation of the formation to its targets, along which A(q(t)) = A(q0);",
        "every band spacing is 2 (inside (1, 4), off its centre 2.92) at q0, on the way and at the targets.",
    ]


def _band_target(d: float) -> float:
    return math.log((D_MAX ** 2 - d) * (d - D_MIN ** 2))


def scaffold_formation(n_robots: int, topology: str = "chain", dim: int = 2, name: str | None = None,
                       model: str = "point") -> str:
    """The YAML text of a well-posed formation spec (see the module docstring for what it guarantees)."""
    if model not in MODELS:
        raise UkgenError(f"unknown robot model {model!r} ({', '.join(MODELS)})")
    if model == "unicycle" and dim != 2:
        raise UkgenError("unicycle robots move in the plane: use --dim 2")
    pos, edges = formation_layout(n_robots, topology, dim)
    if name is None:  # an empty name is refused below, not replaced by the default
        name = f"formation_{topology}_{n_robots}_{dim}d" + ("_unicycle" if model == "unicycle" else "")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):  # keeps the YAML below well-formed
        raise UkgenError(f"spec name {name!r} is not an identifier (letters, digits, underscores)")
    _check_name(name)
    axes = AXES[:dim]
    n = dim * n_robots
    servos = servo_rows(n_robots, topology, pos, dim)
    if len(edges) + len(servos) != n:  # cannot happen for these topologies; kept as a guard
        raise UkgenError(f"{len(edges)} bands + {len(servos)} servo rows != {n} coordinates")
    uni = model == "unicycle"
    cmd = (f"ukgen scaffold formation --robots {n_robots} --topology {topology} --dim {dim}"
           + (" --model unicycle" if uni else ""))
    who = ("one x servo per lattice row, one y servo per column" if topology == "grid"
           else "pins (x and y servos) on r1, r3, ...")
    what = (f"{n_robots} differential-drive robots (wheel torques, no slip; the rows act on each robot's "
            f"reference point, {_fmt(UNICYCLE['lookahead'])} m ahead of its axle)" if uni
            else f"{n_robots} point-mass robots in {dim}-D")
    desc = [
        f"Scaffold: {what} on a {topology} ({cmd}).",
        f"{len(edges)} spacing bands d_min < |p_i - p_j| < d_max on neighbour pairs; {len(servos)} servo rows "
        f"({who}{', a z servo per robot' if dim == 3 else ''}) move the formation to its targets, the initial "
        f"formation moved by ({', '.join(_fmt(o) for o in OFFSET[:dim])}); the other robots follow through "
        f"the bands.",
    ]
    if topology == "ring" and n_robots == 2:
        desc.append("A ring of 2 robots has a single neighbour pair (the same as a chain).")

    out: list[str] = [f"# Generated by `{cmd}`."]
    out += [f"# {line}" for line in guarantee_lines(topology, n_robots)]
    out += ["version: 1", f"name: {name}", "description: >"]
    out += [f"  {line}" for line in desc]
    out += ["", "parameters:"]
    if not uni:
        for i in range(n_robots):
            out.append(f"  m{i + 1}: {_fmt(20 + (i % 3))}")
        out.append(f"  damping: {_fmt(1.1)}   # every robot's viscous damping")
    out.append(f"  d_min: {_fmt(D_MIN)}       # spacing band: d_min < |p_i - p_j| < d_max")
    out.append(f"  d_max: {_fmt(D_MAX)}")
    out.append(f"  g_band: {_fmt(BAND_GAIN)}      # band gain: the barrier returns to its initial value")
    out.append(f"  g_pin: {_fmt(UNICYCLE_PIN_GAIN if uni else PIN_GAIN)}       # every servo's gain")
    targets = formation_targets(pos)
    for i in range(n_robots):  # every robot's place in the moved formation; the servos steer the anchors there
        out += [f"  {ax}t{i + 1}: {_fmt(v)}" for ax, v in zip("xy", targets[i])]
    if dim == 3:  # the formation is planar: one target height for all
        out.append(f"  zt: {_fmt(targets[0][2])}         # every robot's target height")
    out += ["", "formation:", f"  dim: {dim}", "  robots:"]
    if uni:
        heading = math.atan2(OFFSET[1], OFFSET[0])  # facing the way to the targets
        L = UNICYCLE["lookahead"]
        props = ", ".join(f"{k}: {_fmt(v)}" for k, v in UNICYCLE.items())
        for i in range(n_robots):  # the axle L behind the layout point, so the reference point is on it
            axle = [round(pos[i][0] - L * math.cos(heading), 6) + 0.0, round(pos[i][1] - L * math.sin(heading), 6) + 0.0]
            out.append(f"    - {{name: r{i + 1}, model: unicycle, {props}, "
                       f"position: [{', '.join(_fmt(x) for x in axle)}], heading: {_fmt(round(heading, 6))}}}")
    else:
        vel = ", ".join(_fmt(v) for v in VELOCITY[:dim])
        for i in range(n_robots):
            out.append(f"    - {{name: r{i + 1}, mass: m{i + 1}, damping: damping, "
                       f"position: [{', '.join(_fmt(x) for x in pos[i])}], velocity: [{vel}]}}")
    if uni:  # 10 % mass error and a small disturbance force on x, y the controller does not know
        out += ["", "uncertainty:", "  dM: {diag: [" + ", ".join(
            f"{_fmt(0.1 * UNICYCLE['mass'])}, {_fmt(0.1 * UNICYCLE['mass'])}, {_fmt(0.1 * UNICYCLE['inertia'])}"
            for _ in range(n_robots)) + "]}",
            "  df: [" + ", ".join(["0.05*sin(2*t), 0.05*cos(2*t), 0"] * n_robots) + "]"]
    else:
        out += ["", "uncertainty:", "  df: [" + ", ".join(["0.2*sin(5*t)"] * n) + "]"]
    out += ["", "constraints:"]
    for i, j in edges:
        d = " + ".join(f"({ax}{i + 1} - {ax}{j + 1})**2" for ax in axes)
        d0 = sum((a - b) ** 2 for a, b in zip(pos[i], pos[j]))
        out.append(f"  - name: band_{i + 1}_{j + 1}")
        out.append(f"    band: {{d: {d}, lower: d_min, upper: d_max, gain: g_band, "
                   f"target: {_fmt(round(_band_target(d0), 6))}}}")
    for i, direction, tag in servos:
        terms = []
        for ax, w in zip(axes, direction):
            if w == 0:
                continue
            err = f"{ax}{i + 1} - {'zt' if ax == 'z' else f'{ax}t{i + 1}'}"
            terms.append(f"({err})" if w == 1 else f"{_fmt(w)}*({err})")
        h = " + ".join(terms).replace("+ -", "- ")
        out.append(f"  - name: pin_{tag}_r{i + 1}")
        out.append(f"    servo: {{h: {h}, gain: g_pin}}")
    ctrl = (["  kappa: 20", "  lambda: 0.1", "  k1: 1", "  k2: 0.3", "  alpha0: 0.2"] if uni else
            ["  kappa: 50", "  lambda: 0.1", "  k1: 1", "  k2: 0.3", "  alpha0: 5", "  phi_hat: [1]"])
    out += ["", "controller:", *ctrl, "", "simulation:", "  t_final: 20", f"  dt: {'0.002' if uni else '0.001'}", ""]
    return "\n".join(out)
