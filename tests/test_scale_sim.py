"""Simulator quantities at formation scale: chunked all-pairs extremes, band-pair columns, the
decimated cond(A A^T), each against a direct computation."""
from __future__ import annotations

import itertools

import numpy as np

from ukgen.sim import quantities


def test_pair_extremes_equal_the_brute_force(monkeypatch):
    monkeypatch.setattr(quantities, "_CHUNK_BYTES", 4096)  # many chunks
    rng = np.random.default_rng(3)
    r, dim, N = 7, 3, 101
    Q = rng.normal(size=(N, r * dim + 5))  # trailing columns: velocities etc., ignored
    t = np.linspace(0, 1, N)
    robots = [f"r{i + 1}" for i in range(r)]
    ext = quantities.pair_extremes(t, Q, robots, dim)
    P = Q[:, :r * dim].reshape(N, r, dim)
    best = {}
    for i, j in itertools.combinations(range(r), 2):
        d = np.linalg.norm(P[:, i] - P[:, j], axis=1)
        best[(i, j)] = (d.min(), t[d.argmin()], d.max(), t[d.argmax()])
    lo = min(best, key=lambda p: best[p][0])
    hi = max(best, key=lambda p: best[p][2])
    assert ext["pairs"] == 21
    assert ext["min"] == best[lo][0] and ext["min_pair"] == f"r{lo[0] + 1}_r{lo[1] + 1}" and ext["min_t"] == best[lo][1]
    assert ext["max"] == best[hi][2] and ext["max_pair"] == f"r{hi[0] + 1}_r{hi[1] + 1}" and ext["max_t"] == best[hi][3]


def test_reported_pairs():
    small = [f"r{i}" for i in range(4)]
    assert quantities.reported_pairs(small, [(0, 1)]) == list(itertools.combinations(range(4), 2))
    big = [f"r{i}" for i in range(20)]
    assert quantities.reported_pairs(big, [(2, 3), (0, 1), (0, 1)]) == [(0, 1), (2, 3)]


class _Ctrl:
    """constraints() of a made-up 3 x 4 A(t, q); status 16 (zeroed) where q[0] == -3."""

    kind = "c"
    NC, NQ = 3, 4

    def constraints(self, t, q, qd):
        A = np.array([[1.0, q[0], 0, 0], [0, 1.0, t, q[1]], [q[2], 0, 1.0, 2.0]])
        bad = q[0] == -3.0
        return (np.zeros_like(A) if bad else A), None, None, 16 if bad else 0


def test_cond_aat_full_and_decimated():
    rng = np.random.default_rng(1)
    N = 50
    t, Q, QD = np.linspace(0, 1, N), rng.normal(size=(N, 4)), np.zeros((N, 4))
    Q[7, 0] = -3.0
    ref = np.array([np.linalg.cond(_Ctrl().constraints(ti, qi, None)[0]) ** 2 for ti, qi in zip(t, Q)])
    ref[7] = np.nan
    full, stride = quantities.cond_aat(_Ctrl(), t, Q, QD)
    assert stride == 1
    np.testing.assert_allclose(full, ref, rtol=1e-9)
    dec, stride = quantities.cond_aat(_Ctrl(), t, Q, QD, budget=12 * 10)  # 10 samples' worth of A
    assert stride == 5
    idx = sorted(set(range(0, N, 5)) | {N - 1})
    np.testing.assert_allclose(dec[idx], ref[idx], rtol=1e-9)
    assert np.all(np.isnan(np.delete(dec, idx)))
