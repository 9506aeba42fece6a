"""What a map needs once before planning on it (`vision_pc.planner`): padded lookup grids, region
boxes, the beam lanes' strip margins; cached on the map object."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from vision_pc.grid import SteppableMap
from vision_pc.plan_types import PlannerConfig
from vision_pc.planner_kernels import G_INV_RES, footprints_kernel
from vision_pc.safety import FootprintEvaluator, SafetyConfig, evaluator_layout

_HALF_PI = math.pi / 2


_NO_BOXES = np.zeros((0, 6))


def region_boxes(grid: SteppableMap, min_area_m2: float) -> np.ndarray:
    """Oriented boxes of the map's regions: (R, 6) rows cx, cy, theta, half_u, half_v, region id.

    The minimum-area rectangle around each region's outline (rotating calipers: one side of it lies
    along an outline edge), all regions at once. theta is in [-pi/4, pi/4). Regions smaller than
    `min_area_m2` are left out.
    """
    regs = [
        r
        for r in grid.regions
        if r.n_cells * grid.resolution_m**2 >= min_area_m2 and len(r.outline_xy) >= 3
    ]
    if not regs:
        return _NO_BOXES
    outs = [r.outline_xy for r in regs]
    lens = np.fromiter((len(o) for o in outs), np.intp, len(outs))
    p = np.concatenate(outs).astype(float)
    nv = len(p)
    starts = np.zeros(len(outs), np.intp)
    np.cumsum(lens[:-1], out=starts[1:])
    seg = np.repeat(np.arange(len(outs)), lens)
    nxt = np.arange(1, nv + 1)
    nxt[starts + lens - 1] = starts
    e = p[nxt] - p
    ang = np.arctan2(e[:, 1], e[:, 0]) % _HALF_PI
    ang = np.where(ang >= math.pi / 4, ang - _HALF_PI, ang)
    # every (edge, vertex of the same region) pair
    cnt = lens[seg]
    off = np.zeros(nv, np.intp)
    np.cumsum(cnt[:-1], out=off[1:])
    pe = np.repeat(np.arange(nv), cnt)
    pv = starts[seg[pe]] + np.arange(int(cnt.sum())) - off[pe]
    c, s = np.cos(ang[pe]), np.sin(ang[pe])
    u = c * p[pv, 0] + s * p[pv, 1]
    v = -s * p[pv, 0] + c * p[pv, 1]
    umin, umax = np.minimum.reduceat(u, off), np.maximum.reduceat(u, off)
    vmin, vmax = np.minimum.reduceat(v, off), np.maximum.reduceat(v, off)
    area = np.full((len(outs), int(lens.max())), np.inf)
    area[seg, np.arange(nv) - starts[seg]] = (umax - umin) * (vmax - vmin)
    best = starts + np.argmin(area, axis=1)
    th = ang[best]
    uc, vc = (umin[best] + umax[best]) / 2, (vmin[best] + vmax[best]) / 2
    ct, st = np.cos(th), np.sin(th)
    return np.stack(
        [
            ct * uc - st * vc,
            st * uc + ct * vc,
            th,
            (umax[best] - umin[best]) / 2,
            (vmax[best] - vmin[best]) / 2,
            np.array([r.id for r in regs], float),
        ],
        -1,
    )


@dataclass
class PreparedMap:
    """What the planner derives from one map, once: the footprint evaluator, its lookup tables for
    the compiled kernels, and the region boxes."""

    evaluator: FootprintEvaluator
    boxes: np.ndarray  # (R, 6) region_boxes rows
    box_row: np.ndarray  # region id + 1 -> row of `boxes`, -1 for none
    proposal: np.ndarray  # (15, R): cx, cy, theta, cos, sin, the sole's room along the box's u, v
    #                      when its long axis is along u, then when it is along v (region
    #                      proposals' margin), the same four with the reach proposals' margin
    #                      (negative: no room), the box's half extents along u, v
    label: (
        np.ndarray
    )  # padded flat grid: region id where a sole centre may be (edge prefilter), else -1
    region: np.ndarray  # padded flat grids of the evaluator (FootprintEvaluator.tables)
    deep: np.ndarray
    grade: np.ndarray
    height: np.ndarray
    geo: np.ndarray  # the world -> padded cell transform and grid size (FootprintEvaluator.tables)
    lu: (
        np.ndarray
    )  # footprint points (cover points, then ring test points) in cell units, sole frame
    lv: np.ndarray
    n_cover: int
    w_ring: np.ndarray  # Eq. 2 weights of the ring test points
    w_centre: float  # and of the centre point
    prepare_ms: float = 0.0


def prepare_map(grid: SteppableMap, cfg: PlannerConfig | None = None) -> PreparedMap:
    """Per-map preprocessing for the planner, cached on the map object (a map is not changed once built).

    A node can call this as soon as a map arrives so that the first plan request on it does not pay
    for it; `plan_footsteps` calls it anyway.
    """
    cfg = cfg or PlannerConfig()
    rc = cfg.reach
    key = (
        cfg.safety,
        cfg.reach.sole_length_m,
        cfg.reach.sole_width_m,
        cfg.p_region > 0 or cfg.p_reach > 0,
        cfg.region_margin_m,
        cfg.reach_margin_m,
        cfg.strip_margin_min_m,
        cfg.strip_slack_m,
        rc.lateral_min_m,
    )
    store = getattr(grid, "__dict__", None)
    cached = store.get("_planner_prepared") if store is not None else None
    if (
        cached is not None
        and cached[0] == key
        and cached[1] is grid.regions
        and cached[2] is grid.region
    ):
        return cached[3]
    t0 = time.perf_counter()
    layout = _layout_for(cfg.safety)
    ev = FootprintEvaluator(grid, cfg.safety, layout)
    sc = cfg.safety
    # the centre prefilter: a sole centre nearer an edge than half the inflated sole width (less a
    # cell for the discretisation) cannot be valid
    label = ev.centre_label(sc.sole_width_m / 2 + sc.inflation_m - ev.res)
    reg, deep, grade, height, geo = ev.tables()
    lx, ly, _, n_cover, w_ring, w_centre = layout
    boxes = (
        region_boxes(grid, rc.sole_length_m * rc.sole_width_m)
        if cfg.p_region > 0 or cfg.p_reach > 0
        else _NO_BOXES
    )
    max_id = max(
        [r.id for r in grid.regions] + [int(grid.region.max()) if grid.region.size else -1]
    )
    box_row = np.full(max(max_id, 0) + 2, -1, np.intp)  # every region id of the map + 1 is an index
    if len(boxes):
        box_row[boxes[:, 5].astype(np.intp) + 1] = np.arange(len(boxes))
    l2 = rc.sole_length_m / 2 + cfg.region_margin_m
    bx, by, th, hu, hv = boxes[:, :5].T
    mu, mv = _strip_margins(hu, hv, cfg)
    w2 = rc.sole_width_m / 2
    room = np.maximum(np.stack([hu - l2, hv - w2 - mv, hu - w2 - mu, hv - l2]), 0.0)
    l1, w1 = rc.sole_length_m / 2 + cfg.reach_margin_m, rc.sole_width_m / 2 + cfg.reach_margin_m
    room_reach = np.stack([hu - l1, hv - w1, hu - w1, hv - l1])
    proposal = np.ascontiguousarray(
        np.concatenate(
            [
                np.stack([bx, by, th, np.cos(th), np.sin(th)]),
                room,
                room_reach,
                np.stack([hu, hv, boxes[:, 5]]),
            ]
        )
    )
    inv_res = geo[G_INV_RES]
    pm = PreparedMap(
        ev,
        boxes,
        box_row,
        proposal,
        label,
        reg,
        deep,
        grade,
        height,
        geo,
        lx * inv_res,
        ly * inv_res,
        int(n_cover),
        w_ring,
        float(w_centre),
    )
    pm.prepare_ms = (time.perf_counter() - t0) * 1e3
    if store is not None:
        store["_planner_prepared"] = (key, grid.regions, grid.region, pm)
    return pm


def _strip_margins(hu: np.ndarray, hv: np.ndarray, cfg: PlannerConfig) -> tuple[np.ndarray, ...]:
    """The region proposals' margins across each box's u and v, for a sole along the other axis.

    `region_margin_m`, except across a strip longer than two soles (both feet walk along it, a beam):
    there the margin gives way, down to `strip_margin_min_m`, until the room holds two soles
    `lateral_min_m` apart, so that the feet can alternate either side of the strip's middle.
    """
    rc = cfg.reach
    need = rc.sole_width_m / 2 + rc.lateral_min_m / 2 + cfg.strip_slack_m
    lo, hi = cfg.strip_margin_min_m, cfg.region_margin_m
    mu = np.where(hv >= rc.sole_length_m, np.clip(hu - need, lo, hi), hi)
    mv = np.where(hu >= rc.sole_length_m, np.clip(hv - need, lo, hi), hi)
    return mu, mv


_LAYOUTS: dict[SafetyConfig, tuple] = {}


def _layout_for(sc: SafetyConfig) -> tuple:
    lay = _LAYOUTS.get(sc)
    if lay is None:
        lay = _LAYOUTS[sc] = evaluator_layout(sc)
    return lay


def footprints(pm: PreparedMap, x, y, yaw) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The planner's compiled ValidityTest + Eq. 2 for poses (N,): (valid, region id or -1, z or NaN,
    score or 0). The same definitions as `safety.validity_test` / `safety.safety_score`."""
    x, y, yaw = (np.ascontiguousarray(v, dtype=np.float64).reshape(-1) for v in (x, y, yaw))
    k = len(x)
    ok, rid, z, score = np.zeros(k, np.bool_), np.zeros(k, np.int64), np.zeros(k), np.zeros(k)
    footprints_kernel(
        x,
        y,
        yaw,
        pm.geo,
        pm.region,
        pm.deep,
        pm.grade,
        pm.height,
        pm.lu,
        pm.lv,
        pm.n_cover,
        pm.w_ring,
        pm.w_centre,
        ok,
        rid,
        z,
        score,
    )
    return ok, rid, z, score
