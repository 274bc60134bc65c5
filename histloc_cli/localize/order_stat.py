"""The k-th smallest of an array, in compiled code that compiles in a fraction of numba's ``np.partition``.

``np.partition`` inside a numba kernel costs about 7 s of compilation on an empty cache (its nan-aware
generic implementation; measured 2026-12-16 on the project's 2-core VM: 7.0 s of the 9.8 s that
``hypotheses._select_candidates`` took to compile, a fifth of the localizer's whole first-run compile),
against about 0.3 s for this loop. The value returned is the same: the k-th order statistic of a set of
numbers is unique, whichever algorithm finds it.
"""

from __future__ import annotations

import numpy as np

from histloc_cli.jit import njit


@njit
def kth_smallest(values: np.ndarray, k: int) -> float:
    """``np.partition(values, k)[k]``: the k-th smallest (0-based) of ``values`` ``float64 (n,)``, which
    must hold no NaN (the caller passes finite scores) and is not modified; ``0 <= k < n``.

    Hoare's selection (quickselect, C. A. R. Hoare, "Algorithm 65: FIND", CACM 4(7), 1961): partition a
    copy around the middle element of the current range, keep the side that holds position k, until
    the range is one element or k lies between the two sides (every element there equals the pivot).
    Expected O(n) comparisons."""
    b = values.copy()
    lo = 0
    hi = b.shape[0] - 1
    while lo < hi:
        pivot = b[(lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while b[i] < pivot:
                i += 1
            while b[j] > pivot:
                j -= 1
            if i <= j:
                t = b[i]
                b[i] = b[j]
                b[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return b[k]
