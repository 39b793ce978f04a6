"""Shared helpers for the simulator tests: stepping a world like the fleet loop does."""
from __future__ import annotations

import numpy as np

from sim.config import SimConfig
from sim.world import SimWorld

TICK = 0.01  # the fleet loop's 100 Hz


def make_world(n: int = 1, z0: float = 0.0, spacing: float = 1.0, **cfg) -> SimWorld:
    starts = np.stack([np.arange(n) * spacing, np.zeros(n), np.full(n, z0)], 1)
    cfg.setdefault("seed", 1)
    return SimWorld([f"cf{i + 1}" for i in range(n)], starts, SimConfig(**cfg))


def run(world: SimWorld, duration: float, each_tick=None) -> list:
    """Advance `duration` s in 10 ms ticks; `each_tick(world)` is called before every tick
    (to send setpoints); returns the list of world.positions after each tick."""
    out = []
    steps = int(round(duration / TICK))
    t0 = round(world.t / TICK) * TICK
    for j in range(steps):
        if each_tick is not None:
            each_tick(world)
        world.advance(t0 + (j + 1) * TICK)
        out.append(world.positions)
    return out


def hold_position(world: SimWorld, targets: np.ndarray, duration: float, yaw_deg: float = 0.0,
                  ramp: float = 2.0) -> list:
    """Stream onboard position setpoints (cflib units) to every drone for `duration` s; the
    setpoint moves in a straight line from where the drones are to `targets` over `ramp` s
    (as a take-off trajectory would: a 1 m step winds up the firmware's z integrator)."""
    start = world.positions
    t0 = world.t

    def tick(w):
        a = min((w.t - t0) / ramp, 1.0) if ramp > 0 else 1.0
        sp = start + a * (np.asarray(targets) - start)
        for i in range(w.n):
            w.send_position_setpoint(i, *sp[i], yaw_deg)
    return run(world, duration, tick)


def kinds(events) -> list[str]:
    return [e.kind for e in events]
