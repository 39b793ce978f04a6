"""Planning and dispatch benchmarks (make bench): numba A* vs networkx.astar_path on the
same grids, and the dispatch decision (event in, paths out) for n = 10 on 100x100.

Targets (issue 6): A* on 100x100 with obstacles < 5 ms median, on 500x500 < 150 ms;
dispatch decision for n = 10 on a 100x100 arena < 20 ms. Figures are printed (-s).
Times are process CPU time (`time.process_time`, both sides alike), which other jobs on
the shared 2-core machine do not inflate; wall-clock medians are printed next to them.
"""
import time

import networkx as nx
import numpy as np
import pytest

from groundstation.core.arena import Arena, Box
from groundstation.dispatch import Dispatcher, Event
from groundstation.planning import DistanceField, PlanningGrid, plan, shortest_cells

pytestmark = pytest.mark.benchmark


def random_arena(n_cells: int, n_boxes: int, seed: int, res: float = 0.1,
                 box: tuple[float, float] = (0.03, 0.12)) -> Arena:
    """Square arena of n_cells^2 cells with random boxes, sides `box` x the arena side."""
    rng = np.random.default_rng(seed)
    side = n_cells * res
    boxes = []
    for _ in range(n_boxes):
        w = rng.uniform(*box, 2) * side
        lo = np.round(rng.uniform(0, side - w), 1)
        boxes.append(Box(list(lo), list(np.round(lo + w, 1))))
    return Arena([side, side], res, boxes)


def queries(grid: PlanningGrid, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Far-apart connected start/goal pairs (at least 0.6 of the side apart)."""
    rng = np.random.default_rng(seed)
    free = grid.arena.centres[grid.free.ravel()]
    side = grid.arena.size[0]
    out = []
    while len(out) < count:
        s, g = free[rng.choice(len(free), 2)]
        if np.linalg.norm(s - g) < 0.6 * side:
            continue
        if np.isfinite(DistanceField(grid, g, towards=s[None]).lengths(s[None])[0]):
            out.append((s, g))
    return out


def nx_graph(grid: PlanningGrid) -> nx.Graph:
    """The same 8-connected graph (no corner cutting) in networkx, nodes = C-order cell ids."""
    free, shape = grid.free, grid.free.shape
    idx = np.arange(free.size).reshape(shape)
    g = nx.Graph()
    for v in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        src = tuple(slice(max(0, -a), shape[k] - max(0, a)) for k, a in enumerate(v))
        dst = tuple(slice(max(0, -a) + a, shape[k] - max(0, a) + a) for k, a in enumerate(v))
        ok = free[src] & free[dst]
        if all(v):
            for keep in (0, 1):
                sl = tuple(slice(max(0, -a) + (a if k == keep else 0), shape[k] - max(0, a) + (a if k == keep else 0))
                           for k, a in enumerate(v))
                ok &= free[sl]
        w = grid.res * np.sqrt(sum(map(abs, v)))
        g.add_weighted_edges_from((int(a), int(b), w) for a, b in zip(idx[src][ok], idx[dst][ok]))
    return g


def nx_astar(grid: PlanningGrid, g: nx.Graph, s, t) -> float:
    W = grid.shape[1]
    res, k = grid.res, np.sqrt(2) - 1

    def h(a, b):
        ax, ay = divmod(a, W)
        bx, by = divmod(b, W)
        dx, dy = abs(ax - bx), abs(ay - by)
        return res * (max(dx, dy) + k * min(dx, dy))
    cs = int(np.ravel_multi_index(tuple(grid.arena.cell_of(s)), grid.shape))
    ct = int(np.ravel_multi_index(tuple(grid.arena.cell_of(t)), grid.shape))
    path = nx.astar_path(g, cs, ct, heuristic=h, weight="weight")
    return float(sum(g[a][b]["weight"] for a, b in zip(path, path[1:])))


WALL: list[float] = []


def timed(f, repeat=1):
    """(result, best CPU seconds of `repeat` runs); the matching wall time goes to WALL."""
    best, wall = [], []
    for _ in range(repeat):
        w, t = time.perf_counter(), time.process_time()
        out = f()
        best.append(time.process_time() - t)
        wall.append(time.perf_counter() - w)
    WALL.append(min(wall))
    return out, min(best)


@pytest.mark.parametrize("n_cells,n_boxes,box,target_ms,nx_queries",
                         [(100, 25, (0.03, 0.12), 5.0, 20), (500, 500, (0.01, 0.05), 150.0, 3)])
def test_astar_vs_networkx(n_cells, n_boxes, box, target_ms, nx_queries):
    grid = PlanningGrid(random_arena(n_cells, n_boxes, seed=n_cells, box=box))
    qs = queries(grid, 20 if n_cells == 100 else 10, seed=1)
    plan(grid, *qs[0])   # compile/load the kernels outside the timing
    kernel, full, lengths = [], [], []
    WALL.clear()
    for s, g in qs:
        cs, cg = grid.locate(s, "s"), grid.locate(g, "g")
        (L, _), dt = timed(lambda: shortest_cells(grid, cs, cg), repeat=3)
        kernel.append(dt)
        p, dt = timed(lambda: plan(grid, s, g), repeat=3)
        full.append(dt)
        lengths.append(L)
        assert p.length <= L + 1e-9
    t0 = time.perf_counter()
    G = nx_graph(grid)
    build = time.perf_counter() - t0
    ratios, nx_t = [], []
    for (s, g), L, dt in list(zip(qs, lengths, full))[:nx_queries]:
        Lnx, tnx = timed(lambda: nx_astar(grid, G, s, g))
        assert abs(Lnx - L) < 1e-6, (Lnx, L)             # same optimal length
        nx_t.append(tnx)
        ratios.append(tnx / dt)
    med_full = 1e3 * float(np.median(full))
    plan_wall = 1e3 * float(np.median(WALL[1:2 * len(qs):2]))
    print(f"\nA* {n_cells}x{n_cells}, {grid.free.mean():.0%} free, {len(qs)} far queries: "
          f"kernel median {1e3 * np.median(kernel):.2f} ms, plan() (locate+A*+smoothing) median {med_full:.2f} ms "
          f"(max {1e3 * max(full):.2f}, wall median {plan_wall:.2f}); networkx.astar_path median "
          f"{1e3 * np.median(nx_t):.1f} ms on {len(nx_t)} of them (graph build {build:.1f} s): "
          f"plan() is x{np.median(ratios):.0f} faster")
    assert med_full < target_ms


def test_astar_3d_26_connected():
    rng = np.random.default_rng(3)
    boxes = []
    for _ in range(30):
        lo = np.round(rng.uniform([0, 0, 0], [9, 9, 1.5]), 1)
        boxes.append(Box(list(lo), list(np.round(np.minimum(lo + rng.uniform(0.3, 1.5, 3), [10, 10, 2]), 1))))
    grid = PlanningGrid(Arena([10.0, 10.0, 2.0], 0.1, boxes))
    free = grid.arena.centres[grid.free.ravel()]
    plan(grid, free[0], free[-1], snap=0.3)
    times = []
    for _ in range(10):
        s, g = free[rng.choice(len(free), 2)]
        try:
            _, dt = timed(lambda: plan(grid, s, g))
        except Exception:
            continue
        times.append(dt)
    print(f"\nA* 3-D 100x100x20 (26-connected), {grid.free.mean():.0%} free: plan() median "
          f"{1e3 * np.median(times):.2f} ms over {len(times)} queries")
    assert np.median(times) < 0.5


def dispatch_setup(seed):
    arena = random_arena(100, 20, seed=seed)
    grid = PlanningGrid(arena)
    rng = np.random.default_rng(seed)
    free = arena.centres[grid.free.ravel()]
    pos = np.column_stack([free[rng.choice(len(free), 10, replace=False)], np.ones(10)])
    table = {k: free[rng.choice(len(free), k, replace=False)] for k in range(1, 11)}
    return grid, pos, table, free, rng


@pytest.mark.parametrize("with_recoverage", [False, True])
def test_dispatch_decision_n10_100x100(with_recoverage):
    grid, pos, table, free, rng = dispatch_setup(5)
    cov = (lambda s: table[len(s)]) if with_recoverage else None
    times = []
    for i in range(31):
        d = Dispatcher(grid, np.ones(10), coverage=cov)
        d.tick(0.0, pos, np.ones(10, bool))
        q = free[rng.choice(len(free))]
        m = int(rng.integers(1, 4))
        def decide():
            d.submit(Event(f"b{i}", tuple(q), m=m, service_time=1.0, arrival_time=1.0))
            return d.tick(1.0, pos, np.ones(10, bool))
        acts, dt = timed(decide)
        n_event = sum(1 for a in acts if getattr(a, "purpose", None) == "event")
        assert n_event == m
        if i:   # the first one warms up
            times.append(dt)
    med = 1e3 * float(np.median(times))
    what = "dispatch decision + re-coverage of the other UAVs" if with_recoverage else "dispatch decision"
    print(f"\n{what}, n=10, 100x100: median {med:.2f} ms (wall {1e3 * np.median(WALL[-30:]):.2f}), "
          f"max {1e3 * max(times):.2f} ms over {len(times)} events")
    assert med < (20.0 if not with_recoverage else 40.0)
