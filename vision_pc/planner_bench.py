"""Footstep planner benchmark (`stepstone bench planner`, INTERFACES.md §4), its seeded maps and an
exhaustive reference search.

`random_stones(seed)` makes a stepping-stone course in the spirit of paper §VII-A, harder than the
built-in one: consecutive stones 0.20–0.30 m apart per footstep, on alternating sides, stone yaw up
to ±0.3 rad, tops ±5 cm, after a start platform. The benchmark rasterises such courses at 1 cm
(`ground_truth_map`, 2 m x 1 m) and times `plan_footsteps` from the right foot on the platform.
`reference_path` searches a dense pose grid per stone (1 cm, 0.05 rad) depth-first for a path over
stones 1..4; `found_rate` is the share of plans onto stones 1..4 on the maps where it finds one.
"""

from __future__ import annotations

import math
import time

import numpy as np

from robot.side import SIDE_SIGN
from shared.stats import bench_entry
from sim.course import Block
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.plan_types import PlannerConfig, PlanRequest
from vision_pc.planner import plan_footsteps
from vision_pc.prepared_map import prepare_map
from vision_pc.reachability import ReachabilityConfig, reachable, relative_step
from vision_pc.safety import SafetyConfig, validity_test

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


def random_stones(
    seed: int,
    n_stones: int = 6,
    spacing_m: tuple[float, float] = (0.20, 0.30),
    offset_m: tuple[float, float] = (0.10, 0.15),
    yaw_max_rad: float = 0.30,
    top_max_m: float = 0.05,
    size_x_m: tuple[float, float] = (0.26, 0.36),
    size_y_m: tuple[float, float] = (0.20, 0.28),
    min_gap_m: float = 0.015,
    allow_shrink: bool = True,
) -> list[Block]:
    """A start platform (top z = 0, ending at x = 0.13) and `n_stones` stones, left first.

    Stone i is `spacing_m` ahead of stone i-1 (the stance foot at x = 0 for the first), `offset_m`
    to its side, yawed up to `yaw_max_rad`, its top within `top_max_m` of 0. Draws that come
    closer than `min_gap_m` to another block are redrawn (after 100 tries, with smaller sizes,
    unless `allow_shrink` is False: then a `ValueError` says the seed does not fit the ranges).
    """
    rng = np.random.default_rng(seed)
    blocks = [Block("start", (-0.235, 0.0, -0.05), (0.73, 0.8, 0.1))]
    x_prev = 0.0
    for i in range(n_stones):
        side = 1.0 if i % 2 == 0 else -1.0
        for attempt in range(1000 if allow_shrink else 100):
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
            raise ValueError(f"could not place stone {i + 1} for seed {seed}")
        blocks.append(b)
        x_prev = cx
    return blocks


def random_stones_map(seed: int, **kw) -> SteppableMap:
    return ground_truth_map(
        random_stones(seed, **kw), (0.0, 0.0, 0.0), MAP_X_RANGE_M, MAP_Y_RANGE_M, RESOLUTION_M
    )


BENCH_STONES = {"size_x_m": (0.27, 0.36), "size_y_m": (0.21, 0.28)}


def stone_poses(
    grid: SteppableMap,
    block: Block,
    scfg: SafetyConfig,
    step_m: float = 0.01,
    yaw_step_rad: float = 0.05,
    yaw_max_rad: float = 0.75,
) -> tuple[np.ndarray, ...]:
    """Every valid pose (x, y, z, yaw) of a dense grid over a stone: 1 cm positions, 0.05 rad yaws."""
    hx, hy = (
        block.size[0] / 2 - 0.06,
        block.size[1] / 2 - 0.06,
    )  # no sole centre nearer the edge fits
    us, vs = np.arange(-hx, hx + 1e-9, step_m), np.arange(-hy, hy + 1e-9, step_m)
    u, v = (a.ravel() for a in np.meshgrid(us, vs, indexing="ij"))
    c, s = math.cos(block.yaw), math.sin(block.yaw)
    x, y = block.center[0] + c * u - s * v, block.center[1] + s * u + c * v
    yaws = np.arange(-yaw_max_rad, yaw_max_rad + 1e-9, yaw_step_rad)
    x, y, w = np.repeat(x, len(yaws)), np.repeat(y, len(yaws)), np.tile(yaws, len(u))
    ok, _, z = validity_test(grid, x, y, w, scfg)
    return x[ok], y[ok], z[ok], w[ok]


def reference_path(
    grid: SteppableMap,
    blocks: list[Block],
    stance: tuple,
    depth: int,
    rc: ReachabilityConfig,
    scfg: SafetyConfig,
) -> list[tuple[float, float, float, float]] | None:
    """Exhaustive search: `depth` footsteps from `stance` = (side, pose), footstep m on stone m."""
    cands = [stone_poses(grid, blocks[i], scfg) for i in range(1, depth + 1)]
    dead: list[set[int]] = [set() for _ in range(depth)]

    def dfs(level: int, pose, side: int):
        if level == depth:
            return []
        x, y, z, w = cands[level]
        dx, dy, dyaw = relative_step(pose[0], pose[1], pose[3], x, y, w)
        for j in np.flatnonzero(reachable(dx, dy, dyaw, z - pose[2], -side, rc)):
            if j not in dead[level]:
                rest = dfs(level + 1, (x[j], y[j], z[j], w[j]), -side)
                if rest is not None:
                    return [(float(x[j]), float(y[j]), float(z[j]), float(w[j])), *rest]
                dead[level].add(int(j))
        return None

    return dfs(0, stance[1], SIDE_SIGN[stance[0]])


def bench_planner(
    n: int = 1000, seed: int = 0, n_maps: int = 50, cfg: PlannerConfig | None = None
) -> dict[str, object]:
    """Time `n` plans on `n_maps` seeded stepping-stone maps (a new request seed for every plan).

    `p50_ms`/`p99_ms` time `plan_footsteps` on maps already prepared for the planner
    (`prepare_map`, once per map: what a node does when a map arrives); `prepare_p50_ms` is that
    per-map step, and `with_prepare_p50_ms`/`_p99_ms` time a plan on a map seen for the first time.
    A plan is found when its 4 footsteps go onto stones 1, 2, 3, 4; `found_rate` counts the plans on
    maps where `reference_path` finds such a path (with 2.5 mm more clearance than the planner
    needs), `found_rate_all_maps` all of them.
    """
    cfg = cfg or PlannerConfig()
    blocks = [random_stones(seed * 1000 + k, **BENCH_STONES) for k in range(n_maps)]
    maps = [
        ground_truth_map(b, (0.0, 0.0, 0.0), MAP_X_RANGE_M, MAP_Y_RANGE_M, RESOLUTION_M)
        for b in blocks
    ]
    side, pose = STANCE
    for m in maps[:3]:  # warm-up (imports, caches)
        plan_footsteps(m, PlanRequest(side, pose, seed=0), cfg)
    ref_cfg = SafetyConfig(inflation_m=cfg.safety.inflation_m + 0.0025)
    feasible = [
        reference_path(m, b, STANCE, 4, cfg.reach, ref_cfg) is not None
        for m, b in zip(maps, blocks, strict=True)
    ]
    times, cold, prep, found, found_feasible = [], [], [], 0, 0
    for i in range(n):
        m = maps[i % n_maps]
        req = PlanRequest(side, pose, seed=seed * 100003 + i)
        m.__dict__.pop("_planner_prepared", None)  # a map seen for the first time
        t = time.perf_counter()
        plan_footsteps(m, req, cfg)
        cold.append((time.perf_counter() - t) * 1e3)
        prep.append(prepare_map(m, cfg).prepare_ms)
        t = time.perf_counter()
        plan = plan_footsteps(m, req, cfg)  # the same request on the prepared map
        times.append((time.perf_counter() - t) * 1e3)
        ok = plan.regions == (1, 2, 3, 4)
        found += ok
        found_feasible += ok and feasible[i % n_maps]
    return bench_entry(
        times,
        footsteps=cfg.max_footsteps,
        found_rate=round(found_feasible / max(sum(feasible[i % n_maps] for i in range(n)), 1), 4),
        found_rate_all_maps=round(found / max(n, 1), 4),
        prepare_p50_ms=bench_entry(prep)["p50_ms"],
        with_prepare_p50_ms=bench_entry(cold)["p50_ms"],
        with_prepare_p99_ms=bench_entry(cold)["p99_ms"],
        map={
            "kind": "random-stepping-stones",
            "size_m": [
                round(MAP_X_RANGE_M[1] - MAP_X_RANGE_M[0], 3),
                round(MAP_Y_RANGE_M[1] - MAP_Y_RANGE_M[0], 3),
            ],
            "resolution_m": RESOLUTION_M,
            "maps": n_maps,
            "maps_feasible": int(sum(feasible)),
            "stones": 6,
            "seed": seed,
            "stone_size_m": [list(BENCH_STONES["size_x_m"]), list(BENCH_STONES["size_y_m"])],
            "stone_yaw_max_rad": 0.3,
            "stone_top_max_m": 0.05,
            "stone_spacing_m": [0.20, 0.30],
        },
        sample_budget=cfg.sample_budget,
        batch_size=cfg.batch_size,
    )
