"""The failsafes' numba kernels against the plain numpy expressions they replace, on random
inputs with NaN positions, drones on the floor or never seen, and values on the thresholds."""
from __future__ import annotations

import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.loop.statemachine import AIRBORNE, CODES, STEADY, State
from groundstation.safety.battery import battery_kernel
from groundstation.safety.crash import EMERGENCY_CODE, crash_kernel, tilt_cos_limit, tilt_of
from groundstation.safety.geofence import geofence_kernel, outside_fence, path_exit_kernel, stopping_points
from groundstation.safety.hooks import state_table
from groundstation.safety.link import LOST_CODE, link_kernel
from groundstation.safety.mocap_loss import FRESH, mocap_kernel

N = 40
SEEDS = range(25)


def _mask(codes: np.ndarray, states) -> np.ndarray:
    return np.isin(codes, [CODES[s] for s in states])


def _codes(rng: np.random.Generator, n: int = N) -> np.ndarray:
    """Mostly airborne drones, some of every other state."""
    common = [CODES[State.HOVERING], CODES[State.FLYING], CODES[State.TAKING_OFF], CODES[State.LANDING]]
    return np.where(rng.random(n) < 0.7, rng.choice(common, n), rng.integers(0, len(CODES), n)).astype(np.int8)


def _with_nan(rng: np.random.Generator, a: np.ndarray, p: float = 0.1) -> np.ndarray:
    a = a.copy()
    a[rng.random(a.shape[0]) < p] = np.nan
    return a


def test_state_table_is_the_mask_of_every_code():
    codes = np.arange(len(CODES), dtype=np.int8)
    for states in (AIRBORNE, STEADY, {State.LOST}):
        assert (state_table(states)[codes] == _mask(codes, states)).all()


# ---- crash ---------------------------------------------------------------------------------
def _quats(rng: np.random.Generator, n: int, max_tilt: float) -> np.ndarray:
    """Unit quaternions, tilts spread around 0 and around `max_tilt` (both sides, within 1e-9)."""
    tilt = np.where(rng.random(n) < 0.9, rng.uniform(0, 0.4, n), max_tilt + rng.uniform(-1e-9, 1e-9, n))
    axis, s = rng.uniform(-np.pi, np.pi, n), np.sin(tilt / 2)
    q = np.column_stack((s * np.cos(axis), s * np.sin(axis), np.zeros(n), np.cos(tilt / 2)))
    return _with_nan(rng, q, 0.05)


@pytest.mark.parametrize("seed", SEEDS)
def test_crash_kernel_is_the_numpy_test(seed):
    rng = np.random.default_rng(seed)
    max_tilt, fall, debounce, t = 1.0, 1.2, 0.04, 5.0
    codes = _codes(rng)
    quats = _quats(rng, N, max_tilt)
    if seed % 3:  # the common tick: nobody tilted near the limit
        quats[:, :2] *= 0.3
    last_pose_t = np.where(rng.random(N) < 0.1, -np.inf, 4.99)
    valid = rng.random(N) < 0.8
    vel = rng.normal(0, 1.0, (N, 3))
    vel[rng.random(N) < 0.2, 2] = -fall  # on the threshold: not falling
    vel[rng.random(N) < 0.3, 2] = -fall - 0.5
    vel = _with_nan(rng, vel)
    since = np.where(rng.random(N) < 0.5, np.nan, t - rng.choice([0.0, 0.02, 0.04 - 5e-10, 0.04, 0.1], N))
    emergency = rng.random(N) < 0.2
    # numpy: what CrashFailsafe did each tick
    airborne = _mask(codes, AIRBORNE)
    tilt = np.where(np.isfinite(last_pose_t), tilt_of(quats), 0.0)
    bad = airborne & ((tilt > max_tilt) | (valid & (vel[:, 2] < -fall)))
    ref = since.copy()
    ref[bad & np.isnan(ref)] = t
    ref[~bad] = np.nan
    ref_fire = bad & (t - ref >= debounce - 1e-9)
    got, fire = since.copy(), np.zeros(N, dtype=bool)
    fires, flips = crash_kernel(codes, state_table(AIRBORNE), quats, last_pose_t, valid, vel, got, t,
                                tilt_cos_limit(max_tilt), max_tilt, fall, debounce, fire, emergency, EMERGENCY_CODE)
    if np.count_nonzero(airborne & (tilt > max_tilt)):
        assert fires == -1  # a tilted drone: the failsafe takes the exact path
    if fires == -1:
        np.testing.assert_array_equal(got, since)  # and the kernel changed nothing
        assert seed % 3 == 0
        return
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(fire, ref_fire)
    assert fires == np.count_nonzero(ref_fire)
    assert flips == np.count_nonzero((codes == EMERGENCY_CODE) != emergency)


def test_crash_kernel_no_pose_with_a_negative_limit():
    """A drone never seen counts as level: with max_tilt < 0 (always check exactly) it is tilted."""
    assert tilt_cos_limit(-0.1) == np.inf and tilt_cos_limit(1e-4) == np.inf
    codes = np.full(2, CODES[State.HOVERING], dtype=np.int8)
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    since, fire = np.full(2, np.nan), np.zeros(2, dtype=bool)
    args = (codes, state_table(AIRBORNE), quats, np.array([-np.inf, -np.inf]), np.ones(2, bool), np.zeros((2, 3)),
            since, 1.0, tilt_cos_limit(-0.1), -0.1, 1.2, 0.0, fire, np.zeros(2, bool), EMERGENCY_CODE)
    assert crash_kernel(*args) == (2, 0)
    assert fire.all() and (since == 1.0).all()


# ---- mocap loss ----------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("learn", [True, False])
def test_mocap_kernel_is_the_numpy_update(seed, learn):
    rng = np.random.default_rng(seed)
    gap, a_min = 0.15, 0.01 / 2.0
    codes = _codes(rng)
    pose_age = rng.choice([0.0, 0.01, FRESH, FRESH + 1e-9, 0.1, gap, gap + 1e-9, 1.0, np.inf, np.nan], N)
    valid = rng.random(N) < 0.8
    vel = _with_nan(rng, rng.normal(0, 0.1, (N, 3)))
    vel[rng.random(N) < 0.1, 2] = 0.15
    blind = rng.random(N) < 0.1
    phase = np.where(rng.random(N) < 0.8, 0, rng.integers(1, 5, N))
    thrust = rng.choice([0.0, 0.3, 0.31, -0.1, np.nan], N)
    roll, pitch = rng.normal(0, 0.1, N), _with_nan(rng, rng.normal(0, 0.1, N), 0.05)
    count = rng.choice([0.0, 1.0, 5.0, 500.0], N)
    lift = np.where(count == 0, np.nan, rng.uniform(0.25, 0.35, N))
    lift[rng.random(N) < 0.1] = np.nan
    hover = rng.uniform(0.25, 0.35, N)
    # numpy: what MocapLossFailsafe._learn did
    airborne, steady = _mask(codes, AIRBORNE), _mask(codes, STEADY)
    r_count, r_lift, r_hover = count.copy(), lift.copy(), hover.copy()
    if learn:
        sel = (airborne & valid & (pose_age <= FRESH) & ~blind & (thrust > 0)) & steady & (np.abs(vel[:, 2]) < 0.15)
        li = thrust * np.cos(roll) * np.cos(pitch)
        r_count[sel] += 1
        a = np.maximum(a_min, 1.0 / np.maximum(r_count, 1))
        new = sel & ~np.isfinite(r_lift)
        r_lift[new] = li[new]
        upd = sel & ~new
        r_lift[upd] += a[upd] * (li[upd] - r_lift[upd])
        r_hover[sel] = r_lift[sel]
    r_fire = airborne & ~(pose_age <= gap) & (phase == 0) & np.isfinite(pose_age)
    fire = np.zeros(N, dtype=bool)
    fires, active = mocap_kernel(codes, state_table(AIRBORNE), state_table(STEADY), pose_age, valid, vel, blind, phase,
                                 learn, thrust, roll, pitch, a_min, count, lift, hover, gap, FRESH, fire)
    np.testing.assert_array_equal(count, r_count)
    np.testing.assert_array_equal(lift, r_lift)
    np.testing.assert_array_equal(hover, r_hover)
    np.testing.assert_array_equal(fire, r_fire)
    assert (fires, active) == (np.count_nonzero(r_fire), np.count_nonzero(phase != 0))


# ---- geofence ------------------------------------------------------------------------------
ARENAS = [Arena([4.0, 3.0], 0.1, []), Arena([4.0, 3.0], 0.1, [Box([1.0, 1.0], [2.0, 1.5]), Box([3.0, 0.0], [3.5, 3.0])]),
          Arena([4.0, 3.0, 2.0], 0.1, [Box([1.0, 1.0, 0.0], [2.0, 2.0, 1.0])])]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("arena", range(len(ARENAS)))
def test_geofence_kernel_is_the_numpy_test(seed, arena):
    rng = np.random.default_rng(seed)
    ar = ARENAS[arena]
    margin, ceiling, tol, brake, latency = 0.2, 2.0, 0.1, 2.0, 0.05
    size = np.array(list(ar.size[:2]) + [ceiling])
    codes = _codes(rng)
    valid = rng.random(N) < 0.85
    # positions all over and just around the fence, some on the floor, some NaN
    pos = rng.uniform(-0.2, 1.0, (N, 3)) * np.r_[size[:2], ceiling]
    edge = rng.random(N) < 0.3
    pos[edge, 0] = rng.choice([margin, size[0] - margin, 1.0 - margin, 2.0 + margin], np.count_nonzero(edge))
    pos[rng.random(N) < 0.1, 2] = 0.0
    pos = _with_nan(rng, pos, 0.05)
    vel = rng.normal(0, 0.6, (N, 3))
    vel[rng.random(N) < 0.3] = 0.0
    targets = np.where(rng.random((N, 1)) < 0.5, pos, rng.uniform(0, 1, (N, 3)) * np.r_[size[:2], ceiling])
    targets[rng.random(N) < 0.05] = np.nan
    xte = rng.choice([0.0, 0.05, tol, tol + 1e-9, 0.5, np.nan], N)
    phase = np.where(rng.random(N) < 0.85, 0, rng.integers(1, 3, N))
    box_lo = np.array([np.asarray(b.min, dtype=float) - margin for b in ar.obstacles]).reshape(-1, ar.dim)
    box_hi = np.array([np.asarray(b.max, dtype=float) + margin for b in ar.obstacles]).reshape(-1, ar.dim)
    for on_path in (True, False):
        # numpy: what GeofenceFailsafe.step did
        flying = _mask(codes, STEADY) & valid
        stop = stopping_points(pos, vel, brake, latency)
        out = outside_fence(np.vstack((stop, targets)), size, ceiling, margin, ar)
        if on_path:
            flying &= ~((xte <= tol) & ~out[N:])
        ref = flying & (phase == 0) & out[:N]
        breach, got_stop = np.zeros(N, dtype=bool), np.zeros((N, 3))
        breaches, active = geofence_kernel(codes, state_table(STEADY), valid, pos, vel, targets, on_path, xte, tol,
                                           phase, margin, size[0] - margin, size[1] - margin, ceiling - margin,
                                           box_lo, box_hi, latency, 2.0 * brake, breach, got_stop)
        np.testing.assert_array_equal(breach, ref)
        np.testing.assert_array_equal(got_stop[ref], stop[ref])  # the alert's stopping point
        assert (breaches, active) == (np.count_nonzero(ref), np.count_nonzero(phase != 0))
    assert np.count_nonzero(ref) or seed % 5  # the inputs do breach


def _sample_path(waypoints: np.ndarray, step: float) -> np.ndarray:
    """The numpy sampling the path check used: points every `step` m, both ends included."""
    w = np.asarray(waypoints, dtype=float).reshape(-1, 3)
    if len(w) < 2:
        return w
    seg = np.diff(w, axis=0)
    with np.errstate(invalid="ignore"):  # a NaN segment: one sample, as in the kernel
        counts = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(int))
    s = np.concatenate([np.arange(c) / c for c in counts])
    k = np.repeat(np.arange(len(seg)), counts)
    return np.vstack((w[k] + seg[k] * s[:, None], w[-1:]))


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("arena", range(len(ARENAS)))
def test_path_exit_kernel_is_the_numpy_path_check(seed, arena):
    """First sample outside the fence after one inside: what GeofenceFailsafe.check_path did
    with sample_path + outside_fence, on paths that start outside, cross obstacles, hold NaN,
    repeat points or have one point."""
    rng = np.random.default_rng(seed)
    ar = ARENAS[arena]
    margin, ceiling, step = 0.2, 2.0, 0.05
    size = np.array(list(ar.size[:2]) + [ceiling])
    box_lo = np.array([np.asarray(b.min, dtype=float) - margin for b in ar.obstacles]).reshape(-1, ar.dim)
    box_hi = np.array([np.asarray(b.max, dtype=float) + margin for b in ar.obstacles]).reshape(-1, ar.dim)
    found = 0
    for _ in range(40):
        k = int(rng.choice([1, 2, 3, 6, 20]))
        w = rng.uniform(-0.1, 1.05, (k, 3)) * np.r_[size[:2], ceiling]
        if k > 2 and rng.random() < 0.3:
            w[1] = w[0]  # a repeated point: a zero-length segment
        if rng.random() < 0.05:
            w[rng.integers(k), rng.integers(3)] = np.nan
        pts = _sample_path(w, step)
        out = outside_fence(pts, size, ceiling, margin, ar)
        inside = (~out).nonzero()[0]
        if len(inside):
            out[: inside[0]] = False
        bad = out.nonzero()[0]
        at = np.full(3, -1.0)
        got = path_exit_kernel(w, step, margin, size[0] - margin, size[1] - margin, ceiling - margin, box_lo, box_hi, at)
        assert got == bool(len(bad)), (w, bad)
        if got:
            np.testing.assert_array_equal(at, pts[bad[0]])
            found += 1
    assert found  # the inputs do leave the fence
    inside = np.array([[margin + 0.1, margin + 0.1, 1.0], [margin + 0.1, size[1] - margin - 0.1, 1.0]])
    if not ar.in_obstacle(_sample_path(inside, step)[:, : ar.dim], margin).any():
        assert not path_exit_kernel(inside, step, margin, size[0] - margin, size[1] - margin, ceiling - margin,
                                    box_lo, box_hi, np.empty(3))


# ---- battery -------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_battery_kernel_is_the_numpy_filter(seed):
    rng = np.random.default_rng(seed)
    low, a = 3.3, 0.02
    codes = _codes(rng)
    v = rng.choice([3.2, 3.3, 3.3 + 1e-12, 3.7, 0.0, -1.0, np.nan, np.inf], N)
    f = rng.choice([np.nan, np.inf, 3.3, 3.3 + 1e-12, 3.29, 4.0], N)
    phase = np.where(rng.random(N) < 0.8, 0, rng.integers(1, 6, N))
    # numpy: what LowBatteryFailsafe.step did
    r = f.copy()
    fresh = ~np.isfinite(r)
    r[fresh] = v[fresh]
    ok = np.isfinite(v) & (v > 0)
    r[ok & ~fresh] += a * (v[ok & ~fresh] - r[ok & ~fresh])
    r_fire = _mask(codes, AIRBORNE) & (r < low) & (phase == 0)
    fire = np.zeros(N, dtype=bool)
    fires, active = battery_kernel(v, f, a, codes, state_table(AIRBORNE), phase, low, fire)
    np.testing.assert_array_equal(f, r)
    np.testing.assert_array_equal(fire, r_fire)
    assert (fires, active) == (np.count_nonzero(r_fire), np.count_nonzero(phase != 0))


# ---- link ----------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", SEEDS)
def test_link_kernel_is_the_numpy_test(seed):
    rng = np.random.default_rng(seed)
    min_q, debounce, t = 0.5, 1.0, 10.0
    codes = _codes(rng)
    lost = codes == LOST_CODE
    if seed % 3 == 0:  # one drone lost or back this tick: the kernel only counts
        lost[rng.integers(N)] ^= True
    q = rng.choice([0.0, 0.49, 0.5, 0.59, 0.6, 1.0, np.nan], N)
    low_since = np.where(rng.random(N) < 0.5, np.nan, t - rng.choice([0.0, 0.5, 1.0, 2.0], N))
    degraded = rng.random(N) < 0.3
    moving = rng.random(N) < 0.1
    # numpy: what LinkFailsafe.step did once no drone was lost or back
    low = (q < min_q) & ~lost
    r_since = low_since.copy()
    r_since[low & np.isnan(r_since)] = t
    r_since[~low] = np.nan
    r_degrade = low & ~degraded & (t - r_since >= debounce)
    r_recover = (degraded | r_degrade) & (q >= min(1.0, min_q + 0.1))
    since, now = low_since.copy(), np.zeros(N, dtype=bool)
    degrade, recover = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
    out = link_kernel(codes, LOST_CODE, lost, state_table(AIRBORNE), now, moving, q, min_q, min(1.0, min_q + 0.1),
                      since, degraded, t, debounce, degrade, recover)
    flips = np.count_nonzero(_mask(codes, {State.LOST}) != lost)
    if flips:
        assert out == (flips, 0, 0, 0)
        np.testing.assert_array_equal(since, low_since)
        return
    assert out == (0, np.count_nonzero(moving), np.count_nonzero(r_degrade), np.count_nonzero(r_recover))
    np.testing.assert_array_equal(now, _mask(codes, AIRBORNE))
    np.testing.assert_array_equal(since, r_since)
    np.testing.assert_array_equal(degrade, r_degrade)
    np.testing.assert_array_equal(recover, r_recover)
