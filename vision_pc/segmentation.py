"""Multi-plane segmentation of a gravity-aligned point cloud (paper §IV, Fig. 3 middle).

The paper segments "the major planes" with RANSAC. Plain sequential RANSAC over the whole cloud
merges stones a few cm apart in height into one tilted plane and costs ~46 ms per frame here
(NOTES.md), so this stage segments on a height grid first and fits planes per piece:

1. `height_grid`: bin the points into map cells at the map resolution (this is the voxel
   downsample): per cell count, mean x/y/z, z range. A cell whose z range exceeds `max_cell_range_m`
   holds two surfaces (a stone's top and its side face, a riser) and is not used for growing.
2. `fill_gaps`: far from the camera the pixel footprint along the ground exceeds a cell (1.7 cm at
   2 m ahead), leaving empty cells inside a surface; runs of at most `fill_gap_m` of empty cells
   between two cells of consistent height are bridged. A real gap between stones leaves a longer run
   (or side-face points of the next stone), so it is not bridged.
3. `label_components`: connected components over 4-neighbours whose heights differ by at most
   `max_step_m`. This separates non-touching stones (empty or mixed cells between them) and steps of
   a few cm (the height jump). Implemented as one `ndimage.label` on a lattice of twice the
   resolution whose odd sites are the edges that pass (0.2 ms for 100 x 200 cells).
4. `fit_plane`: per component a RANSAC plane on the cell means, refined by least squares on its
   inliers. Vectorised numpy RANSAC (all hypotheses scored in one matrix product) takes ~0.1 ms per
   component; open3d `segment_plane` on the same small sets took ~0.4 ms each, mostly converting
   arrays, so open3d is not used. A component whose best plane explains less than
   `min_inlier_fraction` of it is split: the outliers are segmented again (two planes that touch
   with no height jump, e.g. a tilted stone against a flat one).
5. Planes tilted more than `max_tilt_deg` from the floor's normal (walls, block sides, steep ramps),
   smaller than `min_area_m2`, or outside the height window are rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class SegmentationConfig:
    max_cell_range_m: float = 0.012  # z range in one cell above which the cell holds two surfaces [m]
    max_step_m: float = 0.012  # height difference between neighbour cells of one surface [m]
    fill_gap_m: float = 0.015  # longest run of empty cells bridged inside a surface [m]
    max_tilt_deg: float = 20.0  # planes steeper than this from horizontal are not terrain [deg]
    min_area_m2: float = 0.002  # smaller pieces are noise, not footholds [m^2]
    plane_tol_m: float = 0.006  # cell-mean distance to its plane to count as an inlier [m]
    min_inlier_fraction: float = 0.9  # below this a component is split into more planes
    max_planes_per_component: int = 3
    ransac_hypotheses: int = 32
    ransac_max_cells: int = 800  # cells scored per hypothesis (a random subset of larger pieces)
    seed: int = 0


@dataclass
class HeightGrid:
    """Per-cell statistics of the points binned at `resolution_m` (rows y, columns x, map frame)."""

    x_min_m: float
    y_min_m: float
    resolution_m: float
    count: np.ndarray  # (ny, nx) int64 points per cell
    z: np.ndarray  # (ny, nx) float64 mean height (NaN where empty)
    x: np.ndarray  # (ny, nx) float64 mean x of the points (NaN where empty)
    y: np.ndarray
    z_range: np.ndarray  # (ny, nx) float32 max - min height (0 where empty)
    cell_of_point: np.ndarray  # (N,) int64 flat cell index of each input point, -1 outside

    @property
    def shape(self) -> tuple[int, int]:
        return self.count.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class Plane:
    """z = a*x + b*y + c in the map frame, fitted to one component."""

    id: int
    a: float
    b: float
    c: float
    n_cells: int
    rms_m: float

    @property
    def normal(self) -> tuple[float, float, float]:
        n = math.sqrt(self.a * self.a + self.b * self.b + 1.0)
        return (-self.a / n, -self.b / n, 1.0 / n)

    @property
    def tilt_rad(self) -> float:
        return math.atan(math.hypot(self.a, self.b))

    def z_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a * x + self.b * y + self.c


def height_grid(xyz: np.ndarray, x_min_m: float, y_min_m: float, nx: int, ny: int,
                resolution_m: float) -> HeightGrid:
    """Bin map-frame points into an (ny, nx) grid; points outside get cell -1."""
    ix = np.floor((xyz[:, 0] - x_min_m) * (1.0 / resolution_m)).astype(np.int64)
    iy = np.floor((xyz[:, 1] - y_min_m) * (1.0 / resolution_m)).astype(np.int64)
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    cell = np.where(inside, iy * nx + ix, -1)
    c = cell[inside]
    p = xyz[inside]
    ncell = nx * ny
    cnt = np.bincount(c, minlength=ncell)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / cnt
        zm = np.bincount(c, weights=p[:, 2], minlength=ncell) * inv
        xm = np.bincount(c, weights=p[:, 0], minlength=ncell) * inv
        ym = np.bincount(c, weights=p[:, 1], minlength=ncell) * inv
    zmax = np.full(ncell, -np.inf, np.float32)
    zmin = np.full(ncell, np.inf, np.float32)
    np.maximum.at(zmax, c, p[:, 2])
    np.minimum.at(zmin, c, p[:, 2])
    rng = np.where(cnt > 0, zmax - zmin, 0.0).astype(np.float32)
    shp = (ny, nx)
    return HeightGrid(x_min_m, y_min_m, resolution_m, cnt.reshape(shp), zm.reshape(shp),
                      xm.reshape(shp), ym.reshape(shp), rng.reshape(shp), cell)


def _fill_runs(z: np.ndarray, ok: np.ndarray, max_run: int, max_step_m: float) -> np.ndarray:
    """Heights for empty cells between two `ok` cells of one row at most `max_run` apart (NaN else)."""
    ny, nx = z.shape
    idx = np.broadcast_to(np.arange(nx), (ny, nx))
    prev = np.maximum.accumulate(np.where(ok, idx, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(ok, idx, nx)[:, ::-1], axis=1)[:, ::-1]
    run = nxt - prev - 1  # empty cells between the two ok cells
    cand = ~ok & (prev >= 0) & (nxt < nx) & (run <= max_run)
    out = np.full(z.shape, np.nan)
    if not cand.any():
        return out
    r, col = np.nonzero(cand)
    zp, zn = z[r, prev[r, col]], z[r, nxt[r, col]]
    span = (nxt[r, col] - prev[r, col]).astype(float)
    good = np.abs(zn - zp) <= max_step_m  # the two ends must be neighbours of one surface already
    w = (col - prev[r, col]) / span
    out[r[good], col[good]] = (zp + w * (zn - zp))[good]
    return out


def fill_gaps(z: np.ndarray, ok: np.ndarray, max_run: int, max_step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Bridge short runs of empty cells along x and y; returns (z, ok) with the filled cells added."""
    if max_run <= 0:
        return z, ok
    fx = _fill_runs(z, ok, max_run, max_step_m)
    fy = _fill_runs(z.T, ok.T, max_run, max_step_m).T
    fill = np.where(np.isnan(fx), fy, fx)
    new = ~ok & ~np.isnan(fill)
    return np.where(new, fill, z), ok | new


def label_components(z: np.ndarray, ok: np.ndarray, max_step_m: float) -> tuple[np.ndarray, int]:
    """4-connected components of `ok` cells, neighbours joined when |dz| <= max_step_m.

    Returns (labels (ny, nx) int32, 0 = none, 1..n) and n.
    """
    ny, nx = z.shape
    lat = np.zeros((2 * ny - 1, 2 * nx - 1), bool)
    lat[::2, ::2] = ok
    with np.errstate(invalid="ignore"):
        lat[::2, 1::2] = ok[:, :-1] & ok[:, 1:] & (np.abs(z[:, 1:] - z[:, :-1]) <= max_step_m)
        lat[1::2, ::2] = ok[:-1, :] & ok[1:, :] & (np.abs(z[1:, :] - z[:-1, :]) <= max_step_m)
    lab, n = ndimage.label(lat)
    return lab[::2, ::2].astype(np.int32), int(n)


def _lsq_plane(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    """Weighted least squares z = a x + b y + c, centred for conditioning; None if degenerate."""
    sw = w.sum()
    if sw <= 0:
        return None
    mx, my, mz = (w @ x) / sw, (w @ y) / sw, (w @ z) / sw
    dx, dy, dz = x - mx, y - my, z - mz
    A = np.array([[w @ (dx * dx), w @ (dx * dy)], [w @ (dx * dy), w @ (dy * dy)]])
    rhs = np.array([w @ (dx * dz), w @ (dy * dz)])
    if np.linalg.det(A) <= 1e-12 * max(A[0, 0] * A[1, 1], 1e-30):
        return None
    a, b = np.linalg.solve(A, rhs)
    return np.array([a, b, mz - a * mx - b * my])


def fit_plane(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray, cfg: SegmentationConfig,
              rng: np.random.Generator) -> tuple[np.ndarray | None, np.ndarray]:
    """RANSAC plane (vectorised) + least-squares refinement. Returns ((a, b, c) or None, inlier mask)."""
    n = x.size
    none = np.zeros(n, bool)
    if n < 3:
        return None, none
    sub = np.arange(n) if n <= cfg.ransac_max_cells else rng.choice(n, cfg.ransac_max_cells, replace=False)
    P = np.stack([x[sub], y[sub], z[sub]], axis=1)
    K = cfg.ransac_hypotheses
    tri = rng.integers(0, sub.size, (K, 3))
    p0, p1, p2 = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    nrm = np.cross(p1 - p0, p2 - p0)
    ln = np.linalg.norm(nrm, axis=1)
    good = ln > 1e-12
    if not good.any():
        return None, none
    nrm = nrm[good] / ln[good, None]
    off = -(nrm * p0[good]).sum(axis=1)
    score = ((np.abs(P @ nrm.T + off) <= cfg.plane_tol_m) * w[sub, None]).sum(axis=0)
    best = int(np.argmax(score))
    nb, ob = nrm[best], off[best]
    inl = np.abs(x * nb[0] + y * nb[1] + z * nb[2] + ob) <= cfg.plane_tol_m
    coef = None
    for _ in range(2):  # refine on the inliers, then re-select the inliers of the refined plane
        if inl.sum() < 3:
            return None, none
        c = _lsq_plane(x[inl], y[inl], z[inl], w[inl])
        if c is None:
            return None, none
        coef = c
        inl = np.abs(z - (coef[0] * x + coef[1] * y + coef[2])) <= cfg.plane_tol_m
    return coef, inl


def _batched_lsq(lab: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray, n: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares planes z = a x + b y + c of all labels 1..n at once (bincounts).

    Returns a, b, c (n + 1,) (NaN for degenerate labels) and the weight sum per label.
    """
    def s(v: np.ndarray | None) -> np.ndarray:
        return np.bincount(lab, weights=w if v is None else w * v, minlength=n + 1)

    sw = s(None)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my, mz = s(x) / sw, s(y) / sw, s(z) / sw
        cxx = s(x * x) / sw - mx * mx
        cxy = s(x * y) / sw - mx * my
        cyy = s(y * y) / sw - my * my
        cxz = s(x * z) / sw - mx * mz
        cyz = s(y * z) / sw - my * mz
        det = cxx * cyy - cxy * cxy
        bad = ~(det > 1e-12 * np.maximum(cxx * cyy, 1e-30))
        a = (cxz * cyy - cyz * cxy) / det
        b = (cyz * cxx - cxz * cxy) / det
        c = mz - a * mx - b * my
    a[bad] = np.nan
    return a, b, c, sw


def segment_planes(grid: HeightGrid, cfg: SegmentationConfig, z_window: tuple[float, float]
                   ) -> tuple[list[Plane], np.ndarray]:
    """Traversable planes of a height grid and the label grid of their cells (-1 = none).

    `z_window` (low, high) [m, map/world z]: planes whose mean height lies outside are rejected.
    All components are fitted at once by weighted least squares, trimmed to the cells within
    `plane_tol_m` and refitted (3 bincount passes, ~0.3 ms for a frame of stepping stones; the
    per-component RANSAC loop took 2.5 ms there). A component whose trimmed fit still leaves more
    than 1 - `min_inlier_fraction` of it out holds more than one plane: it goes to RANSAC
    (`fit_plane`) and is split.
    """
    res = grid.resolution_m
    has = grid.count > 0
    ok = has & (grid.z_range <= cfg.max_cell_range_m)
    z = np.where(ok, grid.z, np.nan)
    z, ok = fill_gaps(z, ok, int(math.floor(cfg.fill_gap_m / res + 1e-9)), cfg.max_step_m)
    lab, n = label_components(z, ok, cfg.max_step_m)
    min_cells = max(int(math.ceil(cfg.min_area_m2 / res**2)), 3)
    out = np.full(grid.shape, -1, np.int32)
    planes: list[Plane] = []
    if n == 0:
        return planes, out
    ny, nx = grid.shape
    # plane coordinates of every cell: its points' centroid, or its centre where it has none
    xs = np.where(has, grid.x, grid.x_min_m + (np.arange(nx) + 0.5) * res)
    ys = np.where(has, grid.y, (grid.y_min_m + (np.arange(ny) + 0.5) * res)[:, None])
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    big = sizes >= min_cells
    big[0] = False
    fit = has & big[lab]  # fit on cells with points (filled cells carry interpolated heights)
    L = lab[fit]
    x, y, zz = xs[fit], ys[fit], grid.z[fit]
    w = np.sqrt(grid.count[fit].astype(float))  # diminishing weight of dense cells
    a, b, c, _ = _batched_lsq(L, x, y, zz, w, n)
    inl = np.zeros(L.size, bool)
    for _ in range(2):  # trim to the cells near the plane, refit
        with np.errstate(invalid="ignore"):
            inl = np.abs(zz - (a[L] * x + b[L] * y + c[L])) <= cfg.plane_tol_m
        a, b, c, _ = _batched_lsq(L[inl], x[inl], y[inl], zz[inl], w[inl], n)
    with np.errstate(invalid="ignore"):
        inl = np.abs(zz - (a[L] * x + b[L] * y + c[L])) <= cfg.plane_tol_m
        frac = np.bincount(L, weights=w * inl, minlength=n + 1) / np.bincount(L, weights=w, minlength=n + 1)
    rms = np.sqrt(np.bincount(L[inl], weights=(zz - (a[L] * x + b[L] * y + c[L]))[inl] ** 2, minlength=n + 1)
                  / np.maximum(np.bincount(L[inl], minlength=n + 1), 1))
    pieces: list[tuple[tuple[slice, slice], np.ndarray, float, float, float, float]] = []
    rng = np.random.default_rng(cfg.seed)
    boxes = ndimage.find_objects(lab)
    for k in np.flatnonzero(big):
        if not np.isfinite(a[k]):
            continue
        sl = boxes[k - 1]
        if frac[k] >= cfg.min_inlier_fraction:
            pieces.append((sl, lab[sl] == k, float(a[k]), float(b[k]), float(c[k]), float(rms[k])))
        else:
            pieces.extend(_split(lab[sl] == k, sl, has, xs, ys, grid, cfg, rng, min_cells))
    tan_max = math.tan(math.radians(cfg.max_tilt_deg))
    for sl, m, pa, pb, pc, prms in pieces:
        if math.hypot(pa, pb) > tan_max:
            continue
        # the plane's cells: those of the piece within plane_tol of it (drops mixed cells and
        # flying pixels that joined the piece through small steps)
        with np.errstate(invalid="ignore"):
            m = m & (np.abs(z[sl] - (pa * xs[sl] + pb * ys[sl] + pc)) <= cfg.plane_tol_m)
        cells = int(m.sum())
        if cells < min_cells:
            continue
        zc = pa * float(xs[sl][m].mean()) + pb * float(ys[sl][m].mean()) + pc
        if not (z_window[0] <= zc <= z_window[1]):
            continue
        pid = len(planes)
        planes.append(Plane(pid, pa, pb, pc, cells, prms))
        out[sl][m & (out[sl] < 0)] = pid
    return planes, out


def _split(m0: np.ndarray, sl: tuple[slice, slice], has: np.ndarray, xs: np.ndarray, ys: np.ndarray,
           grid: HeightGrid, cfg: SegmentationConfig, rng: np.random.Generator, min_cells: int) -> list:
    """RANSAC planes of a component that holds more than one: the best plane keeps its inliers, the
    outliers' connected pieces are fitted again (at most `max_planes_per_component` planes)."""
    out = []
    pending = [m0]
    while pending and len(out) < cfg.max_planes_per_component:
        m = pending.pop()
        fit_m = m & has[sl]
        if fit_m.sum() < min_cells:
            continue
        x, y, zz = xs[sl][fit_m], ys[sl][fit_m], grid.z[sl][fit_m]
        w = np.sqrt(grid.count[sl][fit_m].astype(float))
        coef, inl = fit_plane(x, y, zz, w, cfg, rng)
        if coef is None:
            continue
        if w[inl].sum() < cfg.min_inlier_fraction * w.sum():
            rest = np.zeros_like(m)
            rest[fit_m] = ~inl
            rl, rn = ndimage.label(rest)
            for r in range(1, rn + 1):
                piece = rl == r
                if piece.sum() >= min_cells:
                    pending.append(piece)
        rms = float(np.sqrt(np.mean((zz[inl] - (coef[0] * x[inl] + coef[1] * y[inl] + coef[2])) ** 2)))
        out.append((sl, m, float(coef[0]), float(coef[1]), float(coef[2]), rms))
    return out
