"""kth_smallest (numba) against np.partition and a plain-Python twin, on many random inputs."""

from __future__ import annotations

import numpy as np

from histloc_cli.localize.order_stat import kth_smallest


def naive_kth_smallest(values: list[float], k: int) -> float:
    """The plain-Python twin: sort, index."""
    return sorted(values)[k]


def test_kth_smallest_equals_partition_and_the_naive_twin() -> None:
    rng = np.random.default_rng(12)
    for trial in range(400):
        n = int(rng.integers(1, 300))
        kind = trial % 4
        if kind == 0:
            v = rng.standard_normal(n)
        elif kind == 1:  # many ties, as quantized scores have
            v = rng.integers(0, 5, size=n).astype(np.float64)
        elif kind == 2:  # sorted / reverse sorted: the middle pivot's worst cases for a naive choice
            v = np.sort(rng.standard_normal(n))[:: 1 if trial % 8 < 4 else -1].copy()
        else:  # log-likelihoods: large negative numbers, -inf excluded (the caller passes finite ones)
            v = -np.abs(rng.standard_normal(n)) * 1e3
        before = v.copy()
        for k in {0, n - 1, int(rng.integers(0, n))}:
            got = kth_smallest(v, k)
            assert got == np.partition(v, k)[k] == naive_kth_smallest(v.tolist(), k)
        assert np.array_equal(v, before)  # the input is not modified
