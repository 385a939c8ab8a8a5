"""Sampling of a sweep: plant ``i`` draws from ``numpy.random.SeedSequence(seed).spawn(N)[i]``.

``SeedSequence(seed).spawn(N)[i]`` is ``SeedSequence(seed, spawn_key=(i,))`` (NumPy's definition of
``spawn``), so each plant's values depend on ``seed`` and ``i`` only: every result is the same for any
chunk size, worker count or engine. The draws per plant are those of :func:`ukgen.spec.random.draw`.
"""
from __future__ import annotations

import numpy as np

from ukgen.spec.loader import Spec
from ukgen.spec.random import draw


def generator(seed: int, i: int) -> np.random.Generator:
    """The random generator of plant ``i``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(i),)))


def sample(spec: Spec, seed: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values (B, R) in spec order, dq0 (B, n), dqd0 (B, n)) of the plants ``index``."""
    n = spec.n
    R = len(spec.random)
    values = np.empty((len(index), R))
    dq = np.empty((len(index), n))
    dqd = np.empty((len(index), n))
    for j, i in enumerate(index):
        values[j], dq[j], dqd[j] = draw(spec.random, spec.random_initial, n, generator(seed, int(i)))
    return values, dq, dqd


def initial_states(spec: Spec, alpha0: np.ndarray, dq: np.ndarray, dqd: np.ndarray) -> np.ndarray:
    """``[q0 + dq, qd0 + dqd, alpha0]`` per plant, shape (B, 2n + nalpha)."""
    sim = spec.simulation
    q0 = np.array(sim.q0, dtype=float)
    qd0 = np.array(sim.qd0 if sim.qd0 is not None else [0.0] * spec.n, dtype=float)
    B = dq.shape[0]
    return np.hstack([q0 + dq, qd0 + dqd, np.broadcast_to(alpha0, (B, len(alpha0)))])
