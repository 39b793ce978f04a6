"""avoid_kernel finds the pairs within reach once per call (they do not depend on the commands
the passes change) and skips pairs an axis apart by more than the reach: it must equal the
straightforward sweep, every pass judging every pair afresh, written here as a plain loop."""
import math

import numpy as np
import pytest

from groundstation.control.avoidance import avoid_kernel


def _sweep(p, vel, predict, v, act, obst, grow, r, bias, passes, repulsion, r_safe, modified):
    """Algorithm 1 with the tangential bias, repulsion, grow and closest approach (avoidance.py)."""
    n = len(p)
    for _ in range(passes):
        for a in range(n):
            if not act[a]:
                continue
            for b in range(n):
                if b == a or not obst[b]:
                    continue
                g = grow[a] + grow[b]
                rab = r + g
                dx, dy, dz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
                ux, uy, uz = vel[b, 0] - vel[a, 0], vel[b, 1] - vel[a, 1], vel[b, 2] - vel[a, 2]
                u2 = ux * ux + uy * uy + uz * uz
                tc = min(max(-(dx * ux + dy * uy + dz * uz) / u2, 0.0), predict) if u2 > 1e-12 else predict
                wx = wy = wz = 0.0
                if not act[b]:
                    wx, wy, wz = vel[b, 0], vel[b, 1], vel[b, 2]
                dx, dy, dz = dx + tc * ux, dy + tc * uy, dz + tc * uz
                d2 = dx * dx + dy * dy + dz * dz
                if not (d2 < rab * rab) or d2 < 1e-18:
                    continue
                d = math.sqrt(d2)
                px, py, pz = dx / d, dy / d, dz / d
                safe = r_safe + g if r_safe > 0.0 else 0.0
                vn = px * (v[a, 0] - wx) + py * (v[a, 1] - wy) + pz * (v[a, 2] - wz) + repulsion * max(safe - d, 0.0)
                if vn <= 1e-12:
                    continue
                v[a] -= vn * np.array([px, py, pz])
                if bias > 0.0:
                    sx, sy, sz = py, -px, 0.0
                    ns = math.sqrt(sx * sx + sy * sy)
                    if ns <= 0.1:
                        sx, sy, sz = 0.0, pz, -py
                        ns = math.sqrt(sy * sy + sz * sz)
                    s = np.array([sx, sy, sz]) / max(ns, 1e-12)
                    left = s[0] * v[a, 0] + s[1] * v[a, 1] + s[2] * v[a, 2]
                    if left < 0.0:
                        v[a] -= left * s
                    v[a] += bias * vn * s
                modified[a] = True


def _case(seed):
    """A random fleet with many pairs within reach: (p, vel, v, act, obst, grow, settings)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 25))
    p = rng.uniform(0.0, 1.5, (n, 3))
    if seed % 5 == 0:
        p[1] = p[0]  # coincident: no direction, skipped
    if seed % 4 == 1:
        p[:, 2] = 1.0  # one layer
    vel = rng.normal(0.0, 0.5, (n, 3))
    if seed % 3 == 0:
        vel[0] = 0.0  # a pair at rest relative to each other: judged at the horizon
        vel[-1] = vel[0]
    v = rng.normal(0.0, 0.5, (n, 3))
    act = rng.random(n) < 0.7
    obst = act | (rng.random(n) < 0.5)
    grow = np.where(rng.random(n) < 0.3, rng.uniform(0.0, 0.5, n), 0.0)
    if seed % 7 == 2:
        vel[int(np.argmax(act))] = np.nan  # an estimate without velocity never gets near anyone
    settings = (float(rng.choice([0.0, 0.3, 2.0])), float(rng.uniform(0.2, 0.8)), float(rng.choice([0.0, 1.0])),
                int(rng.integers(1, 5)), float(rng.choice([0.0, 2.0])), 0.15)  # predict, r, bias, passes, repulsion, r_safe
    return p, vel, v, act, obst, grow, settings


def _kernel(seed):
    p, vel, v, act, obst, grow, (predict, r, bias, passes, repulsion, r_safe) = _case(seed)
    out, mod = v.copy(), np.zeros(len(p), dtype=bool)
    avoid_kernel(p, vel, predict, out, act, obst, grow, r, bias, passes, repulsion, r_safe, mod)
    return out, mod


@pytest.mark.parametrize("seed", range(40))
def test_avoid_kernel_equals_the_plain_sweep(seed):
    p, vel, v, act, obst, grow, (predict, r, bias, passes, repulsion, r_safe) = _case(seed)
    out, mod = _kernel(seed)
    want, want_mod = v.copy(), np.zeros(len(p), dtype=bool)
    _sweep(p, vel, predict, want, act, obst, grow, r, bias, passes, repulsion, r_safe, want_mod)
    assert np.array_equal(mod, want_mod)
    assert out == pytest.approx(want, abs=1e-12, rel=0)


def test_the_fleets_meet():
    """Most of the random fleets above have drones whose commands the rule changes."""
    assert sum(bool(_kernel(seed)[1].any()) for seed in range(40)) > 30
