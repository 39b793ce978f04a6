"""m-th closest tessellations Z_i^m (report section III-A, Fig. 2; Appendix B for d).

`ranks_from_times(T, M)`: for each cell, the UAVs ordered by travel time, first M.
`recursive_tessellation(T, M)`: the report's own construction (Voronoi, then leave out
the parent generators and intersect: T_k^{m,i} = Z_i^{m-1} cap X_k^i), kept to check
that both give the same regions. Ties go to the lower UAV index in both.
"""
from __future__ import annotations

import numpy as np


def ranks_from_times(T: np.ndarray, M: int) -> np.ndarray:
    """(N, M) int: column m-1 holds the index of each cell's m-th closest UAV (Z^m)."""
    T = np.asarray(T)
    M = min(M, T.shape[1])
    if M == 1:
        return np.argmin(T, axis=1)[:, None]
    return np.argsort(T, axis=1, kind="stable")[:, :M]


def recursive_tessellation(T: np.ndarray, M: int) -> np.ndarray:
    """Same output as `ranks_from_times`, built as in section III-A / Algorithm 3 (lines 7-24).

    Level 1 is the Voronoi tessellation of all generators; the cells of each parent region
    T^{m-1} (which fixes its chain of parent generators K) are split by the Voronoi
    tessellation of the generators {1..n} minus K.
    """
    T = np.asarray(T, dtype=float)
    N, n = T.shape
    M = min(M, n)
    out = np.empty((N, M), dtype=np.int64)
    out[:, 0] = np.argmin(T, axis=1)
    for m in range(1, M):
        # parent regions: groups of cells with the same chain of generators (ordered)
        chains, region = np.unique(out[:, :m], axis=0, return_inverse=True)
        region = region.ravel()
        for r, chain in enumerate(chains):
            cells = np.flatnonzero(region == r)
            K = np.setdiff1d(np.arange(n), chain)           # generators left
            X = K[np.argmin(T[np.ix_(cells, K)], axis=1)]    # Voronoi of K: X_k^chain
            out[cells, m] = X                                # T_k^{m,chain} = Z^{m-1} cap X_k
    return out
