"""Collision avoidance (report IV-D, Algorithm 1, Fig. 10), in 3-D, vectorised over drones.

For every pair closer than r, the part of a drone's desired velocity pointing towards the
other (v_norm = p^ . v > 0) is removed, keeping the tangential part. The report's weakness
(section VIII): two drones exactly head-on have no tangential part, so both stop for
good. Fix: a deterministic tangential bias. The removed approach speed v_norm is given back,
times `bias`, along side(p^) = unit(p^ x e_z) -- the right-hand side of a drone heading
towards the other ("keep right", as on a road); both drones of a head-on pair therefore
sidestep to opposite sides and pass. For a vertical p^ the side is unit(p^ x e_x). The
bias is perpendicular to p^, so it never adds approach speed to that pair.
Algorithm 1 processes a drone's neighbours once in turn, so a later projection can bring
back a component towards an earlier neighbour; `passes` > 1 repeats the sweep (Gauss-Seidel)
so the result respects every neighbour in practice. passes = 1, bias = 0 is Algorithm 1.
"""
from __future__ import annotations

import numpy as np

from .attitude import rot2

_EZ = np.array([0.0, 0.0, 1.0])
_EX = np.array([1.0, 0.0, 0.0])


def side_direction(phat: np.ndarray) -> np.ndarray:
    """Unit vector to the right of direction phat (..., 3): unit(phat x e_z), or phat x e_x if vertical."""
    s = np.cross(phat, _EZ)
    norm = np.linalg.norm(s, axis=-1, keepdims=True)
    alt = np.cross(phat, _EX)
    s = np.where(norm > 0.1, s, alt)
    return s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-12)


def avoid(p: np.ndarray, v: np.ndarray, r: float, active: np.ndarray | None = None, bias: float = 0.0,
          passes: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 on world-frame velocities: p, v (n, 3) -> new v (n, 3), modified (n,) bool.

    Only drones with `active` True take part (as obstacles and as avoiders). Neighbours of a
    drone are handled in index order, as in the algorithm's inner loop.
    """
    p = np.asarray(p, dtype=float)
    v = np.array(v, dtype=float, copy=True)
    n = len(p)
    act = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    modified = np.zeros(n, dtype=bool)
    if n < 2:
        return v, modified
    diff = p[None, :, :] - p[:, None, :]  # [n, i] = p_i - p_n
    dist = np.linalg.norm(diff, axis=-1)
    near = (dist < r) & act[:, None] & act[None, :]
    np.fill_diagonal(near, False)
    near &= np.isfinite(dist)
    kmax = int(near.sum(axis=1).max())
    if kmax == 0:
        return v, modified
    order = np.argsort(~near, axis=1, kind="stable")[:, :kmax]  # neighbours first, in index order
    valid = np.take_along_axis(near, order, axis=1)
    rows = np.arange(n)[:, None]
    d = np.maximum(dist[rows, order], 1e-9)
    phat = diff[rows, order] / d[..., None]  # (n, kmax, 3) unit vectors towards each neighbour
    side = side_direction(phat) if bias > 0 else None
    for _ in range(passes):
        for k in range(kmax):  # at most the largest neighbour count, vectorised over drones
            ph = phat[:, k]
            vn = np.sum(ph * v, axis=-1)
            hit = valid[:, k] & (vn > 1e-12)
            if not hit.any():
                continue
            nv = v - vn[:, None] * ph
            if side is not None:
                nv = nv + (bias * vn)[:, None] * side[:, k]
            v = np.where(hit[:, None], nv, v)
            modified |= hit
    return v, modified


def algorithm1(v_des_body: np.ndarray, p: np.ndarray, yaw: np.ndarray, r: float) -> np.ndarray:
    """Algorithm 1 exactly as printed, in 2-D: body-frame desired velocities in, body-frame out.

    Reference implementation (a plain loop) for tests. The frame changes use eq. (14)'s
    counter-clockwise rotation with body -> inertial = Rot(yaw) (the printed Rot(-psi) is
    the same map written with a clockwise Rot).
    """
    v_in = rot2(np.asarray(v_des_body, float), np.asarray(yaw, float))
    p = np.asarray(p, float)
    out = v_in.copy()
    N = len(p)
    for n in range(N):
        for i in range(N):
            if i == n:
                continue
            dp = p[i] - p[n]
            dist = np.linalg.norm(dp)
            if dist < r:
                ph = dp / dist
                pt = np.array([-ph[1], ph[0]])  # Rot(pi/2) p^
                v_norm = ph @ out[n]
                v_tan = pt @ out[n]
                if v_norm > 0:
                    out[n] = v_tan * pt
    return rot2(out, -np.asarray(yaw, float))
