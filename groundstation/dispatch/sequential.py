"""Sequential event handling (report section VIII: "take in account that UAVs might be able
to manage multiple events sequential and optimize for this"; section I-A: "new events near
the currently occupied UAV might be able to be processed faster by waiting for the occupied
UAV to finish").

The queue is planned as a whole. A plan is an order of the queued events; a serial
schedule turns it into start times: each event in turn takes the m UAVs that can reach it
first, where UAV u can leave for its next event at its ready time r_u (now if free, the end
of its current work if busy: service start + service time, estimated for UAVs still on
their way) from its ready place (its position, or the event it is serving), so a UAV may
serve a short sequence of events; the event starts when its m-th UAV arrives (the report's
waiting time, eq. 1: the travel time of the m-th closest UAV) and keeps its UAVs for its
service time. The plan minimises the total waiting time of the queue,

    W(order) = sum_e (start_e - arrival_e),

over orders: exactly, by trying every order, when the queue is small enough for the
evaluation budget (6 events for the default 1000); otherwise the arrival order (first
come first served, with sequences) and the greedy "earliest possible start next" order are
built, the better one is improved by insertion moves (take one event out, put it
elsewhere, keep the change if W drops) to a local optimum, then by seeded perturbations
(iterated local search) while the evaluation budget lasts. Events marked `pinned` keep
the head of the order, in queue order (the ageing rule of the dispatcher, which makes
every event overtaken for too long pinned). All compiled
kernels here are pure (arrays in, arrays out). Deterministic for a seed: the search is
bounded by a count of schedule evaluations; a wall-clock `budget` only stops it early on a
machine far slower than the evaluation budget was sized for.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

BIG = 1e12          # s: the start of an event that cannot get its m UAVs


@nb.njit(cache=True)
def _schedule(order, ready, lead, hop, inv_speed, m, service, arrival, start, chosen):
    """Serial schedule of `order`: fills start (E,) and chosen (E, n) and returns W.

    lead (n, E): travel time of each UAV from its ready place to each event (s);
    hop (E, E): path length from event a to event b (m), divided by the UAV's speed.
    Ties between UAVs go to the lower index.
    """
    n, E = lead.shape
    r = ready.copy()
    loc = np.full(n, -1, np.int64)
    arr = np.empty(n)
    total = 0.0
    for k in range(len(order)):
        e = order[k]
        for u in range(n):
            if loc[u] < 0:
                arr[u] = r[u] + lead[u, e]
            else:
                arr[u] = r[u] + hop[loc[u], e] * inv_speed[u]
            chosen[e, u] = False
        need = m[e]
        s = -1.0
        for _ in range(need):               # m smallest by (arrival, index): n is small
            best, arg = np.inf, -1
            for u in range(n):
                if not chosen[e, u] and arr[u] < best:
                    best, arg = arr[u], u
            if arg < 0:
                s = BIG
                break
            chosen[e, arg] = True
            s = best
        if s >= BIG:
            start[e] = BIG
            for u in range(n):
                chosen[e, u] = False
            total += BIG
            continue
        start[e] = s
        total += s - arrival[e]
        for u in range(n):
            if chosen[e, u]:
                r[u] = s + service[e]
                loc[u] = e
    return total


@nb.njit(cache=True)
def _cost(order, ready, lead, hop, inv_speed, m, service, arrival, start, chosen):
    return _schedule(order, ready, lead, hop, inv_speed, m, service, arrival, start, chosen)


@nb.njit(cache=True, inline="always")
def _take(e, r, loc, lead, hop, inv_speed, m, arr, used):
    """Start of event e if it came next: the m-th smallest arrival (BIG if fewer than m
    UAVs can come); marks the m UAVs in `used`."""
    n = len(r)
    for u in range(n):
        arr[u] = r[u] + (lead[u, e] if loc[u] < 0 else hop[loc[u], e] * inv_speed[u])
        used[u] = False
    s = BIG
    for _ in range(m[e]):
        best, arg = np.inf, -1
        for u in range(n):
            if not used[u] and arr[u] < best:
                best, arg = arr[u], u
        if arg < 0:
            return BIG
        used[arg] = True
        s = best
    return s


@nb.njit(cache=True)
def _greedy(head, rest, ready, lead, hop, inv_speed, m, service):
    """The pinned events `head` first, then repeatedly the event of `rest` that could start
    earliest (ties: the one listed first, i.e. queue order)."""
    n = lead.shape[0]
    order = np.empty(len(head) + len(rest), np.int64)
    r = ready.copy()
    loc = np.full(n, -1, np.int64)
    arr = np.empty(n)
    used = np.zeros(n, np.bool_)
    left = np.ones(len(rest), np.bool_)
    for k in range(len(order)):
        if k < len(head):
            e = head[k]
        else:
            best_s, best_i = np.inf, -1
            for i in range(len(rest)):
                if left[i]:
                    s = _take(rest[i], r, loc, lead, hop, inv_speed, m, arr, used)
                    if s < best_s or best_i < 0:
                        best_s, best_i = s, i
            left[best_i] = False
            e = rest[best_i]
        order[k] = e
        s = _take(e, r, loc, lead, hop, inv_speed, m, arr, used)
        if s < BIG:
            for u in range(n):
                if used[u]:
                    r[u] = s + service[e]
                    loc[u] = e
    return order


@nb.njit(cache=True, inline="always")
def _move(src, i, j, dst):
    """dst = src with the element at i moved to position j."""
    x = src[i]
    dst[:] = src
    if i < j:
        dst[i:j] = src[i + 1:j + 1]
    else:
        dst[j + 1:i + 1] = src[j:i]
    dst[j] = x


@nb.njit(cache=True)
def _states(order, ready, lead, hop, inv_speed, m, service, arrival, R, LOC, WP):
    """Prefix states of `order`: R[k], LOC[k] (ready times and places before position k),
    WP[k] (W of the first k events). Returns W."""
    n = lead.shape[0]
    arr = np.empty(n)
    used = np.zeros(n, np.bool_)
    R[0, :] = ready
    LOC[0, :] = -1
    WP[0] = 0.0
    for k in range(len(order)):
        e = order[k]
        R[k + 1, :] = R[k, :]
        LOC[k + 1, :] = LOC[k, :]
        s = _take(e, R[k], LOC[k], lead, hop, inv_speed, m, arr, used)
        WP[k + 1] = WP[k] + (BIG if s >= BIG else s - arrival[e])
        if s < BIG:
            for u in range(n):
                if used[u]:
                    R[k + 1, u] = s + service[e]
                    LOC[k + 1, u] = e
    return WP[len(order)]


@nb.njit(cache=True, inline="always")
def _suffix(order, p, R, LOC, WP, bound, lead, hop, inv_speed, m, service, arrival, r, loc, arr):
    """W of `order` whose first p events equal those of the order R / LOC / WP were built
    for; stops (returning a value >= bound) as soon as the running total reaches `bound`
    (every wait is >= 0)."""
    n = lead.shape[0]
    r[:] = R[p]
    loc[:] = LOC[p]
    total = WP[p]
    for k in range(p, len(order)):
        e = order[k]
        need = m[e]
        for u in range(n):
            arr[u] = r[u] + (lead[u, e] if loc[u] < 0 else hop[loc[u], e] * inv_speed[u])
        s = BIG
        if need == 1:
            best, arg = np.inf, -1
            for u in range(n):
                if arr[u] < best:
                    best, arg = arr[u], u
            if arg >= 0:
                s = best
                r[arg] = s + service[e]
                loc[arg] = e
        else:
            last = -np.inf
            last_u = -1
            picked = 0
            for _ in range(need):              # the need smallest by (arrival, index), in order
                best, arg = np.inf, -1
                for u in range(n):
                    a = arr[u]
                    if (a > last or (a == last and u > last_u)) and a < best:
                        best, arg = a, u
                if arg < 0:
                    break
                last, last_u = best, arg
                picked += 1
            if picked == need:
                s = last
                for u in range(n):
                    a = arr[u]
                    if a < last or (a == last and u <= last_u):
                        r[u] = s + service[e]
                        loc[u] = e
        total += BIG if s >= BIG else s - arrival[e]
        if total >= bound:
            return total
    return total


@nb.njit(cache=True)
def _local_search(order, n_pinned, ready, lead, hop, inv_speed, m, service, arrival, max_evals, kick, seed):
    """First-improvement insertion moves in the free part (positions >= n_pinned) until no
    move lowers W or `max_evals` schedules were evaluated (each from the first changed
    position, cut off once it cannot win); with `kick`, two seeded random moves first (a
    perturbation of iterated local search). Returns (order, W, evaluations)."""
    n = lead.shape[0]
    L = len(order)
    R = np.empty((L + 1, n))
    LOC = np.empty((L + 1, n), np.int64)
    WP = np.empty(L + 1)
    r = np.empty(n)
    loc = np.empty(n, np.int64)
    arr = np.empty(n)
    cur = order.copy()
    cand = np.empty(L, np.int64)
    if kick and L - n_pinned >= 3:
        np.random.seed(seed)
        for _ in range(2):
            i = n_pinned + np.random.randint(L - n_pinned)
            j = n_pinned + np.random.randint(L - n_pinned)
            _move(cur, i, j, cand)
            cur[:] = cand
    cur_w = _states(cur, ready, lead, hop, inv_speed, m, service, arrival, R, LOC, WP)
    evals = 1
    free = L - n_pinned
    i, quiet = n_pinned, 0                     # cyclic scan: stop after a whole round without a gain
    while quiet < free and evals < max_evals:
        gained = False
        for j in range(n_pinned, L):
            if i == j or j == i - 1:            # moving i to i - 1 is moving i - 1 to i
                continue
            _move(cur, i, j, cand)
            w = _suffix(cand, min(i, j), R, LOC, WP, cur_w - 1e-9, lead, hop, inv_speed, m, service,
                        arrival, r, loc, arr)
            evals += 1
            if w < cur_w - 1e-9:
                cur[:] = cand
                cur_w = _states(cur, ready, lead, hop, inv_speed, m, service, arrival, R, LOC, WP)
                gained = True
                break
            if evals >= max_evals:
                break
        quiet = 0 if gained else quiet + 1
        i = n_pinned + (i + 1 - n_pinned) % free
    return cur, cur_w, evals


@nb.njit(cache=True)
def _exhaustive(order, n_pinned, ready, lead, hop, inv_speed, m, service, arrival):
    """Every order of the free part (positions >= n_pinned), Heap's algorithm, each scored
    from the pinned prefix and cut off once it cannot win. Returns (order, W, evaluations)."""
    n = lead.shape[0]
    L = len(order)
    R = np.empty((L + 1, n))
    LOC = np.empty((L + 1, n), np.int64)
    WP = np.empty(L + 1)
    r = np.empty(n)
    loc = np.empty(n, np.int64)
    arr = np.empty(n)
    best = order.copy()
    best_w = _states(best, ready, lead, hop, inv_speed, m, service, arrival, R, LOC, WP)
    a = order.copy()
    k = L - n_pinned
    c = np.zeros(k, np.int64)
    evals = 1
    i = 0
    while i < k:
        if c[i] < i:
            x, y = n_pinned + (0 if i % 2 == 0 else c[i]), n_pinned + i
            a[x], a[y] = a[y], a[x]
            w = _suffix(a, n_pinned, R, LOC, WP, best_w - 1e-9, lead, hop, inv_speed, m, service, arrival,
                        r, loc, arr)
            evals += 1
            if w < best_w - 1e-9:
                best[:] = a
                best_w = w
            c[i] += 1
            i = 0
        else:
            c[i] = 0
            i += 1
    return best, best_w, evals


@dataclass(frozen=True)
class Plan:
    """A plan of the queue: `order` (indices into the inputs), per event its planned start
    (s, BIG if it cannot get m UAVs) and UAVs, each UAV's first event (-1: none), the total
    waiting time W of the plan and of the arrival-order schedule, and the work it took."""

    order: np.ndarray
    start: np.ndarray
    uavs: list[np.ndarray]
    first: np.ndarray
    wait: float
    fcfs_wait: float
    evaluations: int
    seconds: float


def schedule(order, ready, lead, hop, speeds, m, service, arrival) -> tuple[float, np.ndarray, np.ndarray]:
    """W (s), starts (E,) and chosen UAVs (E, n) of the serial schedule of `order` (module doc)."""
    lead = np.ascontiguousarray(lead, float)
    n, E = lead.shape
    start = np.full(E, BIG)
    chosen = np.zeros((E, n), np.bool_)
    w = _schedule(np.asarray(order, np.int64), np.asarray(ready, float), lead, np.ascontiguousarray(hop, float),
                  1.0 / np.asarray(speeds, float), np.asarray(m, np.int64), np.asarray(service, float),
                  np.asarray(arrival, float), start, chosen)
    return float(w), start, chosen


def plan_queue(ready, lead, hop, speeds, m, service, arrival, pinned=None, *, max_evals: int = 1000,
               kicks: int = 200, seed: int = 0, budget: float = 0.015) -> Plan:
    """Plan the queue (module doc). Inputs in queue order: ready (n,) s (inf: UAV not usable),
    lead (n, E) s, hop (E, E) m, speeds (n,) m/s, m / service / arrival (E,), pinned (E,) bool.

    The kicks run while `max_evals` schedule evaluations and `budget` seconds last."""
    t0 = time.perf_counter()
    ready = np.ascontiguousarray(ready, float)
    lead = np.ascontiguousarray(lead, float)
    hop = np.ascontiguousarray(hop, float)
    inv = np.ascontiguousarray(1.0 / np.asarray(speeds, float))
    m = np.ascontiguousarray(m, np.int64)
    service = np.ascontiguousarray(service, float)
    arrival = np.ascontiguousarray(arrival, float)
    n, E = lead.shape
    pin = np.zeros(E, bool) if pinned is None else np.asarray(pinned, bool)
    head = np.flatnonzero(pin).astype(np.int64)
    rest = np.flatnonzero(~pin).astype(np.int64)
    fcfs = np.concatenate([head, rest])
    start = np.full(E, BIG)
    chosen = np.zeros((E, n), np.bool_)
    w_fcfs = _cost(fcfs, ready, lead, hop, inv, m, service, arrival, start, chosen) if E else 0.0
    best, best_w, evals = fcfs, w_fcfs, 1
    if 1 < len(rest) and math.factorial(len(rest)) <= max_evals:      # small queue: the exact optimum
        best, best_w, e = _exhaustive(fcfs, len(head), ready, lead, hop, inv, m, service, arrival)
        evals += int(e)
    elif len(rest) > 1:
        greedy = _greedy(head, rest, ready, lead, hop, inv, m, service)
        w_g = _cost(greedy, ready, lead, hop, inv, m, service, arrival, start, chosen)
        evals += 1
        if w_g < best_w - 1e-9:
            best, best_w = greedy, w_g
        for k in range(kicks + 1):      # rounds, so the wall-clock guard is checked between them
            if time.perf_counter() - t0 > budget or evals >= max_evals:
                break
            cand, w, e = _local_search(best, len(head), ready, lead, hop, inv, m, service, arrival,
                                       max_evals - evals, k > 0, seed * 1009 + k)
            evals += int(e)
            if w < best_w - 1e-9:
                best, best_w = cand, w
    w = _cost(best, ready, lead, hop, inv, m, service, arrival, start, chosen) if E else 0.0
    first = np.full(n, -1, np.int64)
    for e in best:
        for u in np.flatnonzero(chosen[e]):
            if first[u] < 0:
                first[u] = e
    return Plan(best.copy(), start.copy(), [np.flatnonzero(chosen[e]) for e in range(E)], first, float(w),
                float(w_fcfs), evals, time.perf_counter() - t0)


def warm() -> None:
    """Compile (or load from numba's disk cache) every kernel of the planner with a tiny
    queue, so that the first real decision is not the one paying for it."""
    n, E = 2, 8
    lead = np.arange(n * E, dtype=float).reshape(n, E) % 5 + 1.0
    hop = np.abs(np.arange(E, dtype=float)[:, None] - np.arange(E, dtype=float)[None, :])
    args = (np.zeros(n), lead, hop, np.ones(n), np.array([1, 2] * (E // 2)), np.ones(E), np.zeros(E))
    plan_queue(*args, max_evals=50, kicks=1, budget=60.0)
    plan_queue(*args, np.arange(E) < 3, max_evals=200, budget=60.0)        # 5 free events: exhaustive
