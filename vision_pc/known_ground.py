"""Ground known by touch: the soles standing on it, added to a per-frame map where it cannot see.

Beyond the paper (§IV maps each frame on its own): the head camera sees the ground from about
0.1 m ahead of the torso, so the ground under and around the feet is never in the map. Standing
0.2-0.6 m back from a platform's edge, the platform ahead in view is then too short for a sole,
and the only footsteps the map offers are a jump past the edge. The soles on the ground are
steppable for certain, and a plane the camera sees right in front of a sole at the sole's height
is the plane it stands on: `with_soles` fills the convex hull of the sole and the cells of that
region within `JOIN_REACH_M` of it (the plane continues between them) as far as `JOIN_RING_M`
around the sole, or the sole alone when no visible region continues it. Each sole joins only its own region, so a gap between two stones
the feet stand on is never bridged. Only cells the frame left unknown are filled: what the camera
sees always wins.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from vision_pc.grid import SteppableMap

JOIN_DZ_M = 0.02  # [m] a visible region this close in height next to a sole is the one it stands on
JOIN_RING_M = 0.03  # [m] how far around the sole that region is looked for
JOIN_REACH_M = 0.35  # [m] cells of that region this close to the sole centre shape the hull
STAND_GROW_M = 0.05  # [m] the standing patch reaches this far behind and beside the soles
# [m] the farthest a cell of the ring around a sole lies from its centre
_RING_REACH_M = math.hypot(SOLE_LENGTH_M / 2 + JOIN_RING_M, SOLE_WIDTH_M / 2 + JOIN_RING_M)


def _window(grid: SteppableMap, x: float, y: float, radius_m: float) -> tuple[slice, slice]:
    """Rows and columns of the cells within `radius_m` of world (x, y) (a square, clipped): the
    masks below are computed there only (the whole grid per sole was a tenth of vision's CPU)."""
    m = grid.world_to_map(np.array([x, y], float))
    r, (ny, nx) = grid.resolution_m, grid.region.shape
    j0 = max(int(math.floor((m[0] - radius_m - grid.x_min_m) / r)) - 1, 0)
    j1 = min(int(math.ceil((m[0] + radius_m - grid.x_min_m) / r)) + 1, nx)
    i0 = max(int(math.floor((m[1] - radius_m - grid.y_min_m) / r)) - 1, 0)
    i1 = min(int(math.ceil((m[1] + radius_m - grid.y_min_m) / r)) + 1, ny)
    return slice(i0, max(i0, i1)), slice(j0, max(j0, j1))


def _cells(grid: SteppableMap, win: tuple[slice, slice]) -> np.ndarray:
    """World centres (h, w, 2) of the cells of a window."""
    ii, jj = np.mgrid[win[0], win[1]]
    return grid.cells_to_world(ii, jj)


def _sole_mask(grid: SteppableMap, x: float, y: float, yaw: float, grow_m: float) -> np.ndarray:
    """Cells whose centres lie inside the sole at (x, y, yaw) grown by `grow_m`."""
    hl, hw = SOLE_LENGTH_M / 2 + grow_m, SOLE_WIDTH_M / 2 + grow_m
    out = np.zeros(grid.region.shape, bool)
    win = _window(grid, x, y, math.hypot(hl, hw))
    w = _cells(grid, win)
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = w[..., 0] - x, w[..., 1] - y
    u, v = c * dx + s * dy, -s * dx + c * dy
    out[win] = (np.abs(u) <= hl) & (np.abs(v) <= hw)
    return out


def _hull_mask(
    grid: SteppableMap, sole: Sequence[float], own: np.ndarray, within_m: float = JOIN_REACH_M
) -> np.ndarray:
    """Cells inside the convex hull of the sole and the cells of `own` near it, as far as
    `within_m` from the sole centre (the hull reaches no further than `JOIN_REACH_M`)."""
    x, y, yaw = sole
    near = _window(grid, x, y, JOIN_REACH_M)
    ii, jj = np.nonzero(own[near])
    w = grid.cells_to_world(ii + near[0].start, jj + near[1].start)
    w = w[np.hypot(w[:, 0] - x, w[:, 1] - y) <= JOIN_REACH_M]
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = SOLE_LENGTH_M / 2, SOLE_WIDTH_M / 2
    corners = np.array(
        [[x + c * a - s * b, y + s * a + c * b] for a in (-hx, hx) for b in (-hy, hy)]
    )
    pts = np.vstack([corners, w])
    try:
        eq = ConvexHull(pts).equations
    except QhullError:
        return _sole_mask(grid, x, y, yaw, 0.0)
    out = np.zeros(grid.region.shape, bool)
    win = _window(grid, x, y, within_m)
    out[win] = np.all(_cells(grid, win) @ eq[:, :2].T + eq[:, 2] <= 1e-9, axis=-1)
    return out


def _extended_back(grid: SteppableMap, soles: Sequence[Sequence[float]]) -> SteppableMap:
    """`grid`, grown behind its near edge (empty cells) far enough to hold the soles."""
    half = math.hypot(SOLE_LENGTH_M, SOLE_WIDTH_M) / 2 + JOIN_RING_M
    xs = grid.world_to_map(np.array([[f[0], f[1]] for f in soles]))[:, 0]
    return grown_back(grid, float(xs.min() - half))


def grown_back(grid: SteppableMap, x_min_m: float) -> SteppableMap:
    """`grid` with empty cells added behind its near edge as far as map-frame x = `x_min_m`."""
    r = grid.resolution_m
    need = grid.x_min_m - x_min_m
    if need <= 0:
        return grid
    k = int(math.ceil(need / r))
    ny = grid.region.shape[0]
    return SteppableMap(
        r,
        grid.pose_world,
        grid.x_min_m - k * r,
        grid.y_min_m,
        np.hstack([np.full((ny, k), -1, grid.region.dtype), grid.region]),
        np.hstack([np.full((ny, k), np.nan, grid.height.dtype), grid.height]),
        np.hstack([np.zeros((ny, k), grid.edge_distance.dtype), grid.edge_distance]),
        grid.regions,
        grid.frame_seq,
        grid.stamp_ns,
        grid.reason,
        dict(grid.timings_ms),
    )


def with_soles(
    grid: SteppableMap, soles: Sequence[Sequence[float]], grow_m: float = 0.0
) -> SteppableMap:
    """`grid` with the soles (x, y, z, yaw) on it (a new map, grown behind its near edge to hold
    them where needed; `grid` itself when they add nothing). `grow_m` fills each sole that much
    larger: a foothold to plan on again must pass the validity test's margins where it is known."""
    if grid.region.size == 0 or not soles:
        return grid
    grid = _extended_back(grid, soles)
    region, height = grid.region.copy(), grid.height.copy()
    next_id = max([int(region.max())] + [r.id for r in grid.regions]) + 1
    normals = {r.id: r.normal for r in grid.regions}
    changed = False
    for x, y, z, yaw in soles:
        cells = _sole_mask(grid, x, y, yaw, grow_m) & (region < 0)
        if not cells.any():
            continue
        ring = _sole_mask(grid, x, y, yaw, JOIN_RING_M)
        near = ring & (region >= 0) & (np.abs(height - z) < JOIN_DZ_M)
        if near.any():
            ids, counts = np.unique(region[near], return_counts=True)
            rid = int(ids[np.argmax(counts)])
            # the hull only as far as the ring: the plane is joined where it touches the sole,
            # never across a gap to another stone that moved (or shows noise) next to it
            hull = _hull_mask(grid, (x, y, yaw), region == rid, _RING_REACH_M) & ring
            cells = (hull | cells) & (region < 0)
        else:
            rid, next_id = next_id, next_id + 1
            normals[rid] = (0.0, 0.0, 1.0)
        region[cells] = rid
        height[cells] = z
        changed = True
    if not changed:
        return grid
    return grid.relabelled(region, height, normals)


def with_standing_patch(grid: SteppableMap, soles: Sequence[Sequence[float]]) -> SteppableMap:
    """`grid` with the ground the robot starts on: the hull of both soles (x, y, z, yaw) grown
    `STAND_GROW_M` behind and beside them, at their height, where the map is unknown. Never ahead
    of the toes, where the camera's blind strip may hide the edge the robot stands at. Assumed
    once, before the first step (the area under a standing robot has never been in view): a
    robot turning or changing its leading foot there needs more room than its soles."""
    if grid.region.size == 0 or len(soles) != 2:
        return grid
    (x1, y1, z1, yaw1), (x2, y2, z2, yaw2) = (tuple(float(v) for v in s) for s in soles)
    if abs(z1 - z2) >= JOIN_DZ_M:
        return grid
    grid = _extended_back(grid, soles)
    corners = []
    for x, y, yaw in ((x1, y1, yaw1), (x2, y2, yaw2)):
        c, s = math.cos(yaw), math.sin(yaw)
        for a in (-SOLE_LENGTH_M / 2 - STAND_GROW_M, SOLE_LENGTH_M / 2):
            for b in (-SOLE_WIDTH_M / 2 - STAND_GROW_M, SOLE_WIDTH_M / 2 + STAND_GROW_M):
                corners.append([x + c * a - s * b, y + s * a + c * b])
    try:
        eq = ConvexHull(np.array(corners)).equations
    except QhullError:
        return grid
    ny, nx = grid.region.shape
    gi, gj = np.mgrid[0:ny, 0:nx]
    cw = grid.cells_to_world(gi, gj)
    cells = np.all(cw @ eq[:, :2].T + eq[:, 2] <= 1e-9, axis=-1) & (grid.region < 0)
    if not cells.any():
        return grid
    region, height = grid.region.copy(), grid.height.copy()
    z = 0.5 * (z1 + z2)
    # the region the soles' own plane already has in view, else a new one
    near = np.all(cw @ eq[:, :2].T + eq[:, 2] <= JOIN_RING_M, axis=-1)
    near &= (region >= 0) & (np.abs(height - z) < JOIN_DZ_M)
    if near.any():
        ids, counts = np.unique(region[near], return_counts=True)
        rid = int(ids[np.argmax(counts)])
    else:
        rid = max([int(region.max())] + [r.id for r in grid.regions]) + 1
    region[cells] = rid
    height[cells] = z
    normals = {r.id: r.normal for r in grid.regions}
    normals.setdefault(rid, (0.0, 0.0, 1.0))
    return grid.relabelled(region, height, normals)
