"""Choosing the m UAVs for an event (sections I-A, IV-B).

The m candidates with the shortest travel times (path length / speed, from ONE distance
field of the event) are taken. When the m-th time ties with others (within `tol`), every
combination of the tied UAVs is scored by how many crossings its paths make with each
other and with the paths other UAVs are flying, and the one with fewest crossings (then
smallest total time, then lowest indices) wins, as the report prefers "no overlapping
paths that can cause collisions".
"""
from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations, islice
from typing import Callable

import numpy as np

from groundstation.dispatch.geometry import crossings


def choose(etas: np.ndarray, m: int, tol: float, path_of: Callable[[int], np.ndarray],
           others: Sequence[np.ndarray] = (), end_radius: float = 0.0,
           max_combinations: int = 256) -> np.ndarray | None:
    """Indices (into `etas`) of the m chosen candidates, or None if fewer than m finite.

    `path_of(i)` gives candidate i's planned polyline (only called for tied candidates
    and the sure ones when a tie has to be broken).
    """
    etas = np.asarray(etas, float)
    finite = np.flatnonzero(np.isfinite(etas))
    if len(finite) < m:
        return None
    order = finite[np.argsort(etas[finite], kind="stable")]
    t_m = etas[order[m - 1]]
    sure = [int(i) for i in order if etas[i] < t_m - tol]
    tied = [int(i) for i in order if abs(etas[i] - t_m) <= tol]
    need = m - len(sure)
    if len(tied) == need:
        return np.array(sorted(sure + tied), np.int64)
    cache: dict[int, np.ndarray] = {}

    def path(i: int) -> np.ndarray:
        if i not in cache:
            cache[i] = np.asarray(path_of(i))
        return cache[i]

    best: list[int] | None = None
    best_key: tuple[int, float, tuple[int, ...]] | None = None
    for combo in islice(combinations(tied, need), max_combinations):
        chosen = sure + list(combo)
        n_cross = crossings([path(i) for i in chosen], others, end_radius)
        key = (n_cross, round(float(etas[chosen].sum()), 9), tuple(sorted(chosen)))
        if best_key is None or key < best_key:
            best, best_key = chosen, key
    assert best is not None  # more tied candidates than places: there is a combination to score
    return np.array(sorted(best), np.int64)
