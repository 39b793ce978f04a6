"""Path following (report IV-C2, eq. 15, Fig. 8), vectorised over drones.

Paths of all drones are stored padded: waypoints W (n, K, 3), unit tangents T (n, K-1, 3),
segment speeds S (n, K-1), segment count nseg (n,), current segment idx (n,).
A drone on segment i = (x_i, x_{i+1}) gets the cross-track error vector normal to the
segment and the desired velocity v_i along its tangent; it moves on to segment i+1 once
it is closer than c_error to the plane normal to the path at x_{i+1}.
"""
from __future__ import annotations

import numpy as np


def cross_track(x: np.ndarray, a: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (15): error vector (n, 3) from x to the line through a along unit t, and along-track s.

    The error vector is the part of (x_i - x(t)) normal to the track, i.e. its components on
    the normal n~ and binormal b~; its norm is the cross-track error e_ct.
    """
    d = a - x
    along = -np.sum(d * t, axis=-1)  # distance of x past a along the tangent
    e = d + along[..., None] * t
    return e, along


def advance_segments(x: np.ndarray, W: np.ndarray, T: np.ndarray, idx: np.ndarray, nseg: np.ndarray,
                     c_error: float, max_steps: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Switch to later segments where x is within c_error of the end plane (Fig. 8).

    Returns the new idx and `remaining` (n,): signed distance from x to the end plane of
    the current segment (< c_error on the last segment means the path is finished).
    """
    rows = np.arange(len(x))
    idx = idx.copy()
    for _ in range(max_steps):  # several short segments can be passed in one tick
        rem = np.sum((W[rows, idx + 1] - x) * T[rows, idx], axis=-1)
        go = (rem < c_error) & (idx < nseg - 1)
        if not go.any():
            return idx, rem
        idx += go
    return idx, np.sum((W[rows, idx + 1] - x) * T[rows, idx], axis=-1)


def follow(x: np.ndarray, W: np.ndarray, T: np.ndarray, S: np.ndarray, idx: np.ndarray, nseg: np.ndarray,
           c_error: float, decel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One path-following step for drones with a path.

    Returns (idx, e (n, 3) cross-track error vector, v_ff (n, 3) desired tangent velocity,
    finished (n,) bool). On the last segment the speed is ramped down as sqrt(2 decel d)
    (d: distance to the end plane) when decel > 0, so the drone stops at the end.
    """
    rows = np.arange(len(x))
    idx, rem = advance_segments(x, W, T, idx, nseg, c_error)
    t = T[rows, idx]
    e, _ = cross_track(x, W[rows, idx], t)
    speed = S[rows, idx]
    last = idx == nseg - 1
    if decel > 0:
        ramp = np.sqrt(2.0 * decel * np.maximum(rem, 0.0))
        speed = np.where(last, np.minimum(speed, ramp), speed)
    finished = last & (rem < c_error)
    return idx, e, speed[:, None] * t, finished


def pack_paths(waypoint_list: list[np.ndarray], K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad paths to K waypoints: W (m, K, 3), T (m, K-1, 3) unit tangents, lengths (m, K-1)."""
    W = np.zeros((len(waypoint_list), K, 3))
    for j, w in enumerate(waypoint_list):
        W[j, : len(w)] = w
        W[j, len(w):] = w[-1]
    D = np.diff(W, axis=1)
    L = np.linalg.norm(D, axis=-1)
    T = np.divide(D, L[..., None], out=np.zeros_like(D), where=L[..., None] > 1e-12)
    return W, T, L


def dedupe_waypoints(w: np.ndarray) -> np.ndarray:
    """Drop consecutive duplicate waypoints (zero-length segments have no tangent)."""
    w = np.asarray(w, dtype=float)
    keep = np.ones(len(w), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9
    return w[keep]
