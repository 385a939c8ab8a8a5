"""The sweep's default chunk size (ukgen/analysis/sweep/run.py default_chunk): results do not depend on
it (tests/test_sweep.py compares chunk sizes byte for byte); these are its documented bounds."""
from __future__ import annotations

import ukgen
from ukgen.analysis.sweep.run import NUMPY_CHUNK, NUMPY_CHUNK_ENTRIES, default_chunk
from ukgen.spec.loader import parse_spec
from ukgen.spec.scaffold import scaffold_formation


def test_default_chunk_bounds():
    small = ukgen.load("specs/formation_random.yaml").spec
    assert default_chunk(small, "numpy", "local", 10_000, None) == NUMPY_CHUNK
    assert default_chunk(small, "c", "local", 10_000, None) == 1000
    # a Dask campaign keeps at least 4 chunks per worker
    assert default_chunk(small, "numpy", "dask", 100, 2) == 13
    assert default_chunk(small, "c", "dask", 100_000, 4) == 1000
    big = parse_spec(scaffold_formation(64, "chain", 2, "chain64"), "chain64.yaml")
    n, k = big.n, len(big.constraints)
    chunk = default_chunk(big, "numpy", "local", 10_000, None)
    assert 100 <= chunk < NUMPY_CHUNK
    assert chunk * (n * n + k * n + k * k) <= NUMPY_CHUNK_ENTRIES or chunk == 100
