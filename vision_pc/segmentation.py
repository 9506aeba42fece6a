"""Multi-plane segmentation of a gravity-aligned point cloud (paper §IV, Fig. 3 middle).

The paper segments "the major planes" with RANSAC. Plain sequential RANSAC over the whole cloud
merges stones a few cm apart in height into one tilted plane and costs ~46 ms per frame here
(NOTES.md), so this stage segments on a height grid first and fits planes per piece:

1. `height_grid`: bin the points into map cells at the map resolution (this is the voxel
   downsample): per cell count and mean x/y/z of its top cluster (the points within `top_band_m`
   of its highest one) and the z range of its points. A cell whose range exceeds
   `max_cell_range_m` holds two surfaces (a top and its side face, a riser; points more than
   `overhang_gap_m` below its top, the pit floor seen under a slab, do not count) and is left out of
   growing and fitting; after the fit, planes grow over such cells whose top cluster lies on them
   (under a tilted stone's undercut face, which spans 4 cm in plan view at 14 deg, dropping them
   lost those 4 cm of the top).
2. `fill_gaps`: far from the camera the pixel footprint along the ground exceeds a cell (1.7 cm at
   2 m ahead), leaving empty cells inside a surface; runs of at most `fill_gap_m` of empty cells
   between two cells of consistent height are bridged. A real gap between stones leaves a longer run,
   or cells holding side-face points, which block a run (bridging across them merged stones 1.5 cm
   apart), so it is not bridged.
3. `label_components`: connected components over 4-neighbours whose heights differ by at most
   `max_step_m`. This separates non-touching stones (empty cells between them) and steps of a few
   cm (the height jump). Implemented as one `ndimage.label` on a lattice of twice the
   resolution whose odd sites are the edges that pass (0.2 ms for 100 x 200 cells).
4. Planes: all components at once by weighted least squares on their cell means (bincounts, 0.04 ms
   for 10 components of 50 cells), trimmed to the cells within `plane_tol_m` and refitted twice.
   Each component's plane keeps the component's cells within `plane_tol_m` of it (flying pixels
   that joined through small steps drop out). A component whose trimmed fit still leaves more than
   1 - `min_inlier_fraction` of it out holds two planes (a tilted stone against a flat one, no
   height jump between): only those go to RANSAC (`fit_plane`, vectorised numpy: 0.2 ms per
   500-cell piece; open3d `segment_plane` takes 0.06 ms there but draws from open3d's global
   random state, and lockstep runs must repeat exactly) and are split.
5. Planes tilted more than `max_tilt_deg` from the floor's normal (walls, block sides, steep ramps),
   smaller than `min_area_m2`, or outside the height window are rejected.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class SegmentationConfig:
    max_cell_range_m: float = 0.012  # z range in one cell above which it holds two surfaces [m]
    top_band_m: float = (
        0.012  # the surface of such a cell: its points within this of the highest [m]
    )
    grow_mixed_m: float = 0.05  # planes grow this far over such cells whose top fits them [m]
    # points more than this below a cell's highest one are a surface seen beneath an overhang (the
    # pit floor under a slab, through the gap before it), not a face of the top: they do not make
    # the cell hold two surfaces. More than a slab's thickness (0.1 m) [m]
    overhang_gap_m: float = 0.2
    fit_max_range_m: float = 0.008  # cells with a wider z range do not enter the plane fit [m]
    fit_max_cells: int = 3000  # about this many cells (evenly thinned) enter the plane fits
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


def height_grid(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    x_min_m: float,
    y_min_m: float,
    nx: int,
    ny: int,
    resolution_m: float,
    top_band_m: float = np.inf,
    overhang_gap_m: float = np.inf,
) -> HeightGrid:
    """Bin map-frame points (x, y, z arrays) into an (ny, nx) grid; points outside get cell -1.

    Per cell the statistics are those of its top cluster: the points within `top_band_m` of the
    cell's highest point (all points with the default). A cell at a stone's edge also holds points
    of its side face (or, under a tilted stone, of an undercut face); the top cluster is the
    surface one can stand on. `z_range` is the range of the cell's points within `overhang_gap_m`
    of its highest (all points with the default): the pit floor seen under a floating slab through
    the gap before it lands in the slab's cells 0.6 m below its top, and counting it made those
    cells two-surface cells, cut out of the slab's component (notches 3-4 cm deep, measured in
    closed-loop frames with the camera at 0.77-0.80 m).
    """
    # floor by truncation after shifting by a whole number of cells (points far outside: cell -1)
    ix = ((x - x_min_m) * (1.0 / resolution_m) + 1.0).astype(np.int64) - 1
    iy = ((y - y_min_m) * (1.0 / resolution_m) + 1.0).astype(np.int64) - 1
    inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    cell = np.where(inside, iy * nx + ix, -1)
    if inside.all():
        c, px, py, pz = cell, x, y, z
    else:
        c, px, py, pz = cell[inside], x[inside], y[inside], z[inside]
    ncell = nx * ny
    zmax = np.full(ncell, -np.inf, np.float32)
    zmin = np.full(ncell, np.inf, np.float32)
    np.maximum.at(zmax, c, pz)
    np.minimum.at(zmin, c, pz)
    spread = bool((zmax - zmin > top_band_m).any())  # some cell has points below its top cluster
    if np.isfinite(overhang_gap_m) and spread:
        far = pz < zmax[c] - np.float32(overhang_gap_m)
        if far.any():  # the range of those cells without their far points (rare: one more pass)
            hit = np.zeros(ncell, bool)
            hit[c[far]] = True
            zmin[hit] = np.inf
            near = hit[c] & ~far
            np.minimum.at(zmin, c[near], pz[near])
    rng = np.where(zmax >= zmin, zmax - zmin, 0.0).astype(np.float32)
    cnt = np.bincount(c, minlength=ncell)
    sz = np.bincount(c, weights=pz, minlength=ncell)
    sx = np.bincount(c, weights=px, minlength=ncell)
    sy = np.bincount(c, weights=py, minlength=ncell)
    if np.isfinite(top_band_m) and spread:
        # remove the points below the top cluster of the few cells that have any
        low = np.flatnonzero(pz < zmax[c] - np.float32(top_band_m))
        cl = c[low]
        cnt -= np.bincount(cl, minlength=ncell)
        sz -= np.bincount(cl, weights=pz[low], minlength=ncell)
        sx -= np.bincount(cl, weights=px[low], minlength=ncell)
        sy -= np.bincount(cl, weights=py[low], minlength=ncell)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / cnt
        zm, xm, ym = sz * inv, sx * inv, sy * inv
    shp = (ny, nx)
    return HeightGrid(
        x_min_m,
        y_min_m,
        resolution_m,
        cnt.reshape(shp),
        zm.reshape(shp),
        xm.reshape(shp),
        ym.reshape(shp),
        rng.reshape(shp),
        cell,
    )


def _fill_runs(
    z: np.ndarray, ok: np.ndarray, has: np.ndarray, max_run: int, max_step_m: float
) -> np.ndarray:
    """Heights for runs of at most `max_run` empty cells of a row between two `ok` cells (NaN
    elsewhere). A cell with points that is not ok (two surfaces: the side faces in a gap) blocks."""
    ny, nx = z.shape
    idx = np.broadcast_to(np.arange(nx), (ny, nx))
    prev = np.maximum.accumulate(np.where(has, idx, -1), axis=1)  # nearest cell with points
    nxt = np.minimum.accumulate(np.where(has, idx, nx)[:, ::-1], axis=1)[:, ::-1]
    run = nxt - prev - 1  # empty cells between them
    cand = ~has & (prev >= 0) & (nxt < nx) & (run <= max_run)
    out = np.full(z.shape, np.nan)
    if not cand.any():
        return out
    r, col = np.nonzero(cand)
    p_, n_ = prev[r, col], nxt[r, col]
    zp, zn = z[r, p_], z[r, n_]
    span = (n_ - p_).astype(float)
    # both ends ok and neighbours of one surface already
    with np.errstate(invalid="ignore"):
        good = ok[r, p_] & ok[r, n_] & (np.abs(zn - zp) <= max_step_m)
    w = (col - p_) / span
    out[r[good], col[good]] = (zp + w * (zn - zp))[good]
    return out


def fill_gaps(
    z: np.ndarray, ok: np.ndarray, max_run: int, max_step_m: float, has: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Bridge short runs of empty cells along x and y; returns (z, ok) with the filled cells added.

    `has`: cells with points (default: `ok`); those that are not ok block a run."""
    if max_run <= 0:
        return z, ok
    has = ok if has is None else has
    fx = _fill_runs(z, ok, has, max_run, max_step_m)
    fy = _fill_runs(z.T, ok.T, has.T, max_run, max_step_m).T
    fill = np.where(np.isnan(fx), fy, fx)
    new = ~has & ~np.isnan(fill)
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


def fit_plane(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    w: np.ndarray,
    cfg: SegmentationConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray | None, np.ndarray]:
    """RANSAC plane (vectorised) + least-squares refinement. Returns ((a, b, c) or None, inlier mask)."""
    n = x.size
    none = np.zeros(n, bool)
    if n < 3:
        return None, none
    sub = (
        np.arange(n)
        if n <= cfg.ransac_max_cells
        else rng.choice(n, cfg.ransac_max_cells, replace=False)
    )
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


def _batched_lsq(
    lab: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    w: np.ndarray,
    n: int,
    min_var: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares planes z = a x + b y + c of all labels 1..n at once (bincounts).

    Returns a, b, c (n + 1,) (NaN for degenerate labels: det ~ 0 or the smaller principal
    variance of the positions below `min_var`) and the weight sum per label.
    """

    def s(v: np.ndarray) -> np.ndarray:
        return np.bincount(lab, weights=v, minlength=n + 1)

    wx, wy = w * x, w * y
    sw = s(w)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx, my, mz = s(wx) / sw, s(wy) / sw, s(w * z) / sw
        cxx = s(wx * x) / sw - mx * mx
        cxy = s(wx * y) / sw - mx * my
        cyy = s(wy * y) / sw - my * my
        cxz = s(wx * z) / sw - mx * mz
        cyz = s(wy * z) / sw - my * mz
        det = cxx * cyy - cxy * cxy
        # a plane needs width in every direction: the smaller principal variance of the cells'
        # positions must exceed that of a 2-cell-wide strip (a riser seen as one column of cells
        # once fitted a 'plane' half-way up the riser)
        lam_min = 0.5 * (cxx + cyy) - np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
        bad = ~(det > 1e-12 * np.maximum(cxx * cyy, 1e-30)) | ~(lam_min >= min_var)
        a = (cxz * cyy - cyz * cxy) / det
        b = (cyz * cxx - cxz * cxy) / det
        c = mz - a * mx - b * my
    a[bad] = np.nan
    return a, b, c, sw


def segment_planes(
    grid: HeightGrid, cfg: SegmentationConfig, z_window: tuple[float, float]
) -> tuple[list[Plane], np.ndarray]:
    """Traversable planes of a height grid and the label grid of their cells (-1 = none).

    `z_window` (low, high) [m, map/world z]: planes whose mean height lies outside are rejected.
    See the module docstring, steps 2-5; the per-component loop this replaces took 2.5 ms on a
    frame of stepping stones, this ~1 ms.
    """
    res = grid.resolution_m
    has = grid.count > 0
    ok = has & (grid.z_range <= cfg.max_cell_range_m)
    z = np.where(ok, grid.z, np.nan)
    z, ok = fill_gaps(z, ok, int(math.floor(cfg.fill_gap_m / res + 1e-9)), cfg.max_step_m, has)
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
    # renumber the components worth fitting 1..n (the rest 0): noise leaves hundreds of tiny ones
    keep = np.zeros(n + 1, np.int32)
    keep[big] = np.arange(1, int(big.sum()) + 1, dtype=np.int32)
    n = int(big.sum())
    if n == 0:
        return planes, out
    lab = keep[lab]
    # fit on cells with points (filled cells carry interpolated heights) whose points agree (an edge
    # cell whose side face reaches into its top cluster biases the plane by mm)
    fit = has & (lab > 0) & (grid.z_range <= cfg.fit_max_range_m)
    fi = np.flatnonzero(fit)
    # a plane needs no 20 000 cells: fit on every k-th cell when there are many (a slab), which
    # leaves a 20-cell stone >= 6 of its cells
    stride = max(1, fi.size // cfg.fit_max_cells)
    fs = fi[::stride]
    L = lab.ravel()[fs]
    x, y, zz = xs.ravel()[fs], ys.ravel()[fs], grid.z.ravel()[fs]
    w = np.sqrt(grid.count.ravel()[fs].astype(float))  # diminishing weight of dense cells
    min_var = 0.25 * res * res  # a strip 2 cells wide
    a, b, c, _ = _batched_lsq(L, x, y, zz, w, n, min_var)
    for _ in range(2):  # trim to the cells near the plane, refit
        with np.errstate(invalid="ignore"):
            inl = np.abs(zz - (a[L] * x + b[L] * y + c[L])) <= cfg.plane_tol_m
        a, b, c, _ = _batched_lsq(L[inl], x[inl], y[inl], zz[inl], w[inl], n, min_var)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = zz - (a[L] * x + b[L] * y + c[L])
        inl = np.abs(r) <= cfg.plane_tol_m
        frac = np.bincount(L, weights=w * inl, minlength=n + 1) / np.bincount(
            L, weights=w, minlength=n + 1
        )
        rms = np.sqrt(
            np.bincount(L[inl], weights=r[inl] ** 2, minlength=n + 1)
            / np.maximum(np.bincount(L[inl], minlength=n + 1), 1)
        )
    tan_max = math.tan(math.radians(cfg.max_tilt_deg))
    with np.errstate(invalid="ignore"):
        fitted = np.isfinite(a)
        single = fitted & (frac >= cfg.min_inlier_fraction)
        flat_enough = np.hypot(a, b) <= tan_max
    single[0] = False
    # components with one plane, all at once: the plane's cells are those of the component within
    # plane_tol of it (drops mixed cells and flying pixels that joined through small steps)
    ka = np.where(single & flat_enough, np.arange(n + 1), 0)[lab]
    with np.errstate(invalid="ignore"):
        m = (ka > 0) & (np.abs(z - (a[ka] * xs + b[ka] * ys + c[ka])) <= cfg.plane_tol_m)
    km = ka[m]
    cells = np.bincount(km, minlength=n + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        zc = (
            a * (np.bincount(km, weights=xs[m], minlength=n + 1) / cells)
            + b * (np.bincount(km, weights=ys[m], minlength=n + 1) / cells)
            + c
        )
    keep_k = (cells >= min_cells) & (zc >= z_window[0]) & (zc <= z_window[1])
    keep_k[0] = False
    pid_of = np.full(n + 1, -1, np.int32)
    for k in np.flatnonzero(keep_k):
        pid_of[k] = len(planes)
        planes.append(
            Plane(len(planes), float(a[k]), float(b[k]), float(c[k]), int(cells[k]), float(rms[k]))
        )
    np.copyto(out, pid_of[ka], where=m)
    # components holding more than one plane: RANSAC, one at a time (rare)
    rng = np.random.default_rng(cfg.seed)
    tan_same = math.tan(math.radians(3.0))
    for k in np.flatnonzero(fitted & ~single):
        if k == 0:
            continue
        sl = ndimage.find_objects((lab == k).astype(np.int8))[0]
        mine: list[int] = []  # planes made from this component
        for psl, pm, pa, pb, pc, prms in _split(
            lab[sl] == k, sl, has, xs, ys, grid, cfg, rng, min_cells
        ):
            if math.hypot(pa, pb) > tan_max:
                continue
            with np.errstate(invalid="ignore"):
                pm = pm & (np.abs(z[psl] - (pa * xs[psl] + pb * ys[psl] + pc)) <= cfg.plane_tol_m)
            ncell = int(pm.sum())
            if ncell < min_cells:
                continue
            xm, ym = float(xs[psl][pm].mean()), float(ys[psl][pm].mean())
            zm = pa * xm + pb * ym + pc
            if not (z_window[0] <= zm <= z_window[1]):
                continue
            # a piece split off by noise that lies on a plane this component already gave is that
            # plane (measured: noisy 30 cm stones came out as two interleaved coplanar regions)
            same = next(
                (
                    q
                    for q in mine
                    if math.hypot(pa - planes[q].a, pb - planes[q].b) <= tan_same
                    and abs(planes[q].a * xm + planes[q].b * ym + planes[q].c - zm)
                    <= cfg.plane_tol_m
                ),
                None,
            )
            if same is not None:
                out[psl][pm & (out[psl] < 0)] = same
                continue
            planes.append(Plane(len(planes), pa, pb, pc, ncell, prms))
            mine.append(len(planes) - 1)
            out[psl][pm & (out[psl] < 0)] = len(planes) - 1
    if planes and cfg.grow_mixed_m > 0:
        _grow_over_mixed(
            out,
            planes,
            has & ~ok,
            grid.z,
            xs,
            ys,
            cfg.plane_tol_m,
            int(round(cfg.grow_mixed_m / res)),
        )
    if len(planes) > 1:
        planes, out = _merge_coplanar_neighbours(planes, out, xs, ys, cfg.plane_tol_m)
    return planes, out


def _merge_coplanar_neighbours(
    planes: list[Plane], out: np.ndarray, xs: np.ndarray, ys: np.ndarray, tol_m: float
) -> tuple[list[Plane], np.ndarray]:
    """Join touching regions that lie on one plane (tilt within 3 deg, heights within `tol_m` where
    they meet). Depth noise can cut one stone top into interleaved components at the height-step
    test; measured on noisy frames of 30 cm stones, which then failed every footstep on them."""
    pairs = set()
    for a, b in ((out[:, :-1], out[:, 1:]), (out[:-1, :], out[1:, :])):
        m = (a >= 0) & (b >= 0) & (a != b)
        if m.any():
            st = np.unique(np.sort(np.stack([a[m], b[m]], 1), axis=1), axis=0)
            pairs.update((int(i), int(j)) for i, j in st)
    if not pairs:
        return planes, out
    parent = list(range(len(planes)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    tan_same = math.tan(math.radians(3.0))
    for i, j in sorted(pairs):
        p, q = planes[i], planes[j]
        if math.hypot(p.a - q.a, p.b - q.b) > tan_same:
            continue
        m = out == j
        xm, ym = float(xs[m].mean()), float(ys[m].mean())
        if abs((p.a - q.a) * xm + (p.b - q.b) * ym + (p.c - q.c)) > tol_m:
            continue
        ri, rj = root(i), root(j)
        if ri != rj:
            big, small = (ri, rj) if planes[ri].n_cells >= planes[rj].n_cells else (rj, ri)
            parent[small] = big
    roots = sorted({root(i) for i in range(len(planes))})
    if len(roots) == len(planes):
        return planes, out
    new_id = {r: k for k, r in enumerate(roots)}
    lut = np.array([new_id[root(i)] for i in range(len(planes))], np.int32)
    out = np.where(out >= 0, lut[np.maximum(out, 0)], -1).astype(out.dtype)
    cells = np.bincount(out[out >= 0].ravel(), minlength=len(roots))
    merged = [
        dataclasses.replace(planes[r], id=new_id[r], n_cells=int(cells[new_id[r]])) for r in roots
    ]
    return merged, out


def _grow_over_mixed(
    out: np.ndarray,
    planes: list[Plane],
    mixed: np.ndarray,
    ztop: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    tol_m: float,
    passes: int,
) -> None:
    """Let planes take the neighbouring cells that hold two surfaces if their top cluster lies on the
    plane, one ring per pass (in place). Such cells are left out of growing and fitting (their mean
    mixes a top and its side face), but under an undercut face, where a tilted stone's side leans
    under its own top, they are the top's edge for several cm."""
    a = np.array([p.a for p in planes])
    b = np.array([p.b for p in planes])
    c = np.array([p.c for p in planes])
    ny, nx = out.shape
    fi, fj = np.nonzero(mixed & (out < 0))
    if not fi.size:
        return
    nbrs = [
        (np.maximum(fi - 1, 0), fj),
        (np.minimum(fi + 1, ny - 1), fj),
        (fi, np.maximum(fj - 1, 0)),
        (fi, np.minimum(fj + 1, nx - 1)),
    ]
    zt, xf, yf = ztop[fi, fj], xs[fi, fj], ys[fi, fj]
    free = np.ones(fi.size, bool)
    for _ in range(passes):
        k = np.maximum.reduce([out[ni, nj] for ni, nj in nbrs])  # a labelled 4-neighbour
        take = free & (k >= 0)
        if not take.any():
            break
        kk = np.where(take, k, 0)
        take &= np.abs(zt - (a[kk] * xf + b[kk] * yf + c[kk])) <= tol_m
        if not take.any():
            break
        out[fi[take], fj[take]] = k[take]
        free &= ~take


def _split(
    m0: np.ndarray,
    sl: tuple[slice, slice],
    has: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    grid: HeightGrid,
    cfg: SegmentationConfig,
    rng: np.random.Generator,
    min_cells: int,
) -> list:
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
        rms = float(
            np.sqrt(np.mean((zz[inl] - (coef[0] * x[inl] + coef[1] * y[inl] + coef[2])) ** 2))
        )
        out.append((sl, m, float(coef[0]), float(coef[1]), float(coef[2]), rms))
    return out
