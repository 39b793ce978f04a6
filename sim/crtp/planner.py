"""The high-level commander's planner: piecewise polynomial trajectories in SI units.

Follows crazyflie-firmware `planner.c` / `pptraj.c` / `pptraj_compressed.c`: take-off, landing
and go-to are 7th-order polynomials from the current setpoint (position, velocity,
acceleration, zero jerk) to rest at the goal; uploaded trajectories are `poly4d` pieces (x, y,
z, yaw coefficients in ascending powers, duration) or the compressed format (Bezier control
points in mm and 1/10 degree, durations in ms), which is converted to pieces when started.
After a trajectory's end the goal is its last point at rest; a finished landing stops the
planner (motors off).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from math import comb

import numpy as np

# planner.h trajectory_state
DISABLED, IDLE, FLYING, TAKING_OFF, LANDING = "disabled", "idle", "flying", "taking_off", "landing"
POLY4D = struct.Struct("<32ff")  # pptraj.h struct poly4d: float p[4][8]; float duration
PP_DEGREE = 7


@dataclass
class Goal:
    """One evaluation: position (m), velocity (m/s), acceleration (m/s^2), yaw (rad)."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float


def _eval_poly(c: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """c (4, 8) ascending coefficients -> value, first and second derivative at t."""
    powers = t ** np.arange(8)
    d1 = np.arange(1, 8) * (t ** np.arange(7))
    d2 = np.arange(2, 8) * np.arange(1, 7) * (t ** np.arange(6))
    return c @ powers, c[:, 1:] @ d1, c[:, 2:] @ d2


def plan_7th_no_jerk(T: float, p0, v0, a0, p1) -> np.ndarray:
    """(n, 8) coefficients per row: from p0, v0, a0 (jerk 0) to p1 at rest (v = a = j = 0) in T s
    (pptraj.c piecewise_plan_7th_order_no_jerk)."""
    p0, v0, a0, p1 = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (p0, v0, a0, p1))
    rows = []
    for k in range(4):  # derivative order at 0 and at T
        r0 = np.zeros(8)
        r0[k] = math.factorial(k)
        rows.append(r0)
    for k in range(4):
        rT = np.zeros(8)
        for j in range(k, 8):
            rT[j] = math.factorial(j) / math.factorial(j - k) * T ** (j - k)
        rows.append(rT)
    A = np.array(rows)
    b = np.stack([p0, v0, a0, np.zeros_like(p0), p1, np.zeros_like(p0), np.zeros_like(p0), np.zeros_like(p0)])
    return np.linalg.solve(A, b).T


def plan_linear(T: float, p0, p1) -> np.ndarray:
    """(n, 8) coefficients of the straight line p0 -> p1 in T s (go_to with `linear`)."""
    p0, p1 = np.atleast_1d(np.asarray(p0, dtype=float)), np.atleast_1d(np.asarray(p1, dtype=float))
    c = np.zeros((len(p0), 8))
    c[:, 0] = p0
    c[:, 1] = (p1 - p0) / T
    return c


def bezier_to_poly(points: list[float], T: float) -> np.ndarray:
    """Control points of a Bezier curve of degree len-1 over [0, T] -> 8 ascending power
    coefficients in t (pptraj.c polybezier)."""
    n = len(points) - 1
    out = np.zeros(8)
    if n == 0:
        out[0] = points[0]
        return out
    for j in range(n + 1):
        a = sum(points[k] * comb(n, j) * comb(j, k) * (-1) ** (j - k) for k in range(j + 1))
        out[j] = a / T ** j
    return out


@dataclass
class Piecewise:
    """A piecewise trajectory: pieces (coef (4, 8), duration s); started at t_begin with
    timescale (> 1 slower), reversed or not, shifted by `shift` (m) and `yaw_shift` (rad)."""

    pieces: list[tuple[np.ndarray, float]]
    t_begin: float = 0.0
    timescale: float = 1.0
    reversed: bool = False
    shift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_shift: float = 0.0

    @property
    def duration(self) -> float:
        return sum(d for _, d in self.pieces) * self.timescale

    def _raw(self, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """Unscaled eval at trajectory time tau (s of the uploaded timing); flag: past the end."""
        for c, d in self.pieces:
            if tau <= d:
                p, v, a = _eval_poly(c, max(tau, 0.0))
                return p, v, a, False
            tau -= d
        c, d = self.pieces[-1]
        p, _, _ = _eval_poly(c, d)
        return p, np.zeros(4), np.zeros(4), True

    def eval(self, t: float) -> tuple[Goal, bool]:
        """Goal at wall time t and whether the trajectory has ended (then: its end at rest)."""
        s = max(self.timescale, 1e-6)
        total = sum(d for _, d in self.pieces)
        tau = (t - self.t_begin) / s
        ended = tau >= total
        if self.reversed:
            p, v, a, _ = self._raw(max(total - tau, 0.0))
            v = -v
        else:
            p, v, a, _ = self._raw(tau)
        if ended:
            v, a = np.zeros(4), np.zeros(4)
        return Goal(p[:3] + self.shift, v[:3] / s, a[:3] / s / s, float(p[3] + self.yaw_shift)), ended


def decode_poly4d(memory: bytes, offset: int, n_pieces: int) -> list[tuple[np.ndarray, float]]:
    """`n_pieces` poly4d structs from trajectory memory at `offset` (cflib Poly4D.pack)."""
    out = []
    for k in range(n_pieces):
        start = offset + k * POLY4D.size
        if start + POLY4D.size > len(memory):
            raise ValueError("trajectory runs past the end of the trajectory memory")
        v = POLY4D.unpack_from(memory, start)
        out.append((np.array(v[:32], dtype=float).reshape(4, 8), float(v[32])))
    return out


def decode_compressed(memory: bytes, offset: int) -> list[tuple[np.ndarray, float]]:
    """A compressed trajectory (pptraj_compressed.c; cflib CompressedStart / CompressedSegment)
    as poly pieces: start x, y, z (mm), yaw (1/10 deg), then pieces of a header byte (2 bits
    per axis: 0, 1, 3 or 7 control points), duration (ms, 0 ends) and int16 control points."""
    ptr = offset

    def i16() -> int:
        nonlocal ptr
        if ptr + 2 > len(memory):
            raise ValueError("compressed trajectory runs past the end of the trajectory memory")
        (v,) = struct.unpack_from("<h", memory, ptr)
        ptr += 2
        return v

    last = [i16() / 1000.0, i16() / 1000.0, i16() / 1000.0, math.radians(i16() / 10.0)]
    pieces = []
    while ptr + 3 <= len(memory):
        header = memory[ptr]
        (dur_ms,) = struct.unpack_from("<H", memory, ptr + 1)
        ptr += 3
        if dur_ms == 0:
            break
        T = dur_ms / 1000.0
        c = np.zeros((4, 8))
        for axis in range(4):
            n = (0, 1, 3, 7)[(header >> (2 * axis)) & 3]
            pts = [last[axis]]
            for _ in range(n):
                v = i16()
                pts.append(v / 1000.0 if axis < 3 else math.radians(v / 10.0))
            c[axis] = bezier_to_poly(pts, T)
            last[axis] = pts[-1]
        pieces.append((c, T))
    if not pieces:
        raise ValueError("compressed trajectory has no pieces")
    return pieces


def _shortest(a: float, b: float) -> float:
    """b expressed as the angle nearest to a (rad)."""
    return a + (b - a + math.pi) % (2 * math.pi) - math.pi


class Planner:
    """planner.c: one trajectory at a time, state as the firmware's `trajectory_state`."""

    def __init__(self) -> None:
        self.state = DISABLED
        self.traj: Piecewise | None = None

    @property
    def stopped(self) -> bool:
        return self.state == IDLE

    @property
    def disabled(self) -> bool:
        return self.state == DISABLED

    def finished(self, t: float) -> bool:
        return self.traj is not None and t >= self.traj.t_begin + self.traj.duration

    def current_goal(self, t: float) -> Goal | None:
        """The goal at t (None when disabled or stopped); a finished landing stops the planner."""
        if self.state in (DISABLED, IDLE) or self.traj is None:
            return None
        goal, ended = self.traj.eval(t)
        if ended and self.state == LANDING:
            self.state = IDLE
            return None
        if ended and self.state == TAKING_OFF:
            self.state = FLYING
        return goal

    def _seven(self, start: Goal, pos, yaw: float, T: float, t: float, state: str) -> None:
        yaw = _shortest(start.yaw, yaw)
        c = np.zeros((4, 8))
        c[:3] = plan_7th_no_jerk(T, start.pos, start.vel, start.acc, pos)
        c[3] = plan_7th_no_jerk(T, [start.yaw], [0.0], [0.0], [yaw])[0]
        self.traj = Piecewise([(c, T)], t_begin=t)
        self.state = state

    def takeoff(self, pos, yaw: float, height: float, hover_yaw: float, T: float, t: float) -> int:
        """plan_takeoff: from rest at `pos` straight up to `height`; refused while flying."""
        if self.state not in (IDLE, DISABLED):
            return 1
        if not T > 0:
            return 1
        start = Goal(np.asarray(pos, dtype=float), np.zeros(3), np.zeros(3), yaw)
        self._seven(start, [pos[0], pos[1], height], hover_yaw, T, t, TAKING_OFF)
        return 0

    def land(self, pos, yaw: float, height: float, hover_yaw: float, T: float, t: float) -> int:
        """plan_land: from the current goal down to `height`, then the planner stops."""
        if self.state in (IDLE, DISABLED) or not T > 0:
            return 1
        start = self.current_goal(t) or Goal(np.asarray(pos, dtype=float), np.zeros(3), np.zeros(3), yaw)
        self._seven(start, [start.pos[0], start.pos[1], height], hover_yaw, T, t, LANDING)
        return 0

    def go_to(self, start: Goal | None, relative: bool, pos, yaw: float, T: float, t: float,
              linear: bool = False) -> int:
        """plan_go_to (from the current goal) / plan_go_to_from (from `start`, the state, when
        disabled or stopped); relative goals add to the start."""
        if not T > 0:
            return 1
        if start is None:
            start = self.current_goal(t)
        if start is None:
            return 1
        target = np.asarray(pos, dtype=float) + (start.pos if relative else 0.0)
        yaw_t = yaw + (start.yaw if relative else 0.0)
        if linear:
            c = np.zeros((4, 8))
            c[:3] = plan_linear(T, start.pos, target)
            c[3] = plan_linear(T, [start.yaw], [_shortest(start.yaw, yaw_t)])[0]
            self.traj = Piecewise([(c, T)], t_begin=t)
            self.state = FLYING
        else:
            self._seven(start, target, yaw_t, T, t, FLYING)
        return 0

    def start_trajectory(self, pieces: list[tuple[np.ndarray, float]], t: float, timescale: float, reversed_: bool,
                         relative: bool, relative_yaw: bool, pos, yaw: float) -> int:
        """plan_start_trajectory: relative shifts the trajectory's start (end if reversed) to `pos`."""
        if not pieces or not timescale > 0:
            return 1
        traj = Piecewise(pieces, t_begin=t, timescale=timescale, reversed=reversed_)
        if relative or relative_yaw:
            first, _ = traj.eval(t)
            if relative:
                traj.shift = np.asarray(pos, dtype=float) - first.pos
            if relative_yaw:
                traj.yaw_shift = yaw - first.yaw
        self.traj = traj
        self.state = FLYING
        return 0

    def stop(self) -> None:
        self.state = IDLE

    def disable(self) -> None:
        self.state = DISABLED
