"""The steppable map: a gravity-aligned 1 cm grid of traversable planes (paper §IV, Fig. 3 right).

The map frame is gravity-aligned with its origin at `pose_world` = (x, y, yaw) in the world frame
(usually the robot base at capture time, x along its heading). Cell (i, j) covers map-frame
x in [x_min + j*res, x_min + (j+1)*res), y in [y_min + i*res, ...). Rows are y, columns are x.

Per cell: `region` (plane id, -1 = not steppable), `height` (surface z in world, NaN if not steppable),
`edge_distance` (distance from the cell centre to the outline of its region [m], 0 if not steppable).
Per region: its plane and outline. All queries take world-frame points and are vectorised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class Region:
    """One traversable plane: n·p = offset in world frame (n unit, n_z > 0)."""

    id: int
    normal: tuple[float, float, float]
    offset: float
    height_m: float  # mean surface height of its cells
    n_cells: int
    outline_xy: np.ndarray = field(
        repr=False
    )  # (K, 2) world-frame polygon (convex hull of its cells)


@dataclass
class SteppableMap:
    resolution_m: float
    pose_world: tuple[float, float, float]
    x_min_m: float
    y_min_m: float
    region: np.ndarray  # (ny, nx) int16
    height: np.ndarray  # (ny, nx) float32, NaN where not steppable
    edge_distance: np.ndarray  # (ny, nx) float32 [m]
    regions: tuple[Region, ...] = ()
    frame_seq: int = -1
    stamp_ns: int = 0
    reason: str | None = None  # why the map is empty, when it is
    timings_ms: dict[str, float] = field(default_factory=dict)
    # `regions` were described from this map's own cells on its own extent (`from_labels`), so a
    # relabelled copy may keep those whose cells did not change (a map grown or built otherwise
    # holds regions described on another extent: their cell centres round differently)
    regions_from_cells: bool = field(default=False, repr=False, compare=False)

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def empty(
        cls,
        reason: str,
        resolution_m: float = 0.01,
        pose_world=(0.0, 0.0, 0.0),
        frame_seq: int = -1,
        stamp_ns: int = 0,
    ) -> SteppableMap:
        z = np.zeros((0, 0))
        return cls(
            resolution_m,
            tuple(pose_world),
            0.0,
            0.0,
            z.astype(np.int16),
            z.astype(np.float32),
            z.astype(np.float32),
            (),
            frame_seq,
            stamp_ns,
            reason,
        )

    @classmethod
    def from_labels(
        cls,
        region: np.ndarray,
        height: np.ndarray,
        resolution_m: float,
        pose_world: Sequence[float],
        x_min_m: float,
        y_min_m: float,
        normals: dict[int, tuple[float, float, float]] | None = None,
        keep: dict[int, Region] | None = None,
        **kw,
    ) -> SteppableMap:
        """Build a map from a label grid and a height grid: computes edge distance and regions
        (`keep`: regions known to be described already, by id, used as they are)."""
        region = np.ascontiguousarray(region, dtype=np.int16)
        height = np.where(region >= 0, height, np.nan).astype(np.float32)
        m = cls(
            resolution_m,
            tuple(float(v) for v in pose_world),
            x_min_m,
            y_min_m,
            region,
            height,
            np.zeros(region.shape, np.float32),
            **kw,
        )
        m.edge_distance = edge_distance_grid(region, resolution_m)
        m.regions = m._describe_regions(normals or {}, keep or {})
        m.regions_from_cells = True
        return m

    def relabelled(
        self,
        region: np.ndarray,
        height: np.ndarray,
        normals: dict[int, tuple[float, float, float]] | None = None,
    ) -> SteppableMap:
        """This map's frame, extent and stamps with new labels and heights (regions recomputed,
        except those whose cells, heights and normal are this map's: they are kept as they are)."""
        return SteppableMap.from_labels(
            region,
            height,
            self.resolution_m,
            self.pose_world,
            self.x_min_m,
            self.y_min_m,
            normals,
            keep=self._unchanged_regions(region, height),
            frame_seq=self.frame_seq,
            stamp_ns=self.stamp_ns,
            timings_ms=dict(self.timings_ms),
        )

    def _unchanged_regions(self, region: np.ndarray, height: np.ndarray) -> dict[int, Region]:
        """This map's regions that no cell of (region, height) changes: same cells, same heights
        (a region's description depends on nothing else but its normal)."""
        if not self.regions_from_cells or np.shape(region) != self.region.shape or not self.regions:
            return {}
        region = np.asarray(region)
        h = np.where(region >= 0, height, np.nan).astype(np.float32)
        same_h = (h == self.height) | (np.isnan(h) & np.isnan(self.height))
        diff = (region != self.region) | ~same_h
        if not diff.any():
            return {r.id: r for r in self.regions}
        touched = set(np.unique(self.region[diff]).tolist()) | set(np.unique(region[diff]).tolist())
        return {r.id: r for r in self.regions if r.id not in touched}

    def _describe_regions(
        self, normals: dict[int, tuple[float, float, float]], keep: dict[int, Region]
    ) -> tuple[Region, ...]:
        from scipy.spatial import ConvexHull, QhullError

        reg = self.region
        if reg.size == 0 or not (reg >= 0).any():
            return ()
        # per-region sums in one pass each; the hull of a region's cell squares is the hull of its
        # boundary cells' squares, so only those go to qhull (a 2 m x 1 m slab: 0.6 ms, not 75 ms)
        ii, jj = np.nonzero(reg >= 0)
        r = reg[ii, jj].astype(np.int64)
        nreg = int(r.max()) + 1
        cnt = np.bincount(r, minlength=nreg)
        with np.errstate(invalid="ignore", divide="ignore"):
            hs = np.bincount(r, weights=np.nan_to_num(self.height[ii, jj]), minlength=nreg)
            hn = np.bincount(r, weights=np.isfinite(self.height[ii, jj]), minlength=nreg)
            mi = np.bincount(r, weights=ii, minlength=nreg) / cnt
            mj = np.bincount(r, weights=jj, minlength=nreg) / cnt
            hmean = hs / hn
        centre = self.cells_to_world(mi, mj)
        p = np.pad(reg, 1, constant_values=-1)
        c = p[1:-1, 1:-1]
        boundary = (c >= 0) & (
            (p[:-2, 1:-1] != c) | (p[2:, 1:-1] != c) | (p[1:-1, :-2] != c) | (p[1:-1, 2:] != c)
        )
        bi, bj = np.nonzero(boundary)
        br = reg[bi, bj]
        order = np.argsort(br, kind="stable")
        bi, bj, br = bi[order], bj[order], br[order]
        starts = np.searchsorted(br, np.arange(nreg + 1))
        bxy = self.cells_to_world(bi, bj)
        h = self.resolution_m / 2
        out = []
        for rid in np.flatnonzero(cnt):
            kept = keep.get(int(rid))
            if kept is not None and kept.normal == normals.get(int(rid), (0.0, 0.0, 1.0)):
                out.append(kept)  # its cells and heights are the ones it was described from
                continue
            xy = bxy[starts[rid] : starts[rid + 1]]
            outline = xy
            if len(xy) >= 3:
                # outline of the cell squares, not of the centres
                pts = np.concatenate([xy + [dx, dy] for dx in (-h, h) for dy in (-h, h)])
                try:
                    outline = pts[ConvexHull(pts).vertices]
                except QhullError:
                    outline = pts
            n = normals.get(int(rid), (0.0, 0.0, 1.0))
            hm = float(hmean[rid])
            # the plane through the region's centroid (n may be tilted)
            offset = float(np.dot(n, [float(centre[rid, 0]), float(centre[rid, 1]), hm]))
            out.append(Region(int(rid), n, offset, hm, int(cnt[rid]), outline))
        return tuple(out)

    # ---- geometry -----------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.region.shape  # type: ignore[return-value]

    @property
    def is_empty(self) -> bool:
        return self.region.size == 0 or not (self.region >= 0).any()

    def world_to_map(self, xy: np.ndarray) -> np.ndarray:
        x0, y0, yaw = self.pose_world
        c, s = math.cos(yaw), math.sin(yaw)
        dx = xy[..., 0] - x0
        dy = xy[..., 1] - y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def map_to_world(self, xy: np.ndarray) -> np.ndarray:
        x0, y0, yaw = self.pose_world
        c, s = math.cos(yaw), math.sin(yaw)
        return np.stack(
            [x0 + c * xy[..., 0] - s * xy[..., 1], y0 + s * xy[..., 0] + c * xy[..., 1]], axis=-1
        )

    def cells_to_world(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        r = self.resolution_m
        mx = self.x_min_m + (np.asarray(j) + 0.5) * r
        my = self.y_min_m + (np.asarray(i) + 0.5) * r
        return self.map_to_world(np.stack([mx, my], axis=-1))

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points (..., 2) -> row, column (clipped) and an inside-the-grid mask."""
        m = self.world_to_map(np.asarray(xy, dtype=float))
        j = np.floor((m[..., 0] - self.x_min_m) / self.resolution_m).astype(np.int64)
        i = np.floor((m[..., 1] - self.y_min_m) / self.resolution_m).astype(np.int64)
        ny, nx = self.region.shape
        inside = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
        return np.clip(i, 0, max(ny - 1, 0)), np.clip(j, 0, max(nx - 1, 0)), inside

    # ---- queries the planner needs ------------------------------------------------------------
    def query(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For world points (..., 2): region id (-1 off-map/not steppable), height, edge distance."""
        if self.region.size == 0:
            shp = np.shape(xy)[:-1]
            return (
                np.full(shp, -1, np.int16),
                np.full(shp, np.nan, np.float32),
                np.zeros(shp, np.float32),
            )
        i, j, inside = self.cell_index(xy)
        rid = np.where(inside, self.region[i, j], -1).astype(np.int16)
        h = np.where(inside, self.height[i, j], np.nan)
        d = np.where(inside, self.edge_distance[i, j], 0.0)
        return rid, h, d

    def on_one_plane(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For point sets (N, K, 2): whether all K points lie on one steppable region, and that id."""
        rid, _, _ = self.query(xy)
        first = rid[..., 0]
        ok = (first >= 0) & (rid == first[..., None]).all(axis=-1)
        return ok, np.where(ok, first, -1)

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        return self.query(xy)[1]


def edge_distance_grid(region: np.ndarray, resolution_m: float) -> np.ndarray:
    """Distance from each steppable cell centre to the outline of its own region [m] (one EDT)."""
    if region.size == 0:
        return np.zeros(region.shape, np.float32)
    p = np.pad(region, 1, constant_values=-1)
    c = p[1:-1, 1:-1]
    interior = (
        (c >= 0)
        & (p[:-2, 1:-1] == c)
        & (p[2:, 1:-1] == c)
        & (p[1:-1, :-2] == c)
        & (p[1:-1, 2:] == c)
    )
    d = ndimage.distance_transform_edt(interior)
    return np.where(region >= 0, (d + 0.5) * resolution_m, 0.0).astype(np.float32)


def ground_truth_map(
    blocks: Sequence,
    pose_world: Sequence[float] = (0.0, 0.0, 0.0),
    x_range_m: tuple[float, float] = (0.0, 2.0),
    y_range_m: tuple[float, float] = (-0.5, 0.5),
    resolution_m: float = 0.01,
    min_area_m2: float = 0.0,
) -> SteppableMap:
    """Rasterise block tops (sim.course.Block-like: center, size, yaw, top_z) into a map.

    The reference the mapping tests compare against, and the synthetic map the planner tests use.
    Where tops overlap in plan view, the highest wins. Region id = index of the block in `blocks`.
    """
    nx = round((x_range_m[1] - x_range_m[0]) / resolution_m)
    ny = round((y_range_m[1] - y_range_m[0]) / resolution_m)
    m = SteppableMap(
        resolution_m,
        tuple(float(v) for v in pose_world),
        x_range_m[0],
        y_range_m[0],
        np.full((ny, nx), -1, np.int16),
        np.full((ny, nx), np.nan, np.float32),
        np.zeros((ny, nx), np.float32),
    )
    ii, jj = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    xy = m.cells_to_world(ii, jj)
    best = np.full((ny, nx), -np.inf)
    for k, b in enumerate(blocks):
        inside = b.contains_xy(xy)
        if min_area_m2 and inside.sum() * resolution_m**2 < min_area_m2:
            continue
        upd = inside & (b.top_z > best)
        m.region[upd] = k
        m.height[upd] = b.top_z
        best[upd] = b.top_z
    m.edge_distance = edge_distance_grid(m.region, resolution_m)
    m.regions = m._describe_regions({}, {})
    m.regions_from_cells = True
    return m
