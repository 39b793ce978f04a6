"""A* and distance fields: optimal against scipy's csgraph Dijkstra, clear of obstacles."""
import itertools

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from groundstation.core.arena import Arena, Box
from groundstation.core.errors import UserError
from groundstation.planning import DistanceField, PlannerConfig, PlanningError, PlanningGrid, path_clear, plan, shortest_cells

TIGHT = PlannerConfig(drone_radius=0.0, margin=0.0, wall_clearance=0.0)


def csgraph_of(free: np.ndarray, res: float) -> sp.csr_matrix:
    """Independent construction of the grid graph: 3^d-1 neighbours, no corner cutting."""
    shape = free.shape
    d = free.ndim
    n = free.size
    idx = np.arange(n).reshape(shape)
    rows, cols, w = [], [], []
    for v in itertools.product((-1, 0, 1), repeat=d):
        if not any(v):
            continue
        # cells c such that c + v is inside the grid
        src = tuple(slice(max(0, -a), shape[k] - max(0, a)) for k, a in enumerate(v))
        ok = free[src].copy()
        nz = [k for k in range(d) if v[k]]
        for r in range(1, len(nz) + 1):
            for keep in itertools.combinations(nz, r):
                s = [v[k] if k in keep else 0 for k in range(d)]
                sl = tuple(slice(max(0, -a) + s[k], shape[k] - max(0, a) + s[k]) for k, a in enumerate(v))
                ok &= free[sl]
        dst = tuple(slice(max(0, -a) + a, shape[k] - max(0, a) + a) for k, a in enumerate(v))
        rows.append(idx[src][ok])
        cols.append(idx[dst][ok])
        w.append(np.full(ok.sum(), res * np.sqrt(len(nz))))
    return sp.csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def random_arena(rng, shape, n_boxes, res=0.1):
    size = [s * res for s in shape]
    boxes = []
    for _ in range(n_boxes):
        lo = [rng.integers(0, s - 1) * res for s in shape]
        ext = [rng.integers(1, max(2, s // 5)) * res for s in shape]
        hi = [min(l + e, sz) for l, e, sz in zip(lo, ext, size)]
        boxes.append(Box([round(v, 6) for v in lo], [round(v, 6) for v in hi]))
    return Arena(size, res, boxes)


def flat_cells(grid, flat_idx_unpadded):
    return grid.flat_of_index(np.stack(np.unravel_index(flat_idx_unpadded, grid.shape), axis=-1))


@pytest.mark.parametrize("seed", range(6))
def test_astar_and_field_optimal_vs_csgraph_2d(seed):
    rng = np.random.default_rng(seed)
    arena = random_arena(rng, (40, 30), 14)
    grid = PlanningGrid(arena, TIGHT)
    graph = csgraph_of(grid.free, grid.res)
    free_idx = np.flatnonzero(grid.free.ravel())
    src = rng.choice(free_idx, 4, replace=False)
    ref = dijkstra(graph, indices=src)
    for k, s in enumerate(src):
        field = DistanceField(grid, grid.centres_of_flat(flat_cells(grid, s)))
        mine = field.dist[flat_cells(grid, np.arange(grid.free.size))]
        mine = np.where(grid.free.ravel(), mine, np.inf)
        fin = np.isfinite(ref[k])
        assert np.array_equal(fin, np.isfinite(mine))
        np.testing.assert_allclose(mine[fin], ref[k][fin], rtol=0, atol=1e-9)
        for t in rng.choice(free_idx, 25):
            length, cells = shortest_cells(grid, int(flat_cells(grid, s)), int(flat_cells(grid, t)))
            if np.isfinite(ref[k][t]):
                assert abs(length - ref[k][t]) <= 1e-6 * max(1.0, ref[k][t])
                # the returned chain is a real path of that length in the graph
                un = np.ravel_multi_index(tuple(grid.index_of_flat(cells).T), grid.shape)
                dense = graph.toarray() if len(un) > 1 else np.zeros((1, 1))
                steps = dense[un[:-1], un[1:]]
                assert np.all(steps > 0) and abs(steps.sum() - length) < 1e-9
            else:
                assert length == np.inf and len(cells) == 0


@pytest.mark.parametrize("seed", range(3))
def test_astar_optimal_vs_csgraph_3d(seed):
    rng = np.random.default_rng(100 + seed)
    arena = random_arena(rng, (14, 12, 8), 10)
    grid = PlanningGrid(arena, TIGHT)
    graph = csgraph_of(grid.free, grid.res)
    free_idx = np.flatnonzero(grid.free.ravel())
    src = rng.choice(free_idx, 3, replace=False)
    ref = dijkstra(graph, indices=src)
    for k, s in enumerate(src):
        for t in rng.choice(free_idx, 30):
            length, _ = shortest_cells(grid, int(flat_cells(grid, s)), int(flat_cells(grid, t)))
            if np.isfinite(ref[k][t]):
                assert abs(length - ref[k][t]) <= 1e-6 * max(1.0, ref[k][t])
            else:
                assert length == np.inf


def test_free_cells_keep_inflation_clearance():
    arena = Arena([6.0, 4.0], 0.05, [Box([2.9, 0.0], [3.1, 2.8])])
    cfg = PlannerConfig(drone_radius=0.07, margin=0.05, wall_clearance=0.1)
    grid = PlanningGrid(arena, cfg)
    c = arena.centres[grid.free.ravel()]
    assert not arena.in_obstacle(c, margin=0.12 - 1e-9).any()
    assert arena.inside(c, margin=0.1).all()
    blocked = arena.centres[~grid.free.ravel()]
    assert (arena.in_obstacle(blocked, 0.12) | ~arena.inside(blocked, 0.1)).all()


@pytest.mark.parametrize("seed", range(4))
def test_plan_paths_are_clear_shorter_and_end_at_the_points(seed):
    rng = np.random.default_rng(200 + seed)
    arena = random_arena(rng, (80, 60), 12)
    grid = PlanningGrid(arena, PlannerConfig(drone_radius=0.07, margin=0.05, altitude=0.8))
    free_pts = arena.centres[grid.free.ravel()]
    done = 0
    for _ in range(20):
        s, g = free_pts[rng.choice(len(free_pts), 2, replace=False)]
        try:
            p = plan(grid, s, g)
        except PlanningError as exc:
            assert "no path" in str(exc)
            continue
        done += 1
        assert p.waypoints.shape[1] == 3
        np.testing.assert_allclose(p.waypoints[0], [*s, 0.8])
        np.testing.assert_allclose(p.waypoints[-1], [*g, 0.8])
        assert path_clear(grid, p.waypoints)
        assert p.length <= p.grid_length + 1e-9
        assert p.length >= np.linalg.norm(g - s) - 1e-9
        raw = plan(grid, s, g, smooth=False)
        assert path_clear(grid, raw.waypoints) and abs(raw.length - p.grid_length) < 1e-6
    assert done >= 10


def test_straight_line_when_nothing_is_in_the_way_and_3d_points():
    grid = PlanningGrid(Arena([10.0, 10.0], 0.1), PlannerConfig(altitude=1.2))
    p = plan(grid, [1.03, 1.0, 0.5], [8.0, 6.51, 1.5])
    assert len(p.waypoints) == 2
    np.testing.assert_allclose(p.waypoints, [[1.03, 1.0, 0.5], [8.0, 6.51, 1.5]])
    np.testing.assert_allclose(p.length, np.linalg.norm([6.97, 5.51, 1.0]))


def test_3d_path_goes_over_a_low_wall():
    arena = Arena([4.0, 4.0, 2.0], 0.1, [Box([1.8, 0.0, 0.0], [2.2, 4.0, 1.2])])
    grid = PlanningGrid(arena, PlannerConfig(margin=0.05, wall_clearance=0.07))
    p = plan(grid, [0.5, 2.0, 0.5], [3.5, 2.0, 0.5])
    assert path_clear(grid, p.waypoints)
    assert p.waypoints[:, 2].max() >= 1.2 + grid.inflation - 1e-9
    assert p.length <= p.grid_length + 1e-9


def test_speeds_fn_is_attached():
    grid = PlanningGrid(Arena([5.0, 5.0], 0.1, [Box([2.0, 0.0], [2.5, 4.0])]))
    p = plan(grid, [1.0, 1.0], [4.0, 1.0], speeds_fn=lambda w: np.linspace(1.0, 0.2, len(w)))
    assert p.speeds is not None and p.speeds.shape == (len(p.waypoints),)


@pytest.mark.parametrize("start,goal,words", [
    ([-0.5, 1.0], [4.0, 4.0], ["start", "outside the arena"]),
    ([1.0, 1.0], [4.0, 5.5], ["goal", "outside the arena"]),
    ([2.2, 1.0], [4.0, 4.0], ["start", "inside an obstacle"]),
    ([1.0, 1.0], [2.2, 3.9], ["goal", "inside an obstacle"]),
    ([1.0, 1.0], [2.55, 1.0], ["goal", "closer than"]),
    ([1.0, 1.0], [0.02, 3.0], ["goal", "wall"]),
    ([np.nan, 1.0], [4.0, 4.0], ["start", "not a finite"]),
    ([1.0, 1.0], [4.5, 4.5], ["no path"]),
])
def test_bad_start_goal_raise_clear_errors(start, goal, words):
    arena = Arena([5.0, 5.0], 0.1, [Box([2.0, 0.0], [2.5, 4.0]), Box([4.0, 4.0], [5.0, 4.2]),
                                     Box([3.8, 4.2], [4.0, 5.0])])
    grid = PlanningGrid(arena)
    with pytest.raises(PlanningError) as info:
        plan(grid, start, goal)
    assert isinstance(info.value, UserError)
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg


def test_snap_serves_points_near_obstacles_from_the_nearest_safe_cell():
    grid = PlanningGrid(Arena([5.0, 5.0], 0.1, [Box([2.0, 0.0], [2.5, 4.0])]), PlannerConfig(margin=0.05, wall_clearance=0.07))
    p = plan(grid, [1.0, 1.0], [2.55, 1.0], snap=0.3)
    end = p.waypoints[-1, :2]
    assert grid.point_clear(end[None])[0]
    assert np.linalg.norm(end - [2.55, 1.0]) <= 0.3


def test_field_early_stop_gives_final_lengths_and_paths():
    arena = Arena([10.0, 10.0], 0.1, [Box([3.0, 0.0], [3.5, 8.0]), Box([6.0, 2.0], [6.5, 10.0])])
    grid = PlanningGrid(arena)
    uavs = np.array([[1.0, 1.0], [5.0, 9.0], [8.0, 1.0], [9.0, 9.0]])
    full = DistanceField(grid, [4.5, 5.0])
    early = DistanceField(grid, [4.5, 5.0], towards=uavs)
    assert not early.settled.all()
    np.testing.assert_allclose(early.lengths(uavs), full.lengths(uavs))
    for u in uavs:
        a = plan(grid, u, [4.5, 5.0])
        b = early.path_from(u)
        assert abs(a.grid_length - b.grid_length) < 1e-6
        assert path_clear(grid, b.waypoints)
        np.testing.assert_allclose(b.waypoints[-1, :2], [4.5, 5.0])


def test_curvature_profile_slows_down_at_corners():
    from groundstation.control.config import ProfileConfig
    from groundstation.control.profile import curvature_profile

    grid = PlanningGrid(Arena([6.0, 6.0], 0.1, [Box([2.0, 0.0], [2.4, 4.5])]))
    prof = ProfileConfig()
    straight = plan(grid, [0.5, 5.0], [5.5, 5.2], speeds_fn=curvature_profile(prof))
    assert straight.speeds.shape == (1,) and straight.speeds[0] == pytest.approx(prof.v_max)
    bent = plan(grid, [1.0, 1.0], [3.5, 1.0], speeds_fn=curvature_profile(prof))
    assert bent.speeds.shape == (len(bent.waypoints) - 1,)
    assert np.all(bent.speeds >= prof.v_min - 1e-9) and bent.speeds.min() < prof.v_max
