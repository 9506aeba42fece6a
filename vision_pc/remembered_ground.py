"""Ground seen before: cells of an earlier map that this frame cannot see, kept while they hold.

Beyond the paper (§IV maps each frame on its own): late in a swing the head camera loses the
ground just ahead of the torso, so the stone under the landing is half out of view; when that
stone moves then (random-moving: 5-12 cm, mid-swing), the part in view is too short for a sole and
no valid landing is left on the map (6 of the 10 random-moving failures before this module).
`recall` fills the cells of a new map that lie outside its view with the steppable cells of the
map planned on before. Trust the hidden, believe the visible: a region whose cells in view no
longer hold, or (a movable one) that no longer covers what the camera sees of it, has moved, and
is looked for where it went (`track_shift`); what the camera sees always wins.
docs/2026-12-20-remembered-ground.md has the measurements, and the variants not kept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from scipy.spatial.distance import pdist

from vision_pc.grid import SteppableMap
from vision_pc.known_ground import grown_back

AGREE_DZ_M = 0.03  # [m] a remembered cell in view holds when the new map is steppable this close
AGREE_SHARE = 0.9  # a region holds while this share of its cells in view still hold
MIN_SEEN_CELLS = 20  # fewer cells in view than this cannot show a region moved: kept
BEHIND_M = 0.6  # [m] remembered ground is kept this far behind the new map's near edge
TRACK_M = 0.16  # [m] a moved region is looked for this far from where it was
TRACK_STEP_M = 0.01  # [m] the finest step of that search
# [m] a movable region is a stone: its outline fits in the view (a top of 0.34 m square has a 0.48 m
# diagonal, plus a cell of segmentation either side and the cells' squares, half a cell more each
# side than their centres); a tread, beam or platform is larger, is never all in view, and is not
# recalled as one
STONE_MAX_M = 0.535


def _diameter(grid: SteppableMap, region: int) -> float:
    """Largest distance [m] across a region's outline (`Region.outline_xy`, its cells' hull): the
    same for a stone at any yaw (the diagonal of an axis-aligned box grows by up to 40 % with it)."""
    outline = next((r.outline_xy for r in grid.regions if r.id == region), None)
    if outline is None or len(outline) < 2:
        return 0.0
    return float(pdist(np.asarray(outline, float)).max())


def _fit(shifts, pts, z, grid: SteppableMap, in_view, cover) -> tuple[np.ndarray, np.ndarray]:
    """Per shift (K, 2): whether the shifted region fits what `grid` sees, and how well.

    It fits when its cells in view hold (`AGREE_SHARE` of them on steppable ground at their
    height) and, with `cover` = (the grid's cells of the regions it lies on (M, 2), a test of
    world points against the remembered region), when it covers those regions in turn: a stone
    that moved away from where the camera still sees its old part is not where it was."""
    k, n = len(shifts), len(pts)
    p = pts[None] + shifts[:, None]
    seen = np.asarray(in_view(np.column_stack([p.reshape(-1, 2), np.tile(z, k)])), bool)
    seen = seen.reshape(k, n)
    rid, h_now, _ = grid.query(p)
    holds = seen & (rid >= 0) & (np.abs(h_now - z[None, :]) < AGREE_DZ_M)
    n_in, n_holds = seen.sum(axis=1), holds.sum(axis=1)
    ok = (n_in < MIN_SEEN_CELLS) | (n_holds >= AGREE_SHARE * n_in)
    bare = np.zeros(k)
    if cover is not None and len(cover[0]):
        r_pts, inside = cover
        bare = (~inside(r_pts[None] - shifts[:, None])).sum(axis=1)
        ok &= (bare < MIN_SEEN_CELLS) | (bare <= (1.0 - AGREE_SHARE) * len(r_pts))
    # cells that hold, less cells in view that do not and seen cells it leaves bare
    score = 2.0 * n_holds - n_in - bare - np.hypot(shifts[:, 0], shifts[:, 1]) / TRACK_M
    return ok, np.where(ok, score, -np.inf)


def track_shift(
    pts: np.ndarray, z: np.ndarray, grid: SteppableMap, in_view, cover=None
) -> tuple[float, float] | None:
    """The horizontal shift (dx, dy) [m] that lays a remembered region (cells `pts` (N, 2) at
    heights `z`) back onto what `grid` sees, within `TRACK_M` (`_fit`): a stone that moved is the
    same stone, moved. None when no shift fits (it is gone, or what is in view cannot tell).
    Coarse then fine search; among equal fits the smallest shift."""
    centre, best = np.zeros(2), None
    for step, span in ((2 * TRACK_STEP_M, TRACK_M), (TRACK_STEP_M, 2 * TRACK_STEP_M)):
        r = np.arange(-span, span + step / 2, step)
        shifts = centre + np.stack(np.meshgrid(r, r), -1).reshape(-1, 2)
        ok, score = _fit(shifts, pts, z, grid, in_view, cover)
        if not ok.any():
            return best
        centre = shifts[int(np.argmax(score))]
        best = (float(centre[0]), float(centre[1]))
    return best


def recall(
    memory: SteppableMap | None,
    grid: SteppableMap,
    in_view: Callable[[np.ndarray], np.ndarray],
    regions: Sequence[int] | None = None,
    movable: Sequence[int] = (),
) -> SteppableMap:
    """`grid` with the cells of `memory` (an earlier map, same world frame) that `in_view` (world
    points (N, 3) -> bool) says this frame cannot see, from the regions of `memory` (all when
    None) whose visible cells still hold. A `movable` one (the landing's stone, no larger than
    `STONE_MAX_M`) must also cover what this frame sees of it, and is looked for where it moved
    (`track_shift`); a larger one is not recalled. `grid` itself
    when nothing is added."""
    return recall_tracked(memory, grid, in_view, regions, movable)[0]


def recall_tracked(
    memory: SteppableMap | None,
    grid: SteppableMap,
    in_view: Callable[[np.ndarray], np.ndarray],
    regions: Sequence[int] | None = None,
    movable: Sequence[int] = (),
) -> tuple[SteppableMap, dict[int, tuple[float, float]]]:
    """`recall`, and the shift (dx, dy) [m] each region of `memory` was found moved by."""
    moved: dict[int, tuple[float, float]] = {}
    if memory is None or memory.region.size == 0 or grid.region.size == 0:
        return grid, moved
    mi, mj = np.nonzero(memory.region >= 0)
    if mi.size == 0:
        return grid, moved
    w = memory.cells_to_world(mi, mj)
    h = memory.height[mi, mj].astype(float)
    lab = memory.region[mi, mj].astype(np.int64)
    seen = np.asarray(in_view(np.column_stack([w, h])), bool)
    rid, h_now, _ = grid.query(w)
    holds = seen & (rid >= 0) & (np.abs(h_now - h) < AGREE_DZ_M)
    n_lab = int(lab.max()) + 1
    n_seen = np.bincount(lab[seen], minlength=n_lab)
    n_holds = np.bincount(lab[holds], minlength=n_lab)
    kept = (n_seen < MIN_SEEN_CELLS) | (n_holds >= AGREE_SHARE * n_seen)
    wanted = np.ones(n_lab, bool)
    if regions is not None:
        wanted[:] = False
        wanted[[r for r in regions if 0 <= r < n_lab]] = True
    # a wanted region whose cells in view no longer hold has moved, or is gone: find it; a
    # movable one also when it no longer covers what this frame sees of it
    for L in np.nonzero(wanted)[0]:
        cells = lab == L
        cover = None
        if L in movable:
            if _diameter(memory, int(L)) > STONE_MAX_M:
                kept[L] = False
                continue
            ids = np.unique(rid[holds & cells])
            ri, rj = np.nonzero(np.isin(grid.region, ids)) if ids.size else ((), ())
            lo, hi = w[cells].min(axis=0) - TRACK_M, w[cells].max(axis=0) + TRACK_M
            r_pts = grid.cells_to_world(np.asarray(ri), np.asarray(rj)).reshape(-1, 2)
            r_pts = r_pts[np.all((r_pts >= lo) & (r_pts <= hi), axis=1)]

            def inside(p: np.ndarray, L: int = int(L)) -> np.ndarray:
                return memory.query(p)[0] == L

            cover = (r_pts, inside)
            kept[L] = bool(_fit(np.zeros((1, 2)), w[cells], h[cells], grid, in_view, cover)[0][0])
        if kept[L]:
            continue
        shift = track_shift(w[cells], h[cells], grid, in_view, cover)
        if shift is None:
            continue
        moved[int(L)] = shift
        w[cells] += shift
        seen[cells] = np.asarray(in_view(np.column_stack([w[cells], h[cells]])), bool)
        rid_l, h_l, _ = grid.query(w[cells])
        rid[cells], h_now[cells] = rid_l, h_l
        holds[cells] = seen[cells] & (rid_l >= 0) & (np.abs(h_l - h[cells]) < AGREE_DZ_M)
        kept[L] = True
    kept &= wanted
    use = ~seen & kept[lab]
    if not use.any():
        return grid, moved
    # room behind the near edge for what was walked over
    xs = grid.world_to_map(w[use])[:, 0]
    grid = grown_back(grid, max(float(xs.min()), grid.x_min_m - BEHIND_M))
    i, j, inside = grid.cell_index(w)
    use &= inside
    use &= grid.region[i, j] < 0
    if not use.any():
        return grid, moved
    # a remembered region continues the region of this map it still agrees with, if any
    ids = {r.id for r in grid.regions}
    next_id = max([int(grid.region.max())] + list(ids)) + 1
    normals = {r.id: r.normal for r in grid.regions}
    old_normals = {r.id: r.normal for r in memory.regions}
    target = np.full(n_lab, -1, np.int64)
    for L in np.unique(lab[use]):
        now = rid[holds & (lab == L)]
        if now.size:
            vals, counts = np.unique(now, return_counts=True)
            target[L] = int(vals[np.argmax(counts)])
        else:
            target[L], next_id = next_id, next_id + 1
            normals[int(target[L])] = old_normals.get(int(L), (0.0, 0.0, 1.0))
    region, height = grid.region.copy(), grid.height.copy()
    region[i[use], j[use]] = target[lab[use]]
    height[i[use], j[use]] = h[use]
    return grid.relabelled(region, height, normals), moved


class LandingMemory:
    """The swing's landing stone as the swing's first map knew it: every later map of the swing is
    fitted against that one map, not against the map before. A frame taken while the stone moves
    finds part of the move and the next frame the rest (fitted against the map before, the
    half-moved stone of such a frame left a smeared memory that no later frame fitted:
    random-moving 18 landed 1.1 cm over the moved stone's edge). `shift` (dx, dy) [m] is how far
    the stone was last found from where that map had it."""

    def __init__(self) -> None:
        self.step = -1
        self.reference: SteppableMap | None = None
        self.region = -1
        self.shift = (0.0, 0.0)

    def region_for(
        self, step: int, memory: SteppableMap, target_xy: Sequence[float]
    ) -> tuple[SteppableMap, int]:
        """The reference map of swing `step` (`memory` on the swing's first call) and its region
        under the landing target: the first one found, or another one the target moved onto (a
        target that followed its stone off the stone's old outline keeps the stone)."""
        if step != self.step or self.reference is None:
            self.step, self.reference, self.region, self.shift = step, memory, -1, (0.0, 0.0)
        t = int(self.reference.query(np.array([target_xy[:2]], float))[0][0])
        if t >= 0:
            self.region = t
        return self.reference, self.region

    def found(self, moved: dict[int, tuple[float, float]]) -> None:
        """Take the shift `recall_tracked` found the region at; a map where it was held where it
        was, or not found, leaves the last one (a stone once seen moved stays moved)."""
        if self.region in moved:
            self.shift = moved[self.region]
