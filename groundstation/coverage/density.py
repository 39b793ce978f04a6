"""Event densities on the free grid cells (FORMAT.md "Meaning"; report eq. 1, phi_m).

Each class c gets cell masses phi_c(q_j) * cell volume normalised to sum to 1 over the
free cells (a gaussian is truncated to free space and renormalised); classes sharing an
`m` add up, weighted by w_c = rate_c / sum(rates). Pure functions, no I/O.
"""
from __future__ import annotations

import numpy as np

from groundstation.core.arena import Arena
from groundstation.coverage.scenario import EventClass


def free_points(arena: Arena) -> np.ndarray:
    """Centres of the free cells, shape (N, dim), C order of the grid."""
    return arena.centres[arena.free_mask.ravel()]


def class_mass(points: np.ndarray, ev: EventClass) -> np.ndarray:
    """Normalised cell masses (N,) of one event class on the free cells `points`."""
    if ev.density == "uniform":
        g = np.ones(len(points))
    else:
        z = (points - np.asarray(ev.mean)) / np.asarray(ev.sigma)
        logg = -0.5 * np.sum(z * z, axis=1)
        g = np.exp(logg - logg.max())          # max cell is exp(0) = 1: no underflow to all-zero
    return g / g.sum()


def level_weights(points: np.ndarray, events: list[EventClass], k: int | None = None
                  ) -> tuple[list[int], np.ndarray]:
    """Levels (distinct m, ascending) and weights W (L, N) = sum_c w_c * mass_c per level.

    With `k` free UAVs, a class needing m > k waits for the k-th (last) one: m is
    clamped to k, so the weight of such classes is merged into level k.
    """
    rates = np.array([ev.rate for ev in events], dtype=float)
    w = rates / rates.sum()
    ms = [min(ev.m, k) if k is not None else ev.m for ev in events]
    levels = sorted(set(ms))
    W = np.zeros((len(levels), len(points)))
    for ev, m, wc in zip(events, ms, w):
        W[levels.index(m)] += wc * class_mass(points, ev)
    return levels, W
