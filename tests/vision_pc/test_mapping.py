"""Terrain mapping (paper §IV) against the course's ground truth, on rendered depth frames.

Reference: `ground_truth_map` of the course's block tops at the true base pose, restricted to what the
camera can see (cell centre in the image, in range and not occluded in the exact depth image).
Checks: every visible stone top is its own region; outlines within a tolerance of the true edges
(no steppable cell centre more than `tol` outside its top, every visible cell at least `tol` inside it
steppable); heights; steppable-cell precision / recall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import ndimage

from sim.camera import CameraConfig, DepthCamera, DepthNoiseConfig, standing_torso_pose
from sim.course import Block, Course, parse_course
from sim.courses import BUILTIN
from vision_pc.depth import Intrinsics, project
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.mapping import MappingConfig, build_map, map_from_frame

RES = 0.01


# ---- evaluation ---------------------------------------------------------------------------------


@dataclass
class TopTruth:
    """A block top as a plane over a plan-view polygon (tilted tops included)."""

    corners_xy: np.ndarray  # (4, 2) world, counter-clockwise
    normal: np.ndarray  # unit, world
    point: np.ndarray  # a point on the top

    @classmethod
    def of(cls, b: Block) -> TopTruth:
        roll, pitch = b.tilt
        R = _rz(b.yaw) @ _ry(pitch) @ _rx(roll)
        hx, hy, hz = (s / 2 for s in b.size)
        loc = np.array([[hx, hy, hz], [-hx, hy, hz], [-hx, -hy, hz], [hx, -hy, hz]])
        w = loc @ R.T + np.asarray(b.center)
        return cls(w[:, :2], R[:, 2], w.mean(axis=0))

    def z_at(self, xy: np.ndarray) -> np.ndarray:
        n, p = self.normal, self.point
        return p[2] - (n[0] * (xy[..., 0] - p[0]) + n[1] * (xy[..., 1] - p[1])) / n[2]

    def edge_distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed plan-view distance to the outline (positive inside) of a convex CCW polygon."""
        c = self.corners_xy
        d = np.full(xy.shape[:-1], np.inf)
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            e = (b - a) / np.linalg.norm(b - a)
            d = np.minimum(d, e[0] * (xy[..., 1] - a[1]) - e[1] * (xy[..., 0] - a[0]))
        return d


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def top_groups(blocks: list[Block], touch_m: float = 0.002, dz_m: float = 0.002) -> list[int]:
    """Group index per block: untilted tops that touch at the same height are one surface (a stair
    tread flush with its landing, the narrow beam with its platforms) - no camera can split them."""
    tops = [TopTruth.of(b) for b in blocks]
    parent = list(range(len(blocks)))

    def find(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i, a in enumerate(blocks):
        for j in range(i + 1, len(blocks)):
            b = blocks[j]
            if a.tilt != (0.0, 0.0) or b.tilt != (0.0, 0.0) or abs(a.top_z - b.top_z) > dz_m:
                continue
            # touching: a corner of one within touch_m of the other's outline
            if (tops[i].edge_distance(tops[j].corners_xy).max() > -touch_m
                    or tops[j].edge_distance(tops[i].corners_xy).max() > -touch_m):
                parent[find(j)] = find(i)
    roots = sorted({find(i) for i in range(len(blocks))})
    return [roots.index(find(i)) for i in range(len(blocks))]


def truth_map(blocks: list[Block], base_pose, cfg: MappingConfig) -> tuple[np.ndarray, np.ndarray, list]:
    """(group, height) grids of the true tops in the map frame at `base_pose` (highest wins), and
    per group the list of its tops."""
    gt = ground_truth_map(blocks, base_pose, cfg.roi_x_m, cfg.roi_y_m, cfg.resolution_m)
    tops = [TopTruth.of(b) for b in blocks]
    group = top_groups(blocks)
    ii, jj = np.meshgrid(np.arange(gt.shape[0]), np.arange(gt.shape[1]), indexing="ij")
    xy = gt.cells_to_world(ii, jj)
    region = np.full(gt.shape, -1, np.int16)
    height = np.full(gt.shape, -np.inf)
    for k, t in enumerate(tops):
        inside = t.edge_distance(xy) >= 0
        z = t.z_at(xy)
        upd = inside & (z > height + 1e-9)
        region[upd] = group[k]
        height[upd] = z[upd]
    if not any(b.tilt != (0.0, 0.0) for b in blocks):  # same raster as the project's reference
        assert ((region >= 0) != (gt.region >= 0)).sum() <= max(region.shape)  # ties on an edge
    groups = [[tops[k] for k in range(len(blocks)) if group[k] == g] for g in range(max(group) + 1)]
    return region, np.where(region >= 0, height, np.nan), groups


def group_edge_distance(tops: list, xy: np.ndarray) -> np.ndarray:
    """Signed distance to the outline of a union of tops (exact inside, a bound outside)."""
    return np.max([t.edge_distance(xy) for t in tops], axis=0)


def visible_cells(region: np.ndarray, height: np.ndarray, gt_like: SteppableMap, frame, exact_depth: np.ndarray,
                  tol_m: float = 0.01) -> np.ndarray:
    """True-top cells whose centre the camera sees: in the image, in range, not occluded."""
    ii, jj = np.nonzero(region >= 0)
    xy = gt_like.cells_to_world(ii, jj)
    pts = np.column_stack([xy, height[ii, jj]])
    u, v, z = project(pts, frame.intrinsics, frame.camera_pose_world_true)
    k = frame.intrinsics
    ui, vi = np.round(u).astype(int), np.round(v).astype(int)
    inimg = (z > 0.25) & (ui >= 0) & (ui < k.width) & (vi >= 0) & (vi < k.height)
    seen = np.zeros(ii.size, bool)
    d = exact_depth[np.clip(vi, 0, k.height - 1), np.clip(ui, 0, k.width - 1)]
    seen[inimg] = d[inimg] >= z[inimg] - tol_m
    out = np.zeros(region.shape, bool)
    out[ii[seen], jj[seen]] = True
    return out


@dataclass
class Score:
    precision: float
    recall: float
    max_height_err_m: float
    outward_err_m: float  # largest distance of a steppable cell centre outside its own top
    missed_inner_cells: int  # visible cells >= tol inside their top (and the view) left unlabelled
    merged: list  # regions that span several tops
    split: list  # visible tops covered by several regions
    unmatched: list  # visible tops without a region
    n_map: int
    n_truth: int


def score(m: SteppableMap, blocks: list[Block], frame, exact_depth: np.ndarray, cfg: MappingConfig,
          tol_m: float, min_top_cells: int = 150) -> Score:
    region, height, tops = truth_map(blocks, frame.base_pose_world_true, cfg)
    ref = SteppableMap(cfg.resolution_m, frame.base_pose_world_true, cfg.roi_x_m[0], cfg.roi_y_m[0], region,
                       height.astype(np.float32), np.zeros(region.shape, np.float32))
    vis = visible_cells(region, height, ref, frame, exact_depth)
    assert m.shape == region.shape
    mr = m.region
    steppable = mr >= 0
    # match each map region to the top under most of its cells; it spans several tops when it holds
    # cells more than tol inside another top
    ii, jj = np.nonzero(steppable)
    xy = ref.cells_to_world(ii, jj)
    match: dict[int, int] = {}
    merged = []
    for rid in np.unique(mr[steppable]):
        under = region[mr == rid]
        under = under[under >= 0]
        if under.size == 0:
            match[int(rid)] = -1
            continue
        cnt = np.bincount(under)
        k = int(np.argmax(cnt))
        match[int(rid)] = k
        sel = mr[ii, jj] == rid
        others = [g for g in range(len(tops)) if g != k and cnt.size > g and cnt[g] > 0
                  and (group_edge_distance(tops[g], xy[sel]) > tol_m).sum() > 5]
        if others:
            merged.append((int(rid), [k, *others]))
    mapped_top = np.full(mr.shape, -1)
    for rid, k in match.items():
        mapped_top[mr == rid] = k
    tp = steppable & (mapped_top == region) & (region >= 0)
    precision = tp.sum() / max(steppable.sum(), 1)
    recall = (tp & vis).sum() / max(vis.sum(), 1)
    herr = np.abs(m.height[tp] - height[tp])
    # outward: every steppable cell centre within tol of its own top
    out_err = 0.0
    for rid, k in match.items():
        sel = mr[ii, jj] == rid
        if k < 0:
            out_err = max(out_err, 1.0)
            continue
        out_err = max(out_err, float(-group_edge_distance(tops[k], xy[sel]).min()))
    # inward: visible cells at least tol inside their top and inside the visible area must be on
    # their top's region
    r = max(int(math.ceil(tol_m / cfg.resolution_m - 1e-9)), 1)
    inner_vis = ndimage.binary_erosion(vis, iterations=r, border_value=1)
    ii2, jj2 = np.nonzero(inner_vis)
    xy2 = ref.cells_to_world(ii2, jj2)
    ed = np.array([group_edge_distance(tops[region[i, j]], p[None])[0] for i, j, p in zip(ii2, jj2, xy2, strict=True)]) \
        if ii2.size else np.zeros(0)
    need = ed >= tol_m
    missed = int((need & ~tp[ii2, jj2]).sum())
    # one region per visible top
    split, unmatched = [], []
    for k in range(len(tops)):
        nvis = int((vis & (region == k)).sum())
        if nvis < min_top_cells:
            continue
        rids = [rid for rid, kk in match.items() if kk == k and (mr == rid).sum() >= 20]
        if not rids:
            unmatched.append(k)
        elif len(rids) > 1:
            split.append((k, rids))
    return Score(float(precision), float(recall), float(herr.max()) if herr.size else 0.0, out_err, missed,
                 merged, split, unmatched, int(steppable.sum()), int(vis.sum()))
