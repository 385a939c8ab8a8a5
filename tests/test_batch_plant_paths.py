"""The batched true plant's one-product path for a constant mass matrix with one entry per row of its
inverse (ukgen/sim/batch_plant.py): the same multiplications as the row-by-row path, so the same bits,
and both equal to the single-plant :class:`ukgen.sim.plant.Plant`."""
from __future__ import annotations

import numpy as np
import pytest

import ukgen
from ukgen.sim.batch_plant import BatchPlant
from ukgen.sim.plant import Plant

SWAP = """version: 1
name: swap
parameters: {m: 2.0}
system:
  coordinates: [q1, q2]
  M: {diag: [m, m]}
  C: {diag: [0.1, 0.2]}
uncertainty:
  random:
    r: {uniform: [0.5, 1.5], nominal: 1}
  dM: [[-m, r*m], [3*m, -m]]
  df: [sin(3*t), r*q1_dot]
constraints:
  - {name: s1, servo: {h: q1, gain: 2}}
controller: {kappa: 5, lambda: 0.05, k1: 1, k2: 0.5, alpha0: 1}
simulation:
  initial: {q: [0.1, 0.2], qd: [0, 0]}
"""


@pytest.mark.parametrize("which", ["formation_random", "swap"])
def test_one_product_path_is_the_row_path(which, tmp_path):
    if which == "swap":  # true mass [[0, r m], [3 m, 0]]: its inverse has one entry per row, swapped
        path = tmp_path / "swap.yaml"
        path.write_text(SWAP, encoding="utf-8")
    else:
        path = f"specs/{which}.yaml"
    s = ukgen.load(path)
    d = s.derive()
    bp = BatchPlant(d)
    rng = np.random.default_rng(1)
    B = 64
    lo = [0.5] if which == "swap" else [-0.1, -0.1, 0.1, 3, 0.0]
    hi = [1.5] if which == "swap" else [0.2, 0.2, 0.3, 8, 0.3]
    values = rng.uniform(lo, hi, (B, len(lo))).T
    bp.prepare(values)
    assert bp._diag is not None
    if which == "swap":
        assert bp._diag[0] == [1, 0]
    else:
        assert bp._diag[0] is None  # a diagonal M: no permutation
    Q, QD, TAU = rng.normal(0, 1, (3, bp.n, B))
    fast = bp.accel(0.3, Q, QD, TAU)
    bp._diag = None  # the row-by-row path
    rows = bp.accel(0.3, Q, QD, TAU)
    assert np.array_equal(fast, rows)
    names = list(d.random)
    for b in range(0, B, 16):
        ref = Plant(d, dict(zip(names, values[:, b]))).accel(0.3, Q[:, b], QD[:, b], TAU[:, b])
        assert np.allclose(fast[:, b], ref, rtol=1e-13, atol=1e-15)
