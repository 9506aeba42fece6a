"""Terrain mapping: one depth frame -> `SteppableMap` (paper §IV, Fig. 3).

Rebuilt from each frame alone in the base frame at capture (no global map: drift does not accumulate
and a moved stone shows in the next frame). Stages, each timed in `SteppableMap.timings_ms`:

- points:  depth -> points in the gravity-aligned base (map) frame, cropped to the region of interest
           (1 m wide x 2 m ahead by default) plus a margin, and to a height window around the robot
           (drops the pit floor) [vision_pc.depth]
- segment: height grid at the map resolution (the voxel downsample), connected components with a
           height-continuity threshold, a plane per component (batched least squares, RANSAC for
           the pieces that hold two), rejection of steep / small / out-of-window planes
           [vision_pc.segmentation]
- labels:  every pixel whose point lies within the inlier band (a few noise sigmas) of the plane of
           the component under or next to it takes that plane
- raster:  the steppable grid. Each cell centre, lifted onto its candidate plane, is projected back
           into the image; the 4 pixels around it vote (bilinear), which places an edge half-way
           between the last pixel on the top and the first one off it, or - where that pixel sees
           the block's side face - where the face is (`_fold_scores`), less a safety margin. Why not
           simpler: labelling every cell that holds a top point put ~25 % of the edge cells outside
           the top (precision 0.95), dropping cells that hold two surfaces lost a row of cells per
           edge (recall < 0.9). Occluded or unseen cells stay unlabelled; cells 2 cells deep in a
           component are taken without projecting.
- map:     `SteppableMap.from_labels` (edge distance, region outlines).

Heights are the plane at the cell centre (world z); region normals are in the world frame.
Accuracy (tests/vision_pc/test_mapping.py, against `ground_truth_map` where the camera sees): noise-free
precision >= 0.99, recall >= 0.95, outlines within 1 cm, heights within 0.1 mm (1.5 mm on tops
tilted up to 15 deg); with the default noise model precision >= 0.985, recall >= 0.93, outlines
within 1.4 cm. Time: ~8.5 ms p50 per
320 x 288 frame of stepping stones on this 2-core machine (`stepstone bench mapping`), ~11 ms for
the full-width slabs of `flat` and `stairs` (more points and cells).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from robot.geometry import map_from_world
from robot.pinhole import Intrinsics
from vision_pc.depth import PointCloud, depth_to_points
from vision_pc.grid import SteppableMap
from vision_pc.segmentation import Plane, SegmentationConfig, height_grid, segment_planes


@dataclass(frozen=True)
class MappingConfig:
    """Terrain mapping settings (paper §IV: 1 m x 2 m region of interest, 1 cm grid)."""

    roi_x_m: tuple[float, float] = (0.0, 2.0)  # map-frame x range (ahead of the base) [m]
    roi_y_m: tuple[float, float] = (-0.5, 0.5)  # map-frame y range (left of the base) [m]
    resolution_m: float = 0.01  # 0.005 for the narrow path
    roi_margin_m: float = (
        0.03  # points this far outside the ROI still shape the planes at its border
    )
    min_depth_m: float = 0.25  # returns nearer / farther are ignored [m]
    max_depth_m: float = 5.0
    # plane heights kept, relative to the camera. The low end drops the pit floor (0.6 m below the
    # stones) down to a camera height of 0.60 m: walking, the camera is at 0.77-0.82 m, and at
    # -1.35 m the floor became a 0.5 m^2 "steppable" region once the camera dipped to 0.745 m
    height_window_m: tuple[float, float] = (-1.20, -0.20)
    # expected depth noise of the sensor (1 sigma along the ray: sigma_m + sigma_per_m * range);
    # 0 for exact depth. A pixel is on a plane within inlier_min_m + inlier_sigmas * sigma.
    sensor_sigma_m: float = 0.001
    sensor_sigma_per_m: float = 0.0015
    inlier_sigmas: float = 2.0
    inlier_min_m: float = 0.0015
    label_reach_m: float = (
        0.01  # cells this close to a component (its mixed edge cells) may take its plane
    )
    membership: float = 0.5  # bilinear share of pixels on a plane for a cell to take it
    edge_margin_m: float = 0.002  # outlines are drawn this much inside the estimated edge
    fold_edges: bool = True  # locate edges with a visible side face from that face's pixels
    fill_notch_passes: int = (
        2  # empty cells with >= 3 of 4 neighbours on one region join it (noise holes)
    )
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)

    def __post_init__(self) -> None:
        if not (self.resolution_m > 0 and math.isfinite(self.resolution_m)):
            raise ValueError("resolution_m must be > 0")
        if self.roi_x_m[1] <= self.roi_x_m[0] or self.roi_y_m[1] <= self.roi_y_m[0]:
            raise ValueError("empty region of interest")
        if self.height_window_m[1] <= self.height_window_m[0]:
            raise ValueError("empty height window")

    @classmethod
    def for_exact_depth(cls, **kw: object) -> MappingConfig:
        """Settings for noise-free depth (ground-truth renders, or depth in whole mm as on the bus):
        a tight plane inlier band (1.5 mm: side faces within it stretch an outline by 1.5 mm /
        tan(elevation), <= 3 mm here) and a 1.5 mm safety margin. Over 160 frames of the built-in
        courses (seeds 0-7) the worst precision / recall were 0.9895 / 0.964 (2 mm margin: recall
        0.953; 1 mm: precision 0.989)."""
        kw = {
            "sensor_sigma_m": 0.0,
            "sensor_sigma_per_m": 0.0,
            "inlier_min_m": 0.0015,
            "edge_margin_m": 0.0015,
            **kw,
        }
        return cls(**kw)  # type: ignore[arg-type]

    def grid_shape(self) -> tuple[int, int]:
        """(ny, nx) of the map."""
        r = self.resolution_m
        return (
            round((self.roi_y_m[1] - self.roi_y_m[0]) / r),
            round((self.roi_x_m[1] - self.roi_x_m[0]) / r),
        )


def _validate(
    depth: object, intrinsics: object, T_world_cam: object, base_pose: object
) -> tuple[str | None, tuple]:
    try:
        d = np.asarray(depth)
        if d.dtype.kind not in "fiu":
            return "depth is not a numeric array", ()
        d = d.astype(np.float32, copy=False)
    except (TypeError, ValueError):
        return "depth is not a numeric array", ()
    if not isinstance(intrinsics, Intrinsics):  # e.g. the bus record: same fields
        try:
            intrinsics = Intrinsics(
                int(intrinsics.width),
                int(intrinsics.height),
                float(intrinsics.fx),  # type: ignore[attr-defined]
                float(intrinsics.fy),
                float(intrinsics.cx),
                float(intrinsics.cy),
            )  # type: ignore[attr-defined]
        except (AttributeError, TypeError, ValueError):
            return "bad intrinsics", ()
    if not intrinsics.is_sane():
        return "bad intrinsics", ()
    if d.ndim != 2 or d.shape != intrinsics.shape:
        return f"depth shape {d.shape} does not match the intrinsics {intrinsics.shape}", ()
    try:
        T = np.asarray(T_world_cam, dtype=float)
        b = np.asarray(base_pose, dtype=float)
    except (TypeError, ValueError):
        return "camera or base pose is not numeric", ()
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return "camera pose is not a finite 4x4 matrix", ()
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-3:
        return "camera pose rotation is not orthonormal", ()
    if b.shape != (3,) or not np.isfinite(b).all():
        return "base pose is not a finite (x, y, yaw)", ()
    if not (np.isfinite(d) & (d > 0)).any():
        return "depth frame has no valid pixel", ()
    return None, (d, intrinsics, T, b)


def build_map(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    camera_pose_world: np.ndarray,
    base_pose_world: Sequence[float],
    cfg: MappingConfig | None = None,
    frame_seq: int = -1,
    stamp_ns: int = 0,
) -> SteppableMap:
    """Depth frame -> steppable map in the base frame at capture (paper §IV).

    depth: (H, W) planar depth [m], 0 / NaN = no return. camera_pose_world: 4x4 optical frame
    (x right, y down, z forward) in the gravity-aligned world, e.g. from VIO. base_pose_world:
    (x, y, yaw) of the base at capture: the map frame. Bad input gives `SteppableMap.empty(reason)`.
    """
    cfg = cfg or MappingConfig()
    t0 = time.perf_counter()
    res = cfg.resolution_m

    def empty(reason: str) -> SteppableMap:
        pose = (
            tuple(float(v) for v in np.ravel(base_pose_world)[:3])
            if np.size(base_pose_world) == 3
            else (0.0, 0.0, 0.0)
        )
        if not all(math.isfinite(v) for v in pose):
            pose = (0.0, 0.0, 0.0)
        m = SteppableMap.empty(reason, res, pose, frame_seq, stamp_ns)
        m.timings_ms["total"] = (time.perf_counter() - t0) * 1e3
        return m

    reason, parsed = _validate(depth, intrinsics, camera_pose_world, base_pose_world)
    if reason:
        return empty(reason)
    d, intrinsics, T_world_cam, base = parsed
    timings: dict[str, float] = {}

    # ---- points: depth -> map frame, crop --------------------------------------------------------
    T_map_cam = map_from_world(base) @ T_world_cam
    cam_z = float(T_world_cam[2, 3])
    z_lo, z_hi = cam_z + cfg.height_window_m[0], cam_z + cfg.height_window_m[1]
    mc = int(math.ceil(cfg.roi_margin_m / res - 1e-9))
    ny0, nx0 = cfg.grid_shape()
    nx, ny = nx0 + 2 * mc, ny0 + 2 * mc
    gx0 = cfg.roi_x_m[0] - mc * res
    gy0 = cfg.roi_y_m[0] - mc * res
    # no margin below the window: the window is what drops the pit floor (a 5 cm margin kept the
    # floor 0.6 m down whenever the camera was below 0.80 m, as it is when walking)
    box = (gx0, gx0 + nx * res, gy0, gy0 + ny * res, z_lo, z_hi + 0.05)
    pc = depth_to_points(d, intrinsics, T_map_cam, cfg.min_depth_m, cfg.max_depth_m, box)
    t1 = time.perf_counter()
    timings["points"] = (t1 - t0) * 1e3
    if len(pc) < 3:
        return empty("no points in the region of interest")
    px, py, pz = pc.pts

    # ---- segment: height grid, components, planes -------------------------------------------------
    sg = cfg.segmentation
    grid = height_grid(px, py, pz, gx0, gy0, nx, ny, res, sg.top_band_m, sg.overhang_gap_m)
    planes, plane_lab = segment_planes(grid, cfg.segmentation, (z_lo, z_hi))
    t2 = time.perf_counter()
    timings["segment"] = (t2 - t1) * 1e3
    if not planes:
        return _timed(empty("no traversable plane in the region of interest"), timings, t0)

    # ---- labels: pixels on the plane of the component under them -------------------------------
    # a pixel may take the plane of a component within label_reach_m of its cell (its mixed edge
    # cells), one cell further where the rays are sparser than the cells (far ahead): there the
    # first pixel on a top can lie beyond an empty cell
    reach = max(int(round(cfg.label_reach_m / res)), 1)
    near = ndimage.grey_dilation(plane_lab, size=(2 * reach + 1, 2 * reach + 1))
    near = np.where(plane_lab >= 0, plane_lab, near)
    far = ndimage.grey_dilation(plane_lab, size=(2 * reach + 3, 2 * reach + 3))
    far = np.where(near >= 0, near, far)
    # pixels in cells 3 cells deep inside a component are never looked at (its cells 2 deep are
    # taken without projecting, the pixel footprint is < 2 cells): not labelled (flat: -70 % work)
    deep = (ndimage.grey_erosion(plane_lab, size=(7, 7)) == plane_lab) & (
        ndimage.grey_dilation(plane_lab, size=(7, 7)) == plane_lab
    )
    cell = np.maximum(grid.cell_of_point, 0)
    todo = np.flatnonzero(~deep.ravel()[cell])
    cell = cell[todo]
    qx, qy, qz, qd = px[todo], py[todo], pz[todo], pc.depth[todo]
    cam = T_map_cam[:3, 3].astype(np.float32)
    dz = cam[2] - qz
    fmean = math.sqrt(intrinsics.fx * intrinsics.fy)
    sparse = qd * qd > res * fmean * np.abs(dz)  # ray spacing on the ground > a cell
    cand = np.where(sparse, far.ravel()[cell], near.ravel()[cell])
    A = np.array([pl.a for pl in planes] + [0.0], np.float32)
    B = np.array([pl.b for pl in planes] + [0.0], np.float32)
    C = np.array([pl.c for pl in planes] + [0.0], np.float32)
    resid = qz - (A[cand] * qx + B[cand] * qy + C[cand])
    if cfg.sensor_sigma_m or cfg.sensor_sigma_per_m:
        # range noise seen vertically: sigma(range) * |sin(elevation of the ray)|
        rng_m = np.sqrt((qx - cam[0]) ** 2 + (qy - cam[1]) ** 2 + dz * dz)
        tau = cfg.inlier_min_m + cfg.inlier_sigmas * (
            cfg.sensor_sigma_m + cfg.sensor_sigma_per_m * rng_m
        ) * (np.abs(dz) / rng_m)
    else:
        tau = np.float32(cfg.inlier_min_m)
    on = (cand >= 0) & (np.abs(resid) <= tau)
    W = intrinsics.width
    pixlab = np.full(W * intrinsics.height, -1, np.int16)
    pixlab[pc.pixel[todo[on]]] = cand[on]
    if cfg.fill_notch_passes:
        # within the rows and columns that hold points of the region of interest
        lab2 = pixlab.reshape(intrinsics.height, W)
        r0, r1 = int(pc.pixel[0]) // W, int(pc.pixel[-1]) // W + 1
        cols = pc.pixel % W
        c0, c1 = int(cols.min()), int(cols.max()) + 1
        lab2[r0:r1, c0:c1] = _fill_label_notches(lab2[r0:r1, c0:c1])
    t3 = time.perf_counter()
    timings["labels"] = (t3 - t2) * 1e3

    # ---- raster: back-project cell centres, bilinear membership ---------------------------------
    region, height = _rasterise(
        planes, plane_lab, near, far, pixlab, pc, intrinsics, T_map_cam, gx0, gy0, res, cfg
    )
    region, height = _despeckle(region, height)
    if cfg.fill_notch_passes:
        region, height = _fill_notches(region, height, planes, gx0, gy0, res, cfg.fill_notch_passes)
    region = region[mc : mc + ny0, mc : mc + nx0]
    height = height[mc : mc + ny0, mc : mc + nx0]
    # keep regions large enough to stand on a part of, renumbered 0..n-1
    min_cells = max(int(math.ceil(cfg.segmentation.min_area_m2 / res**2)), 1)
    counts = np.bincount(region[region >= 0].ravel(), minlength=len(planes))
    keep_ids = np.flatnonzero(counts >= min_cells)
    remap = np.full(len(planes) + 1, -1, np.int16)
    remap[keep_ids] = np.arange(keep_ids.size, dtype=np.int16)
    region = remap[region]
    t4 = time.perf_counter()
    timings["raster"] = (t4 - t3) * 1e3
    if keep_ids.size == 0:
        return _timed(empty("no traversable plane in the region of interest"), timings, t0)

    # ---- map: edge distances, outlines -----------------------------------------------------------
    c, s = math.cos(base[2]), math.sin(base[2])
    normals = {}
    for new, old in enumerate(keep_ids):
        nx_, ny_, nz_ = planes[old].normal
        normals[new] = (c * nx_ - s * ny_, s * nx_ + c * ny_, nz_)
    m = SteppableMap.from_labels(
        region,
        height,
        res,
        tuple(float(v) for v in base),
        cfg.roi_x_m[0],
        cfg.roi_y_m[0],
        normals=normals,
        frame_seq=frame_seq,
        stamp_ns=stamp_ns,
    )
    t5 = time.perf_counter()
    timings["map"] = (t5 - t4) * 1e3
    timings["total"] = (t5 - t0) * 1e3
    m.timings_ms = timings
    return m


def _timed(m: SteppableMap, timings: dict[str, float], t0: float) -> SteppableMap:
    timings["total"] = (time.perf_counter() - t0) * 1e3
    m.timings_ms = timings
    return m


def _rasterise(
    planes: list[Plane],
    comp: np.ndarray,
    near: np.ndarray,
    far: np.ndarray,
    pixlab: np.ndarray,
    pc: PointCloud,
    k: Intrinsics,
    T_map_cam: np.ndarray,
    gx0: float,
    gy0: float,
    res: float,
    cfg: MappingConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells take the plane whose pixels they project onto (see the module docstring).

    Each of the 4 pixels around a cell centre's projection scores +1 if it lies on the plane and -1
    if not; the bilinear score must reach 2 * membership - 1 (a 50 % share puts the edge half-way
    between pixels). `fold_edges`: see `_fold_scores`. A cell is tried for one plane only: that of
    its component, else of the component next to it (`near`, `far`), so all planes go in one batch.
    """
    ny, nx = near.shape
    region = np.full((ny, nx), -1, np.int16)
    height = np.full((ny, nx), np.nan, np.float32)
    A = np.array([p.a for p in planes])
    B = np.array([p.b for p in planes])
    C = np.array([p.c for p in planes])
    # cells 2 cells deep inside a component are surrounded by points of its plane: theirs without
    # projecting (the pixel footprint is < 2 cells everywhere in the ROI); ~80 % of a large slab
    core = (
        (ndimage.grey_erosion(comp, size=(5, 5)) == comp)
        & (ndimage.grey_dilation(comp, size=(5, 5)) == comp)
        & (comp >= 0)
    )
    ci, cj = np.nonzero(core)
    kc = comp[ci, cj]
    region[ci, cj] = kc
    height[ci, cj] = A[kc] * (gx0 + (cj + 0.5) * res) + B[kc] * (gy0 + (ci + 0.5) * res) + C[kc]
    ii, jj = np.nonzero((far >= 0) & ~core)
    if not ii.size:
        return region, height
    pid = far[ii, jj]
    nb = near[ii, jj] >= 0
    W, H = k.width, k.height
    T_cam_map = np.linalg.inv(T_map_cam)
    R, t, o = T_cam_map[:3, :3], T_cam_map[:3, 3], T_map_cam[:3, 3]
    pa, pb, pcc = A[pid], B[pid], C[pid]
    X = gx0 + (jj + 0.5) * res
    Y = gy0 + (ii + 0.5) * res
    Z = pa * X + pb * Y + pcc
    cx = R[0, 0] * X + R[0, 1] * Y + R[0, 2] * Z + t[0]
    cy = R[1, 0] * X + R[1, 1] * Y + R[1, 2] * Z + t[1]
    cz = R[2, 0] * X + R[2, 1] * Y + R[2, 2] * Z + t[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * cx / cz + k.cx
        v = k.fy * cy / cz + k.cy
        # cells next to the component, one cell further where rays are sparser than cells
        sparse = cz * cz > res * math.sqrt(k.fx * k.fy) * np.abs(o[2] - Z)
    # cells seen by a pixel: within half a pixel of the image's outer pixel centres (clamped there)
    sel = np.flatnonzero(
        (cz > 0) & (u >= -0.5) & (u <= W - 0.5) & (v >= -0.5) & (v <= H - 0.5) & (nb | sparse)
    )
    if not sel.size:
        return region, height
    ii, jj, cz, Z, pid = ii[sel], jj[sel], cz[sel], Z[sel], pid[sel]
    u, v = np.clip(u[sel], 0.0, W - 1.0), np.clip(v[sel], 0.0, H - 1.0)
    u0 = np.minimum(u.astype(np.int64), W - 2)  # u, v >= 0: truncation is floor
    v0 = np.minimum(v.astype(np.int64), H - 2)
    fu, fv = u - u0, v - v0
    q0 = v0 * W + u0
    q = (q0, q0 + 1, q0 + W, q0 + W + 1)
    lab = [pixlab[qq] for qq in q]
    sc = [np.where(lb == pid, 1.0, -1.0) for lb in lab]
    if cfg.fold_edges:
        mixed = np.flatnonzero(~((lab[0] == lab[1]) & (lab[1] == lab[2]) & (lab[2] == lab[3])))
        if mixed.size:
            _fold_scores(mixed, q, lab, sc, pid, A, B, C, pc, o)
    w = ((1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv)
    score = sc[0] * w[0] + sc[1] * w[1] + sc[2] * w[2] + sc[3] * w[3]
    # safety margin: the score must still reach the threshold edge_margin_m closer to the edge
    # (first order: |grad score| [1/px] times the margin in pixels at this depth)
    gu = (1 - fv) * (sc[1] - sc[0]) + fv * (sc[3] - sc[2])
    gv = (1 - fu) * (sc[2] - sc[0]) + fu * (sc[3] - sc[1])
    margin_px = cfg.edge_margin_m * max(k.fx, k.fy) / cz
    take = score - margin_px * np.sqrt(gu * gu + gv * gv) >= 2.0 * cfg.membership - 1.0
    region[ii[take], jj[take]] = pid[take]
    height[ii[take], jj[take]] = Z[take]
    return region, height


_PARTNERS = (2, 3, 0, 1)  # the vertical (image column) neighbour of each quad corner


def _fold_scores(
    mixed: np.ndarray,
    q: tuple,
    lab: list,
    sc: list,
    pid: np.ndarray,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    pc: PointCloud,
    o: np.ndarray,
) -> None:
    """Sub-pixel edges where the pixel off the plane sees a side face or a riser (fold edges).

    For a corner pixel j off every plane below or above a corner pixel i on the cell's plane (its
    neighbour in the image column, i.e. along the viewing direction): j's ray crosses the plane at
    C_j = p_j - (e_j / D_j) m_j (e_j height of its point above the plane, m_j its ray per unit depth,
    D_j = m_z - a m_x - b m_y). If p_j (on the face, which stands at the edge) projects onto the
    segment p_i -> C_j at a fraction f in [0, 1], the edge is there, and j scores -(1 - f) / f so that
    the bilinear score crosses zero at f. A ray that does not meet a face near the edge (the pit, a
    lower stone beyond a gap: f > 1) keeps -1 (edge half-way). Only pairs along the image column:
    there the face is seen roughly head-on; for a side face seen obliquely (pairs along a row) the
    crossing moves along the face, not across it, and the estimate was worse than half-way
    (lateral false positives 51 -> 88 on six stepping-stone frames). Modifies `sc` in place.
    """
    for c in range(4):
        sel = mixed[lab[c][mixed] == -1]  # off every plane: a side face, a riser, the pit
        if not sel.size:
            continue
        vp = _PARTNERS[c]
        sel = sel[lab[vp][sel] == pid[sel]]
        if not sel.size:
            continue
        part = q[vp][sel]
        k = pid[sel]
        a, b, cc = A[k], B[k], C[k]
        jx, jy, jz = pc.points_of(q[c][sel])
        ix, iy, _ = pc.points_of(part)
        mx, my, mz = (
            jx - o[0],
            jy - o[1],
            jz - o[2],
        )  # ray direction (any scale: e/D m is invariant)
        e = jz - (a * jx + b * jy + cc)
        D = mz - a * mx - b * my
        with np.errstate(divide="ignore", invalid="ignore"):
            t = e / D
            sx, sy = jx - t * mx - ix, jy - t * my - iy  # segment p_i -> C_j
            f = ((jx - ix) * sx + (jy - iy) * sy) / (sx * sx + sy * sy)
            fold = (f >= 0.0) & (f <= 1.0)
            sc[c][sel] = np.where(fold, np.maximum(-(1.0 - f) / np.maximum(f, 1e-9), -8.0), -1.0)


def _despeckle(region: np.ndarray, height: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop cells none of whose 4 neighbours is of their region (lone cells a few flying or noisy
    pixels on a plane's height leave in a gap, seen up to 4 cm from their stone)."""
    p = np.pad(region, 1, constant_values=-1)
    alone = (
        (region >= 0)
        & (p[:-2, 1:-1] != region)
        & (p[2:, 1:-1] != region)
        & (p[1:-1, :-2] != region)
        & (p[1:-1, 2:] != region)
    )
    region[alone] = -1
    height[alone] = np.nan
    return region, height


def _fill_label_notches(lab: np.ndarray) -> np.ndarray:
    """One pass of 3-of-4-neighbours hole filling on a label image (-1 = none).

    A pixel without a plane (a dropout, a noise outlier beyond the inlier band) whose 4-neighbours
    hold one plane at least 3 times takes it; a pixel outside a straight or convex edge has at most
    2 such neighbours, so outlines do not grow. Without it a dropout at 2 m costs a 2 x 2 hole.
    """
    p = np.pad(lab, 1, constant_values=-1)
    up, down, left, right = p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:]
    out = lab.copy()
    for a, others in ((up, (down, left, right)), (down, (up, left, right))):
        cnt = sum((b == a).astype(np.int8) for b in others)
        np.copyto(out, a, where=(out < 0) & (a >= 0) & (cnt >= 2))
    return out


def _fill_notches(
    region: np.ndarray,
    height: np.ndarray,
    planes: list[Plane],
    gx0: float,
    gy0: float,
    res: float,
    passes: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Give an empty cell to the region that holds at least 3 of its 4 neighbours, `passes` times.

    Fills the holes and notches that noisy or dropped pixels leave; never grows a straight or
    convex outline (a cell outside such an edge has at most 2 neighbours inside).
    """
    A = (
        np.array([p.a for p in planes]),
        np.array([p.b for p in planes]),
        np.array([p.c for p in planes]),
    )
    for _ in range(passes):
        p = np.pad(region, 1, constant_values=-1)
        nb = (p[:-2, 1:-1], p[2:, 1:-1], p[1:-1, :-2], p[1:-1, 2:])
        fill = np.full(region.shape, -1, np.int16)
        for a in nb[:2]:  # a label held by >= 3 of 4 neighbours is held by the first or second one
            cnt = sum((b == a).astype(np.int8) for b in nb)
            np.copyto(fill, a, where=(cnt >= 3) & (a >= 0) & (fill < 0))
        new = (region < 0) & (fill >= 0)
        if not new.any():
            break
        ii, jj = np.nonzero(new)
        r = fill[ii, jj]
        region[ii, jj] = r
        height[ii, jj] = (
            A[0][r] * (gx0 + (jj + 0.5) * res) + A[1][r] * (gy0 + (ii + 0.5) * res) + A[2][r]
        )
    return region, height


def map_from_frame(frame: object, cfg: MappingConfig | None = None) -> SteppableMap:
    """`build_map` for a `sim.camera.DepthImage`-like frame (depth, intrinsics, camera_pose_world,
    base_pose_world, seq, stamp_ns), using the VIO poses it carries."""
    return build_map(
        frame.depth,
        frame.intrinsics,
        frame.camera_pose_world,
        frame.base_pose_world,  # type: ignore[attr-defined]
        cfg,
        frame_seq=getattr(frame, "seq", -1),
        stamp_ns=getattr(frame, "stamp_ns", 0),
    )
