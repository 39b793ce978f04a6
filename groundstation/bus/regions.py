"""Console-side messages the station publishes for the map: the arena and the regions Z^1, Z^2.

    <prefix>/group/arena     ArenaMap     once per second (size, grid resolution, box obstacles)
    <prefix>/group/regions   Regions   on every re-coverage: owner of each grid cell

`Regions` carries, for every cell of the arena grid (C order, x index slowest, as
`groundstation.core.arena.Arena.centres`), the index into `uavs` of the UAV owning the cell in
Z_i^1 (the cells for which UAV i is the closest free UAV, report eq. 3) and in Z_i^2 (the
cells for which it is the second closest, the region it serves in events needing m = 2),
-1 for cells outside every region (obstacles). Lists are plain or run-length encoded
(`encoding="rle"`: flat pairs value, count, value, count, ...): regions are large blocks,
so RLE shrinks an 80 x 80 grid from 6400 numbers to a few hundred.
Both are ordinary bus messages: `groundstation.bus.messages.encode/decode` handle them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from groundstation.bus import messages
from groundstation.core.arena import Arena as ArenaGeometry


@dataclass(frozen=True)
class ArenaMap:
    """`<prefix>/group/arena`: arena size (m), grid resolution (m) and obstacles."""

    WIRE_NAME: ClassVar[str] = "Arena"

    t: float
    size: list[float]
    resolution: float
    obstacles: list[list[list[float]]] = field(default_factory=list)  # [[min...], [max...]] per box
    ceiling: float = 3.0  # m, top of the flying volume

    @staticmethod
    def from_geometry(t: float, arena: ArenaGeometry, ceiling: float = 3.0) -> "ArenaMap":
        return ArenaMap(t=t, size=[float(s) for s in arena.size], resolution=float(arena.resolution),
                     obstacles=[[[float(v) for v in b.min], [float(v) for v in b.max]] for b in arena.obstacles],
                     ceiling=float(ceiling))

    def validate(self) -> None:
        for k, box in enumerate(self.obstacles):
            if len(box) != 2 or len(box[0]) != len(box[1]) or not all(lo < hi for lo, hi in zip(*box)):
                raise ValueError(f"obstacles: entry {k} must be [[min...], [max...]] with min < max")

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(int(round(s / self.resolution)) for s in self.size)


@dataclass(frozen=True)
class Regions:
    """`<prefix>/group/regions`: owner index (into `uavs`) of each cell in Z^1 and Z^2, -1 = none."""

    t: float
    shape: list[int]  # cells per axis [nx, ny]
    resolution: float  # m
    uavs: list[str]
    z1: list[int]
    z2: list[int] = field(default_factory=list)  # empty: no second regions (m = 1 only)
    encoding: Literal["plain", "rle"] = "rle"

    def validate(self) -> None:
        n = int(np.prod(self.shape)) if self.shape else 0
        for name in ("z1", "z2"):
            values = getattr(self, name)
            if name == "z2" and not values:
                continue
            if self.encoding == "rle":
                if len(values) % 2:
                    raise ValueError(f"{name}: run-length list needs value, count pairs (odd length {len(values)})")
                total = sum(values[1::2])
                if any(c <= 0 for c in values[1::2]) or total != n:
                    raise ValueError(f"{name}: run lengths must be positive and add up to {n} cells, got {total}")
                owners = values[0::2]
            else:
                if len(values) != n:
                    raise ValueError(f"{name}: needs {n} cells for shape {self.shape}, got {len(values)}")
                owners = values
            if owners and (min(owners) < -1 or max(owners) >= len(self.uavs)):
                raise ValueError(f"{name}: owner indices must be -1 or within 0..{len(self.uavs) - 1}")

    @staticmethod
    def from_arrays(t: float, z1: np.ndarray, z2: np.ndarray | None, resolution: float, uavs: list[str],
                    encoding: Literal["plain", "rle"] = "rle") -> "Regions":
        """Build from owner grids of shape (nx, ny) (int, -1 = no owner)."""
        z1 = np.asarray(z1, dtype=int)
        enc = rle_encode if encoding == "rle" else (lambda a: np.asarray(a, dtype=int).ravel().tolist())
        return Regions(t=t, shape=list(z1.shape), resolution=float(resolution), uavs=list(uavs), z1=enc(z1),
                       z2=[] if z2 is None else enc(np.asarray(z2, dtype=int)), encoding=encoding)

    @staticmethod
    def from_ranks(t: float, ranks: np.ndarray, free_mask: np.ndarray, resolution: float, uavs: list[str]) -> "Regions":
        """From `coverage.tessellation.ranks_from_times` output: (N_free, M) UAV indices of each free
        cell's closest (column 0 -> Z^1) and second closest (column 1 -> Z^2) UAV, cells in
        `free_mask` (arena shape, C order); obstacle cells get -1."""
        ranks = np.asarray(ranks, dtype=int).reshape(len(ranks), -1)
        free = np.asarray(free_mask, dtype=bool)
        grids = []
        for col in range(min(ranks.shape[1], 2)):
            g = np.full(free.shape, -1, dtype=int)
            g[free] = ranks[:, col]
            grids.append(g)
        return Regions.from_arrays(t, grids[0], grids[1] if len(grids) > 1 else None, resolution, uavs)

    def grid(self, which: Literal["z1", "z2"] = "z1") -> np.ndarray:
        """Owner grid of `shape` (-1 = none); an absent z2 gives all -1."""
        values = getattr(self, which)
        if not values:
            return np.full(self.shape, -1, dtype=int)
        flat = rle_decode(values) if self.encoding == "rle" else np.asarray(values, dtype=int)
        return flat.reshape(self.shape)


def rle_encode(a: np.ndarray) -> list[int]:
    """Flat C-order array -> [value, count, value, count, ...] (vectorised)."""
    flat = np.asarray(a, dtype=int).ravel()
    if flat.size == 0:
        return []
    starts = np.flatnonzero(np.r_[True, flat[1:] != flat[:-1]])
    counts = np.diff(np.r_[starts, flat.size])
    return np.stack([flat[starts], counts], axis=1).ravel().tolist()


def rle_decode(pairs: list[int]) -> np.ndarray:
    p = np.asarray(pairs, dtype=int).reshape(-1, 2)
    return np.repeat(p[:, 0], p[:, 1])


def arena_key(prefix: str) -> str:
    return f"{prefix}/group/arena"


def regions_key(prefix: str) -> str:
    return f"{prefix}/group/regions"


def encode(msg: ArenaMap | Regions) -> bytes:
    return messages.encode(msg)


def decode_arena(payload: bytes, where: str = "arena") -> ArenaMap:
    return messages.decode(ArenaMap, payload, where)


def decode_regions(payload: bytes, where: str = "regions") -> Regions:
    return messages.decode(Regions, payload, where)


class ArenaPublisher:
    """Fleet listener publishing the station's arena on `<prefix>/group/arena` every `period` s.

    `station.fleet.listeners.append(ArenaPublisher(station.cfg, station.outbox))`."""

    def __init__(self, cfg, publish, period: float = 1.0) -> None:
        self.cfg = cfg
        self.publish = publish
        self.period = period
        self._last = -np.inf

    def __call__(self, fleet) -> None:
        t = fleet.clock.now()
        if t - self._last >= self.period:
            self._last = t
            self.publish(arena_key(fleet.keys.prefix), ArenaMap.from_geometry(t, self.cfg.arena, self.cfg.ceiling))
