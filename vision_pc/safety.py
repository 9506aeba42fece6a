"""Validity test and safety score of a footstep on the steppable map (paper §V, Fig. 4-a/c, Eq. 2).

**ValidityTest(q, G)** — the sole's footprint, inflated by `inflation_m`, lies on one steppable
plane. It is checked with `cover_nx x cover_ny` points whose discs cover the inflated rectangle:
every point must be on the same region and the map's edge distance there (distance from the cell
centre to the region's outline) must be at least the disc radius plus `edge_slack_cells` cells.
A gap or hole anywhere under the sole therefore fails the test, however thin, without testing every
cell; the price is a conservative margin of about one centimetre beyond `inflation_m`.

**Safety score (Eq. 2)** — `K` test points around the footstep (its centre and rings of points at
`ring_margins_m` outside the sole's outline), each weighted by an RBF of its distance from the
sole's centre; a point scores its weight when it lies on the footstep's own plane. The score is
normalised by the sum of the weights, so it is in [0, 1] (1: everything around the sole is the same
plane). A path's score is the sum of its footsteps' scores.

One change to Eq. 2: with a plain 0/1 indicator the score is piecewise constant, and on a stone a
little longer than the sole it is highest 1–2 cm off centre (one end's outer ring comes on, the
other's is off either way). The indicator is therefore graded by the point's distance `d` from its
plane's edge, `I * g(d)` with the concave `g(d) = 1 - (1 - min(d / grade_distance_m, 1))**2`, which
makes the centre the best place between two edges. `grade_distance_m = 0` is the paper's indicator.

`validity_test` and `safety_score` are the plain reference implementations on `SteppableMap.query`;
`FootprintEvaluator` is a batched fast path over the same definitions (tested equal). Its padded
lookup tables (`tables()`, `centre_label()`) are also what the planner's compiled kernel reads
(planner_kernels.py, its own copy of the footprint loop, tested equal in tests/vision_pc/test_planner.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from vision_pc.grid import SteppableMap


@dataclass(frozen=True)
class SafetyConfig:
    """Footprint test points: validity cover (Fig. 4-a) and safety test points (Fig. 4-c, Eq. 2)."""

    sole_length_m: float = SOLE_LENGTH_M
    sole_width_m: float = SOLE_WIDTH_M
    inflation_m: float = 0.002  # the validity footprint is the sole grown by this on every side
    cover_nx: int = 11  # validity cover points along the sole
    cover_ny: int = 6  # and across it
    edge_slack_cells: float = 0.5  # extra edge distance required, in map cells (discretisation)
    ring_margins_m: tuple[float, ...] = (0.02, 0.05)  # test-point rings outside the sole's outline
    ring_points_long: int = 3  # points per long side of a ring, corners excluded
    ring_points_short: int = 1  # points per short side of a ring, corners excluded
    rbf_sigma_m: float = 0.12  # RBF width of the test-point weights (distance from the sole centre)
    grade_distance_m: float = (
        0.04  # a point's indicator grows (concavely) with its edge distance up
    )
    #                                 to this; 0 gives the paper's plain 0/1 indicator

    def __post_init__(self) -> None:
        if self.cover_nx < 1 or self.cover_ny < 1:
            raise ValueError("cover_nx and cover_ny must be >= 1")
        if (
            self.inflation_m < 0
            or self.edge_slack_cells < 0
            or self.rbf_sigma_m <= 0
            or self.grade_distance_m < 0
        ):
            raise ValueError(
                "inflation_m, edge_slack_cells, grade_distance_m must be >= 0 and rbf_sigma_m > 0"
            )
        if self.grade_distance_m > self.sole_width_m / 2:
            raise ValueError(
                "grade_distance_m must be <= half the sole width (the centre of a valid sole "
                "is then always fully graded)"
            )
        if any(m <= 0 for m in self.ring_margins_m):
            raise ValueError("ring_margins_m must be > 0")


def cover_layout(cfg: SafetyConfig) -> tuple[np.ndarray, float]:
    """Validity cover points (Kv, 2) in the sole frame and the radius of the disc each must clear."""
    a = cfg.sole_length_m / 2 + cfg.inflation_m
    b = cfg.sole_width_m / 2 + cfg.inflation_m
    hx, hy = a / cfg.cover_nx, b / cfg.cover_ny  # half size of one covered sub-rectangle
    xs = -a + hx * (2 * np.arange(cfg.cover_nx) + 1)
    ys = -b + hy * (2 * np.arange(cfg.cover_ny) + 1)
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    return pts, math.hypot(hx, hy)


def safety_point_layout(cfg: SafetyConfig) -> tuple[np.ndarray, np.ndarray]:
    """Safety test points (K, 2) in the sole frame (index 0 is the centre) and their RBF weights."""
    pts = [np.zeros((1, 2))]
    for m in cfg.ring_margins_m:
        a, b = cfg.sole_length_m / 2 + m, cfg.sole_width_m / 2 + m
        along = np.linspace(-a, a, cfg.ring_points_long + 2)
        across = np.linspace(-b, b, cfg.ring_points_short + 2)[1:-1]
        ring = [np.stack([along, np.full_like(along, sy)], -1) for sy in (-b, b)]
        ring += [np.stack([np.full_like(across, sx), across], -1) for sx in (-a, a)]
        pts.extend(ring)
    p = np.concatenate(pts)
    w = np.exp(-(p**2).sum(-1) / (2 * cfg.rbf_sigma_m**2))
    return p, w / w.sum()


def sole_points(x, y, yaw, local: np.ndarray) -> np.ndarray:
    """World points (..., K, 2) of sole-frame points `local` (K, 2) for poses (...)."""
    x, y, yaw = (np.asarray(v, dtype=float)[..., None] for v in (x, y, yaw))
    c, s = np.cos(yaw), np.sin(yaw)
    lx, ly = local[:, 0], local[:, 1]
    return np.stack([x + c * lx - s * ly, y + s * lx + c * ly], axis=-1)


# ---------------------------------------------------------------------------------------------
# Plain reference implementations (one pose or a batch of poses; use SteppableMap.query)


def validity_test(
    grid: SteppableMap, x, y, yaw, cfg: SafetyConfig | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ValidityTest(q, G) for poses (N,): (valid, region id or -1, z of the sole centre or NaN)."""
    cfg = cfg or SafetyConfig()
    pts, radius = cover_layout(cfg)
    need = radius + cfg.edge_slack_cells * grid.resolution_m
    rid, _, ed = grid.query(sole_points(x, y, yaw, pts))
    rc, hc, edc = grid.query(np.stack([np.asarray(x, float), np.asarray(y, float)], -1))
    ok = (rc >= 0) & (rid == rc[..., None]).all(-1) & (ed >= need).all(-1) & np.isfinite(hc)
    return ok, np.where(ok, rc, -1), np.where(ok, hc, np.nan)


def indicator_grade(edge_distance_m: np.ndarray, cfg: SafetyConfig) -> np.ndarray:
    """g(d) of a test point on the footstep's plane at edge distance d (1 when grading is off)."""
    if cfg.grade_distance_m <= 0:
        return np.ones_like(edge_distance_m, dtype=float)
    r = 1.0 - np.minimum(np.asarray(edge_distance_m, float) / cfg.grade_distance_m, 1.0)
    return 1.0 - r * r


def safety_score(
    grid: SteppableMap, x, y, yaw, region, cfg: SafetyConfig | None = None
) -> np.ndarray:
    """Eq. 2 for single footsteps (N,): RBF-weighted (graded) count of test points on `region`, in [0, 1]."""
    cfg = cfg or SafetyConfig()
    pts, w = safety_point_layout(cfg)
    rid, _, ed = grid.query(sole_points(x, y, yaw, pts))
    on = (rid == np.asarray(region)[..., None]) & (np.asarray(region)[..., None] >= 0)
    return (on * indicator_grade(ed, cfg) * w).sum(-1)


def path_safety(scores) -> float:
    """Eq. 2 summed over a path's footsteps."""
    return float(np.sum(scores))


# ---------------------------------------------------------------------------------------------
# Batched fast path


def _padded(a: np.ndarray, pad: int, fill, dtype) -> np.ndarray:
    """Flat copy of a 2-D grid with a border of `pad` cells of `fill`."""
    ny, nx = a.shape
    out = np.empty((ny + 2 * pad, nx + 2 * pad), dtype)
    out[:pad], out[-pad:], out[:, :pad], out[:, -pad:] = fill, fill, fill, fill
    out[pad:-pad, pad:-pad] = a
    return out.ravel()


def evaluator_layout(cfg: SafetyConfig) -> tuple:
    """The evaluator's point layout (cover points then ring test points), computed once per config."""
    cover, radius = cover_layout(cfg)
    tp, w = safety_point_layout(cfg)
    local = np.concatenate([cover, tp[1:]])  # ring points only: the centre is inside the footprint
    return (
        local[:, 0].copy(),
        local[:, 1].copy(),
        radius,
        len(cover),
        w[1:].astype(np.float64),
        float(w[0]),
    )


class FootprintEvaluator:
    """The planner's batched ValidityTest + Eq. 2 on one map: a single table lookup per point.

    Precomputes the map-frame transform and padded flat copies of the label, edge-distance and
    height grids: a border of "not steppable" cells as wide as the footprint makes off-map points
    fall on "not steppable" without masking, and footprint points need no clipping.
    """

    def __init__(self, grid: SteppableMap, cfg: SafetyConfig, layout: tuple | None = None):
        self.cfg = cfg
        self.grid = grid
        ny, nx = grid.region.shape
        self.res = res = float(grid.resolution_m)
        x0, y0, myaw = grid.pose_world
        self.map_yaw = float(myaw)
        c, s = math.cos(myaw), math.sin(myaw)
        lx, ly, self.need_edge_m, self.n_cover, self._w_ring, self._w_centre = (
            layout or evaluator_layout(cfg)
        )
        self._ones_cover = np.ones(self.n_cover)
        self.need_edge_m += cfg.edge_slack_cells * res
        # a border wide enough that every footprint point of a sole centred on the map is inside
        # the padded grid: footprints() then needs no clipping
        pad = int(math.ceil(float(np.hypot(lx, ly).max()) / res)) + 2
        # world (x, y) -> padded cell coordinates (u, v) = A @ (x, y) + b
        self._a = (c / res, s / res, -s / res, c / res)
        self._b = (
            (-c * x0 - s * y0 - grid.x_min_m) / res + pad,
            (s * x0 - c * y0 - grid.y_min_m) / res + pad,
        )
        self._cmin, self._cumax, self._cvmax = float(pad), nx + pad - 1e-6, ny + pad - 1e-6
        self._w = nx + 2 * pad
        self._umax, self._vmax = nx + 2 * pad - 1.0, ny + 2 * pad - 1.0
        self._reg = _padded(grid.region, pad, -1, np.int16)
        self._ed = _padded(grid.edge_distance, pad, 0.0, np.float32)
        self._h = _padded(grid.height, pad, np.nan, np.float32)
        # the region id where the edge distance clears a cover disc, -2 elsewhere: one lookup per
        # cover point tests both "same region" and "far enough from the edge"
        self._deep = np.where(self._ed >= self.need_edge_m, self._reg, np.int16(-2)).astype(
            np.int16
        )
        self._centre_edge_m = -1.0
        self._centre_lab = self._reg
        self._grade = indicator_grade(self._ed, cfg)
        # footprint points in padded cell units as one matrix product per axis:
        # (x, y, 1, cos, sin) @ _mu = u of every point, (x, y, 1, cos, sin) @ _mv = v
        a, b = self._a, self._b
        one = np.ones_like(lx)
        self._mu = np.stack([a[0] * one, a[1] * one, b[0] * one, lx / res, -ly / res])
        self._mv = np.stack([a[2] * one, a[3] * one, b[1] * one, ly / res, lx / res])

    def _flat(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Map-frame cell coordinates -> flat indices into the padded grids."""
        j = np.minimum(np.maximum(u, 0.0), self._umax).astype(
            np.intp
        )  # truncation == floor for u >= 0
        i = np.minimum(np.maximum(v, 0.0), self._vmax).astype(np.intp)
        i *= self._w
        i += j
        return i

    def to_cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World xy -> map-frame cell coordinates in the padded grid."""
        a, b = self._a, self._b
        return a[0] * x + a[1] * y + b[0], a[2] * x + a[3] * y + b[1]

    def centre(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Region, edge distance and height at points (N,)."""
        u, v = self.to_cells(x, y)
        k = self._flat(u, v)
        return self._reg[k], self._ed[k], self._h[k]

    def region_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Region id at points (N,) (-1: off the map or not steppable)."""
        u, v = self.to_cells(x, y)
        return self._reg[self._flat(u, v)]

    def centre_label(self, min_edge_m: float) -> np.ndarray:
        """Padded flat grid: the region id where the edge distance is at least `min_edge_m`, else -1."""
        if min_edge_m != self._centre_edge_m:
            self._centre_edge_m = min_edge_m
            self._centre_lab = np.where(self._ed >= min_edge_m, self._reg, np.int16(-1)).astype(
                np.int16
            )
        return self._centre_lab

    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What a compiled kernel needs to do `footprints` itself (planner_kernels.py): the padded flat grids
        region (int16), deep (int16: region where a cover disc clears the edge, else -2), grade
        (float64: the Eq. 2 indicator grade), height (float32), and `(a00, a01, a10, a11, b0, b1,
        row_width, umax, vmax, map_yaw, 1 / resolution)`: padded cell (u, v) = A @ (x, y) + b,
        flat index = floor(v) * row_width + floor(u), u and v clamped to [0, umax] x [0, vmax]."""
        a, b = self._a, self._b
        geo = np.array([*a, *b, self._w, self._umax, self._vmax, self.map_yaw, 1.0 / self.res])
        return self._reg, self._deep, self._grade, self._h, geo

    def centre_region(
        self, x: np.ndarray, y: np.ndarray, min_edge_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Region id at points whose edge distance is at least `min_edge_m` (-1 elsewhere), and height."""
        self.centre_label(min_edge_m)
        u, v = self.to_cells(x, y)
        k = self._flat(u, v)
        return self._centre_lab[k], self._h[k]

    def footprints(
        self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, rid0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """ValidityTest (given the centre's region `rid0`) and Eq. 2 score for poses (N,).

        Poses whose centre is not on a steppable cell (`rid0` < 0) come out invalid with a score of 0.
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        rid0 = np.asarray(rid0)
        if (
            rid0 < 0
        ).any():  # their points may lie beyond the padding: move those centres onto the map
            u, v = self.to_cells(x, y)
            u = np.minimum(np.maximum(u, self._cmin), self._cumax)
            v = np.minimum(np.maximum(v, self._cmin), self._cvmax)
            a = self._a
            det = a[0] * a[3] - a[1] * a[2]
            u, v = u - self._b[0], v - self._b[1]
            x, y = (a[3] * u - a[1] * v) / det, (a[0] * v - a[2] * u) / det
        th = np.asarray(yaw, float) - self.map_yaw
        X = np.stack([x, y, np.ones_like(x), np.cos(th), np.sin(th)], 1)
        vv = X @ self._mv
        k = vv.astype(np.intp)  # a centre on the map keeps every point inside the padding
        k *= self._w
        k += (X @ self._mu).astype(np.intp)
        nc = self.n_cover
        r0 = rid0[:, None]
        miss = (self._deep[k[:, :nc]] != r0) @ self._ones_cover  # cover points failing the test
        ok = (miss == 0) & (rid0 >= 0)
        kr = k[:, nc:]
        score = self._w_centre + ((self._reg[kr] == r0) * self._grade[kr]) @ self._w_ring
        return ok, np.where(ok, score, 0.0)
