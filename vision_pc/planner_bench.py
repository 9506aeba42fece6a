"""Footstep planner benchmark (`stepstone bench planner`, INTERFACES.md §4) and its seeded maps.

`random_stones(seed)` makes a stepping-stone course in the spirit of paper §VII-A, harder than the
built-in one: consecutive stones up to 0.30 m apart per footstep, on alternating sides, stone yaw up
to ±0.3 rad, tops ±5 cm, sizes 0.25–0.31 x 0.22–0.30 m, after a start platform. The benchmark
rasterises such courses at 1 cm (`ground_truth_map`) and times `plan_footsteps` from the stance foot
on the platform; a plan counts as found when it has the full 4 footsteps.
"""

from __future__ import annotations

import math
import time

import numpy as np

from shared.stats import bench_entry
from sim.course import Block
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.planner import PlannerConfig, PlanRequest, plan_footsteps

MAP_X_RANGE_M = (-0.30, 1.70)
MAP_Y_RANGE_M = (-0.50, 0.50)
RESOLUTION_M = 0.01
STANCE = ("right", (0.0, -0.10, 0.0, 0.0))  # the right foot on the platform; the first step is left


def obb_gap(a: Block, b: Block) -> float:
    """Planar gap between two yawed rectangles (largest separating-axis gap; < 0 when they overlap)."""
    best = -math.inf
    ca, cb = a.corners_xy(), b.corners_xy()
    for blk in (a, b):
        for ang in (blk.yaw, blk.yaw + math.pi / 2):
            ax = np.array([math.cos(ang), math.sin(ang)])
            pa, pb = ca @ ax, cb @ ax
            best = max(best, pb.min() - pa.max(), pa.min() - pb.max())
    return best


def random_stones(seed: int, n_stones: int = 6, spacing_m: tuple[float, float] = (0.20, 0.30),
                  offset_m: tuple[float, float] = (0.10, 0.15), yaw_max_rad: float = 0.30,
                  top_max_m: float = 0.05, size_x_m: tuple[float, float] = (0.26, 0.36),
                  size_y_m: tuple[float, float] = (0.20, 0.28), min_gap_m: float = 0.015) -> list[Block]:
    """A start platform (top z = 0, ending at x = 0.13) and `n_stones` stones, left first.

    Stone i is `spacing_m` ahead of stone i-1 (the stance foot at x = 0 for the first), `offset_m`
    to its side, yawed up to `yaw_max_rad`, its top within `top_max_m` of 0. Draws that come
    closer than `min_gap_m` to another block are redrawn (after 100 tries, with smaller sizes).
    """
    rng = np.random.default_rng(seed)
    blocks = [Block("start", (-0.235, 0.0, -0.05), (0.73, 0.8, 0.1))]
    x_prev = 0.0
    for i in range(n_stones):
        side = 1.0 if i % 2 == 0 else -1.0
        for attempt in range(1000):
            shrink = 0.97 ** (attempt // 100)
            cx = x_prev + rng.uniform(*spacing_m)
            cy = side * rng.uniform(*offset_m)
            sx, sy = rng.uniform(*size_x_m) * shrink, rng.uniform(*size_y_m) * shrink
            yaw = rng.uniform(-yaw_max_rad, yaw_max_rad)
            top = rng.uniform(-top_max_m, top_max_m)
            b = Block(f"s{i + 1}", (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)
            if all(obb_gap(b, o) >= min_gap_m for o in blocks):
                break
        else:
            raise RuntimeError(f"could not place stone {i + 1} for seed {seed}")
        blocks.append(b)
        x_prev = cx
    return blocks


def random_stones_map(seed: int, **kw) -> SteppableMap:
    return ground_truth_map(random_stones(seed, **kw), (0.0, 0.0, 0.0), MAP_X_RANGE_M, MAP_Y_RANGE_M,
                            RESOLUTION_M)


def bench_planner(n: int = 1000, seed: int = 0, n_maps: int = 50, cfg: PlannerConfig | None = None
                  ) -> dict[str, object]:
    """Time `n` plans on `n_maps` seeded stepping-stone maps (request seeds vary per plan)."""
    cfg = cfg or PlannerConfig()
    maps = [random_stones_map(seed * 1000 + k) for k in range(n_maps)]
    side, pose = STANCE
    for m in maps[:3]:  # warm-up (imports, caches)
        plan_footsteps(m, PlanRequest(side, pose, seed=0), cfg)
    times, found = [], 0
    for i in range(n):
        req = PlanRequest(side, pose, seed=seed * 100003 + i)
        t = time.perf_counter()
        plan = plan_footsteps(maps[i % n_maps], req, cfg)
        times.append((time.perf_counter() - t) * 1e3)
        found += len(plan.footsteps) == cfg.max_footsteps
    return bench_entry(times, footsteps=cfg.max_footsteps, found_rate=round(found / max(n, 1), 4),
                       map={"kind": "random-stepping-stones", "size_m": [MAP_X_RANGE_M[1] - MAP_X_RANGE_M[0],
                                                                         MAP_Y_RANGE_M[1] - MAP_Y_RANGE_M[0]],
                            "resolution_m": RESOLUTION_M, "maps": n_maps, "stones": 6, "seed": seed},
                       sample_budget=cfg.sample_budget, batch_size=cfg.batch_size)
