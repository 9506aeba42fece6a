"""Sampling-based footstep planner (paper §V, Algorithm 1, Eq. 1–2).

Algorithm 1, batched:

    T <- {q_init}                                    root = the stance foot (or the locked target)
    repeat until the sample budget (or time budget) is spent, `batch_size` samples per round:
        q_sup  <- RandomSupportFootstep(T)           weight depth_bias**depth * (0.1 + pref)**2
        q_rand <- RandomFootstep(q_sup)              inside the reachable region (reachability.py)
        if ValidityTest(q_rand, G): connect, insert  footprint on one plane (safety.py)
    P <- FootstepPathCandidates(T)                   root-to-node paths
    return BestFootstepPath(P, G)                    more footsteps first, then the objective

The tree lives in preallocated arrays. The default is 4 rounds of 192 samples (a path of 4
footsteps needs 4 rounds); each round's random numbers are one numpy draw, and the round itself
(support choice, sampling, reachability, centre prefilter, footprint test, score, insertion) is one
compiled kernel, `_round` (numba, `cache=True`), that goes through the candidates one by one: the
sole centre first (a table lookup), then the footprint's cover points, stopping at the first that
fails, then the Eq. 2 ring points. What a map needs once (padded lookup grids, region boxes) is
computed by `prepare_map` and cached on the map object.

Why compiled: the same algorithm written as batched numpy (one array op per step over a round's 192
candidates) spent its time in numpy's per-call overhead (~150 ufunc calls per round), not in
arithmetic. Measured A/B in one process (`stepstone bench planner` maps, 1000 plans, 5 runs, 2-core
machine): numpy p50 1.30 ms / p99 1.6-1.8 ms, compiled p50 0.27 ms / p99 0.5 ms (4.8x); in the
benchmark itself p50 0.20 ms. The results are the numpy version's to ~1e-15 (same tree, same draws).
Compiling costs ~3 s once (cold cache, written to `vision_pc/__pycache__`), loading the cache
~0.3 s per process, on first use: a process that must not stall a plan calls `warm_up()` at start.
All kernels live in this file: numba's cache notices edits of a kernel's own file only.

**Sampling (RandomFootstep).** A mixture, each component inside the reachable region:
- the paper's *forward-driven bias*: a Gaussian around the nominal step (stride ahead, step width to
  the side), turned toward the goal when there is one (`goal` = x, y[, yaw]; without one, toward the
  stance foot's heading). Near the goal the nominal stride shrinks and the yaw turns to the goal's;
  once the feet are past it (within a stride, the goal behind them) every footstep counts as arrived
  and the nominal step closes the feet without turning (it used to turn round toward a goal just
  behind, 0.3-0.9 rad per footstep, and one such re-target tipped the robot at the end of a course);
- uniform over the whole reachable box (keeps the search complete);
- beyond the paper: *region-guided* proposals. The region under a random point around the nominal
  one is taken, with its oriented box (minimum-area rectangle of its outline); the sole is aligned
  with the box edge closest to the nominal yaw and placed between the box centre and the nominal
  point (clamped to fit), a quarter of them exactly at the centre, the rest with a little noise.
  Without these, tight stones (a 0.22 m sole on a 0.27 m stone) are hit by well under 1 % of
  samples. `p_region = 0` gives the plain paper sampler.

Reachability is `reachability.reachable` inlined, except that the soles' separation is taken on
the support sole's axes only (a lower bound of the separating-axis gap: slightly conservative).

**Objective (BestFootstepPath).** Paths are ranked by number of footsteps first (up to
`max_footsteps`), then by the sum over their footsteps of

    safety_m + progress_weight * progress_m + preference_weight * pref_m

`safety_m` is Eq. 2's score (safety.py, in [0, 1]). `progress_m = min(1, advance / progress_step_m)`
is the footstep's advance toward the goal (or along the stance heading) from its support footstep:
it saturates at 0.18 m, so any real step forward earns all of it and it has no say about *where* on
a stone the foot lands. `pref_m = exp(-d^2 / 2)`, `d` the (dx, dy, dyaw) distance from the nominal
step scaled by `sigma_*`, is a weak tie-breaker (weight 0.3) for uniform terrain. Hence: stepping
forward beats stepping about on the big start platform (progress), and among the places on the
stones the safety score decides, so footsteps land near stone centres (paper §VII-A; a test checks
medians under 1.5 cm / 2 cm). With `progress_weight = preference_weight = 0` this is Eq. 1 alone,
which would rather stay on a large flat platform than step onto stones.

**Mid-swing re-planning.** With a swing state, the first footstep is the swing's landing target: a new
one must lie within `retarget_speed_max_mps * remaining_s` of the swing foot, and with less than
`retarget_lock_s` left the current target is kept whatever happens (the plan fails if it is no
longer valid). The current target, when still valid and at least `keep_min_safety` safe, gets
`keep_bonus` on its paths' objective (hysteresis): re-planning every frame does not make it jitter,
and a better objective alone must beat it by about one and a half footsteps of full progress and
safety before the swing re-targets (a 32 cm re-target for +2.5 late in a swing tipped the robot
over: docs/2026-12-21-moved-stone-landing.md); when its stone moved it becomes invalid or unsafe and
the target moves.

Deterministic for a given map, request (its `seed`) and config when `time_budget_ms` is 0; each
round draws its random numbers in fixed-size blocks, so a larger sample budget extends the same tree
(the best path never gets worse with more samples).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from robot.side import SIDE_OF_SIGN, SIDE_SIGN
from sim.course import Block
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.reachability import (
    ReachabilityConfig,
    StepLimits,
    reachable,
    relative_step,
)
from vision_pc.safety import FootprintEvaluator, SafetyConfig, evaluator_layout

FAIL_BAD_REQUEST = "bad_request"
FAIL_EMPTY_MAP = "empty_map"
FAIL_NO_VALID_SAMPLE = "no_valid_sample"
FAIL_BUDGET = "budget_exhausted"
FAIL_TIME = "time_budget_exhausted"
FAIL_LOCKED_TARGET = "locked_target_invalid"

_HALF_PI = math.pi / 2
_TWO_PI = 2 * math.pi


def _wrap(a):
    """Angle(s) to [-pi, pi) (arithmetic only: cheaper than `%` on small arrays)."""
    return a - _TWO_PI * np.floor((a + math.pi) * (1 / _TWO_PI))


@dataclass(frozen=True)
class PlannerConfig:
    """Footstep planner settings (Alg. 1 budgets, sampling mixture, objective, hysteresis)."""

    reach: ReachabilityConfig = field(default_factory=ReachabilityConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    max_footsteps: int = 4  # path length wanted (paper: max 4)
    min_footsteps: int = 2  # fewer is a failure (the preview controller needs two)
    sample_budget: int = 2048  # RandomFootstep draws per plan (deterministic termination)
    sample_budget_max: int = 8192  # ... extended by sample_budget at a time while no path is full
    batch_size: int = 128  # draws per round
    time_budget_ms: float = 0.0  # > 0: also stop after this long (realtime cap; not deterministic)
    depth_bias: float = 3.0  # RandomSupportFootstep weight per node:
    support_pref_power: float = (
        2.0  # depth_bias**depth * (support_pref_floor + pref)**support_pref_power
    )
    support_pref_floor: float = 0.1
    # forward-driven bias: the nominal step
    stride_m: float = 0.30  # nominal forward advance per footstep
    step_width_m: float = 0.20  # nominal lateral distance between consecutive footsteps
    turn_fraction: float = 0.75  # nominal yaw change toward the goal, as a fraction of dyaw_max
    sigma_dx_m: float = 0.12  # spread of the nominal proposal and width of the preference
    sigma_lateral_m: float = 0.08
    sigma_dyaw_rad: float = 0.20
    # sampling mixture (the rest is the nominal Gaussian)
    p_region: float = 0.25  # region-guided proposals
    p_uniform: float = 0.1  # uniform over the reachable box
    p_reach: float = 0.5  # reach-guided proposals: a region within reach, a pose in its room
    reach_margin_m: float = 0.015  # sole half-extents grown by this for the reach proposals' room
    reach_sigma_yaw_rad: float = 0.02  # yaw spread of the reach proposals about the box axis
    reach_leave_p: float = 0.5  # share of reach proposals that leave the support's own region
    region_sigma_m: float = 0.004  # position noise of region-guided proposals
    region_sigma_yaw_rad: float = 0.02  # yaw noise of region-guided proposals
    region_margin_m: float = (
        0.03  # sole half-extents grown by this when fitting into a region's box
    )
    strip_margin_min_m: float = (
        0.012  # the margin across a strip walked along gives way down to this
    )
    strip_slack_m: float = 0.008  # so that its room holds two soles lateral_min_m + 2 x this apart
    region_blend_max_slack_m: float = 0.15  # blend toward the box centre only along tighter axes
    region_choice_sigma_m: float = 0.12  # regions are chosen by distance from the nominal point
    # objective
    progress_weight: float = (
        1.0  # per footstep, times min(1, advance toward the goal / progress_step_m)
    )
    progress_step_m: float = 0.18  # advance per footstep that earns the full progress term
    goal_tolerance_m: float = 0.05  # closer than this to the goal, every footstep earns it
    preference_weight: float = 0.3  # per footstep, times the preference for the nominal step
    # the first footstep's safety again times this (it is the landing committed to; the later
    # ones are planned again on newer maps)
    first_safety_weight: float = 1.0
    # mid-swing hysteresis
    # added to the objective of paths that keep the current target (was 0.5)
    keep_bonus: float = 3.0
    keep_min_safety: float = 0.4  # ... if the current target's own safety score is at least this
    # mid-swing, when no landing is found within `reach` with at least this long to go, plan again
    # within the controller's own step limits (StepLimits, which the Step Data Buffer enforces
    # anyway); later, a failed plan leaves the robot on the landing it is already swinging to (a
    # late jump to another one tips it; the target is then mostly hidden by the foot itself)
    wide_reach_mid_swing: bool = True
    wide_min_remaining_s: float = 0.2
    keep_support_boost: float = (
        8.0  # its RandomSupportFootstep weight is this many times a sibling's
    )

    def __post_init__(self) -> None:
        if not 1 <= self.min_footsteps <= self.max_footsteps <= 16:
            raise ValueError("need 1 <= min_footsteps <= max_footsteps <= 16")
        if self.sample_budget < 1 or self.batch_size < 1:
            raise ValueError("sample_budget and batch_size must be >= 1")
        if self.sample_budget_max < self.sample_budget:
            raise ValueError("sample_budget_max must be >= sample_budget")
        if not (
            min(self.p_region, self.p_uniform, self.p_reach) >= 0
            and self.p_region + self.p_uniform + self.p_reach <= 1
        ):
            raise ValueError("p_region, p_uniform, p_reach must be >= 0 with a sum <= 1")
        if self.depth_bias <= 0 or self.time_budget_ms < 0:
            raise ValueError("depth_bias must be > 0 and time_budget_ms >= 0")
        if min(self.sigma_dx_m, self.sigma_lateral_m, self.sigma_dyaw_rad) <= 0:
            raise ValueError("sigma_* must be > 0")
        if not 0 <= self.strip_margin_min_m <= self.region_margin_m or self.strip_slack_m < 0:
            raise ValueError(
                "need 0 <= strip_margin_min_m <= region_margin_m and strip_slack_m >= 0"
            )


@dataclass(frozen=True)
class SwingState:
    """The swinging foot during single support (world frame)."""

    side: str  # "left" / "right": the swinging foot
    xy: tuple[float, float]  # its current horizontal position [m]
    target: tuple[float, float, float, float]  # its current landing target x, y, z, yaw
    remaining_s: float  # swing time left [s]
    # the target's ground is outside the view of this map (unobserved, not unsafe): keep it valid
    trusted: bool = False
    planned_safety: float | None = None  # its Eq. 2 score on the map it was planned on, if known


@dataclass(frozen=True)
class PlanRequest:
    """What the Motion PC asks for: plan from the stance foot (and the current swing, if any)."""

    stance_side: (
        str  # "left" / "right": the foot on the ground that the first footstep is relative to
    )
    stance_pose: tuple[float, float, float, float]  # x, y, z, yaw [m, rad] world
    swing: SwingState | None = None  # None in double support
    goal: tuple[float, ...] | None = None  # (x, y) or (x, y, yaw); None: walk ahead
    seed: int = 0
    # footsteps planned earlier to follow the stance (after the swing's target, in single support),
    # each (side, x, y, z, yaw): kept as the tree's first path as far as they are still valid, so a
    # re-plan never loses a way forward it had found (warm start)
    hint: tuple[tuple[str, float, float, float, float], ...] = ()


class Footstep(NamedTuple):
    side: str
    x: float
    y: float
    z: float
    yaw: float


@dataclass(frozen=True)
class Plan:
    """A footstep path (the first is the next landing) or why there is none (`reason`)."""

    footsteps: tuple[Footstep, ...]
    safety: tuple[float, ...]  # Eq. 2 per footstep, in [0, 1]
    samples: int  # RandomFootstep draws
    time_ms: float  # wall time of the whole call
    reason: str | None = None  # None when found; "<code>: detail" otherwise (FAIL_* codes)
    nodes: int = 0  # tree size (root included)
    objective: float = 0.0  # of the chosen path
    kept_target: bool = False  # the first footstep is the swing's current landing target
    regions: tuple[int, ...] = ()  # map region id under each footstep
    wide: bool = False  # planned within the controller's step limits, not the planner's own
    # mid-swing: whether the landing target passed the validity test here (or was trusted); None
    # out of a swing
    target_valid: bool | None = None

    @property
    def found(self) -> bool:
        return self.reason is None

    @property
    def failure(self) -> str | None:
        """The FAIL_* code without its detail."""
        return None if self.reason is None else self.reason.split(":", 1)[0]

    def as_array(self) -> np.ndarray:
        """(M, 5) rows side (+1 left, -1 right), x, y, z, yaw."""
        return np.array(
            [[SIDE_SIGN[f.side], f.x, f.y, f.z, f.yaw] for f in self.footsteps], float
        ).reshape(-1, 5)


# ---------------------------------------------------------------------------------------------


def _finite(v, n: int | tuple[int, ...]) -> bool:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        return False
    ok_len = a.shape in ((n,),) if isinstance(n, int) else a.shape in tuple((k,) for k in n)
    return bool(ok_len and np.isfinite(a).all())


def check_request(req: PlanRequest) -> str | None:
    """Why a request cannot be planned (None when it can)."""
    if not isinstance(req, PlanRequest):
        return f"expected a PlanRequest, got {type(req).__name__}"
    if req.stance_side not in SIDE_SIGN:
        return f"stance_side {req.stance_side!r} is not left/right"
    if not _finite(req.stance_pose, 4):
        return f"stance_pose {req.stance_pose!r} is not 4 finite numbers"
    if req.goal is not None and not _finite(req.goal, (2, 3)):
        return f"goal {req.goal!r} is not 2 or 3 finite numbers"
    sw = req.swing
    if sw is not None:
        if sw.side not in SIDE_SIGN or sw.side == req.stance_side:
            return (
                f"swing side {sw.side!r} must be the other foot than the stance {req.stance_side!r}"
            )
        if not _finite(sw.xy, 2) or not _finite(sw.target, 4):
            return "swing xy / target are not finite"
        if not (
            isinstance(sw.remaining_s, int | float)
            and math.isfinite(sw.remaining_s)
            and sw.remaining_s >= 0
        ):
            return f"swing remaining_s {sw.remaining_s!r} is not a finite time >= 0"
    try:
        int(req.seed)
    except (TypeError, ValueError):
        return f"seed {req.seed!r} is not an integer"
    if not isinstance(req.hint, tuple) or len(req.hint) > 16:
        return "hint must be a tuple of at most 16 footsteps"
    for h in req.hint:
        if not (len(h) == 5 and h[0] in SIDE_SIGN and _finite(h[1:], 4)):
            return f"hint footstep {h!r} is not (side, x, y, z, yaw)"
    return None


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
    inv_res = geo[_G_INV_RES]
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


# ---------------------------------------------------------------------------------------------
# Compiled kernels. They all live in this file on purpose: numba's on-disk cache is invalidated by
# edits of the kernel's own source file only, not by edits of compiled functions it calls elsewhere.

# float node table columns
_X, _Y, _Z, _YAW, _C, _S, _SIDE, _NDX, _NDY, _NDYAW, _GX, _GY, _NEED, _CUM, _SAFE, _WSUP = range(16)
_NCOL = 16
# int node table columns: depth, parent, the depth-1 ancestor (first footstep), map region
_DEPTH, _PARENT, _FIRST, _REGION = range(4)
# the kernels' parameter vector: config constants (set once per planner) ...
(
    _Q_TURN,
    _Q_STRIDE,
    _Q_STEP_WIDTH,
    _Q_GOAL_TOL,
    _Q_PROGRESS_STEP,
    _Q_INV_SDX,
    _Q_INV_SLAT,
    _Q_INV_SYAW,
    _Q_PROGRESS_W,
    _Q_PREF_W,
    _Q_SUP_FLOOR,
    _Q_SUP_POWER,
    _Q_DX_MIN,
    _Q_DX_MAX,
    _Q_LAT_MIN,
    _Q_LAT_MAX,
    _Q_YAW_MAX,
    _Q_DZ_MAX,
    _Q_D2_MAX,
    _Q_CLEAR,
    _Q_YAW_LIM,
    _Q_SIG_DX,
    _Q_SIG_LAT,
    _Q_SIG_YAW,
    _Q_SIG_CHOICE,
    _Q_SIG_POS,
    _Q_YAW_PER_POS,
    _Q_BLEND_MAX,
    _Q_HL,
    _Q_HW,
    # ... and per plan
    _Q_AHEAD,
    _Q_ROOT_YAW,
    _Q_GOAL_X,
    _Q_GOAL_Y,
    _Q_GOAL_YAW,
    _Q_HEAD_X,
    _Q_HEAD_Y,
    _Q_SWING_LIMIT,
    _Q_SWING_X,
    _Q_SWING_Y,
    _Q_SWING_R2,
    _Q_N_REGION,
    _Q_REACH0,
    _Q_REACH1,
    _Q_REACH_SIG_YAW,
    _Q_REACH_LEAVE,
    _Q_FIRST_SAFE_W,
) = range(47)
_NQ = 47
# FootprintEvaluator.tables()'s geometry vector
_G_A00, _G_A01, _G_A10, _G_A11, _G_B0, _G_B1, _G_W, _G_UMAX, _G_VMAX, _G_MAP_YAW, _G_INV_RES = (
    range(11)
)
_NORMALS = np.random.default_rng(0x5EED).standard_normal(1 << 16)  # normal variates by table lookup
# the pose itself first, then offsets (dx, dy, dyaw) around it: where a hint footstep is looked for
_NEAR = np.array(
    [(0.0, 0.0, 0.0)]
    + [
        (dx, dy, da)
        for dx in (-0.012, -0.006, 0.0, 0.006, 0.012)
        for dy in (-0.012, -0.006, 0.0, 0.006, 0.012)
        for da in (-0.04, 0.0, 0.04)
        if (dx, dy, da) != (0.0, 0.0, 0.0)
    ]
)

# cache: compiled once into vision_pc/__pycache__; error_model "numpy": float division as IEEE (no
# ZeroDivisionError checks); nogil: other threads of the process (the bus) run during a plan
_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _wrap1(a: float) -> float:
    return a - _TWO_PI * math.floor((a + math.pi) * (1 / _TWO_PI))


@_jit
def _clamp(a: float, lo: float, hi: float) -> float:
    return lo if a < lo else (hi if a > hi else a)


@_jit
def _cell(geo, x: float, y: float) -> int:
    """Flat index of the padded grid cell under the world point (x, y) (clamped onto the grid)."""
    u = geo[_G_A00] * x + geo[_G_A01] * y + geo[_G_B0]
    v = geo[_G_A10] * x + geo[_G_A11] * y + geo[_G_B1]
    if not u >= 0.0:  # also NaN
        u = 0.0
    elif u > geo[_G_UMAX]:
        u = geo[_G_UMAX]
    if not v >= 0.0:
        v = 0.0
    elif v > geo[_G_VMAX]:
        v = geo[_G_VMAX]
    return int(v) * int(geo[_G_W]) + int(u)  # truncation == floor for u, v >= 0


@_jit
def _footprint(x, y, yaw, rid0, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre):
    """ValidityTest + Eq. 2 of one pose whose centre cell is of region `rid0` >= 0: (valid, score).

    FootprintEvaluator.footprints for one pose; it stops at the first cover point that fails. A
    centre on the map keeps every footprint point inside the padding (no clipping needed).
    """
    th = yaw - geo[_G_MAP_YAW]
    ct, st = math.cos(th), math.sin(th)
    u0 = geo[_G_A00] * x + geo[_G_A01] * y + geo[_G_B0]
    v0 = geo[_G_A10] * x + geo[_G_A11] * y + geo[_G_B1]
    w = int(geo[_G_W])
    for j in range(n_cover):
        k = int(v0 + ct * lv[j] + st * lu[j]) * w + int(u0 + ct * lu[j] - st * lv[j])
        if deep[k] != rid0:
            return False, 0.0
    score = w_centre
    for j in range(n_cover, len(lu)):
        k = int(v0 + ct * lv[j] + st * lu[j]) * w + int(u0 + ct * lu[j] - st * lv[j])
        if reg[k] == rid0:
            score += grade[k] * w_ring[j - n_cover]
    return True, score


@_jit
def _footprints_kernel(
    x, y, yaw, geo, reg, deep, grade, height, lu, lv, n_cover, w_ring, w_centre, ok, rid, z, score
):
    for i in range(len(x)):
        k = _cell(geo, x[i], y[i])
        r = reg[k]
        h = height[k]
        good, sc = False, 0.0
        if r >= 0 and h == h:
            good, sc = _footprint(
                x[i], y[i], yaw[i], r, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre
            )
        ok[i], score[i] = good, sc
        rid[i] = r if good else -1
        z[i] = h if good else np.nan


@_jit
def _prepare_node(T, j, q):
    """Per-node data for sampling node j's children: the nominal step and the progress direction."""
    x, y, yaw, side = T[j, _X], T[j, _Y], T[j, _YAW], T[j, _SIDE]
    c, s = math.cos(yaw), math.sin(yaw)
    T[j, _C], T[j, _S] = c, s
    turn, stride = q[_Q_TURN], q[_Q_STRIDE]
    if q[_Q_AHEAD] > 0:  # the forward-driven bias: straight along the root's heading
        ndyaw = _clamp(q[_Q_ROOT_YAW] - yaw, -turn, turn)
        step = stride
        T[j, _GX], T[j, _GY], T[j, _NEED] = q[_Q_HEAD_X], q[_Q_HEAD_Y], q[_Q_PROGRESS_STEP]
    else:  # toward the goal, seen from the feet's midpoint; its yaw near it
        hw = side * (q[_Q_STEP_WIDTH] / 2)
        ex = q[_Q_GOAL_X] - (x + s * hw)
        ey = q[_Q_GOAL_Y] - (y - c * hw)
        dist = math.sqrt(ex * ex + ey * ey)
        inv = 1.0 / max(dist, 1e-9)
        T[j, _GX], T[j, _GY] = (
            ex * inv,
            ey * inv,
        )  # direction in which the children's progress counts
        # arrived: within the tolerance, or within a stride with the goal already behind the feet
        # (walked past it: close the feet where they are, never turn round to step back onto it)
        arrived = dist < q[_Q_GOAL_TOL] or (dist < stride and ex * c + ey * s <= 0.0)
        T[j, _NEED] = 0.0 if arrived else min(dist, q[_Q_PROGRESS_STEP])
        gyaw = q[_Q_GOAL_YAW]
        if gyaw == gyaw and (dist < stride or arrived):
            head = _wrap1(gyaw - yaw)
        elif arrived:
            head = 0.0
        else:
            head = _wrap1(math.atan2(ey, ex) - yaw)
        ndyaw = _clamp(head, -turn, turn)
        hy = yaw + ndyaw
        step = _clamp(ex * math.cos(hy) + ey * math.sin(hy), 0.0, stride)
    ch, sh = math.cos(0.5 * ndyaw), math.sin(0.5 * ndyaw)
    lat = side * -q[_Q_STEP_WIDTH]  # the children are on the other side
    T[j, _NDX], T[j, _NDY], T[j, _NDYAW] = ch * step - sh * lat, sh * step + ch * lat, ndyaw


@_jit
def _insert_node(T, I, pw, q, j, sup, x, y, z, yaw, dx, dy, dyaw, safe, region):
    """Insert node j = (x, y, z, yaw), child of `sup`, reached by step (dx, dy, dyaw); its objective."""
    # the objective's bias terms: preference for the nominal step, progress toward the goal
    ex = (dx - T[sup, _NDX]) * q[_Q_INV_SDX]
    ey = (dy - T[sup, _NDY]) * q[_Q_INV_SLAT]
    ez = (dyaw - T[sup, _NDYAW]) * q[_Q_INV_SYAW]
    pref = math.exp(-0.5 * (ex * ex + ey * ey + ez * ez))
    adv = (x - T[sup, _X]) * T[sup, _GX] + (y - T[sup, _Y]) * T[sup, _GY]
    if q[_Q_AHEAD] > 0:
        prog = min(adv * (1 / q[_Q_PROGRESS_STEP]), 1.0)
    else:
        need = T[sup, _NEED]
        prog = min(adv / max(need, 1e-9), 1.0) if need > 0 else 1.0  # 1 at the goal
    prog = max(prog, -1.0)
    T[j, _X], T[j, _Y], T[j, _Z], T[j, _YAW] = x, y, z, yaw
    T[j, _SIDE] = -T[sup, _SIDE]
    T[j, _SAFE] = safe
    T[j, _CUM] = T[sup, _CUM] + safe + q[_Q_PROGRESS_W] * prog + q[_Q_PREF_W] * pref
    if sup == 0:  # the next landing is the one the robot commits to: its safety counts more
        T[j, _CUM] += q[_Q_FIRST_SAFE_W] * safe
    d = I[sup, _DEPTH] + 1
    w = q[_Q_SUP_FLOOR] + pref
    power = q[_Q_SUP_POWER]
    T[j, _WSUP] = (pw[d] if d < len(pw) else 0.0) * (w * w if power == 2.0 else w**power)
    I[j, _DEPTH], I[j, _PARENT], I[j, _REGION] = d, sup, region
    I[j, _FIRST] = j if sup == 0 else I[sup, _FIRST]
    _prepare_node(T, j, q)


@_jit
def _round(
    T,
    I,
    n,
    U,
    B,
    q,
    pw,
    uniform,
    normals,
    cw,
    stats,
    geo,
    box_row,
    bt,
    label,
    reg,
    deep,
    grade,
    height,
    lu,
    lv,
    n_cover,
    w_ring,
    w_centre,
):
    """One round of Algorithm 1: B candidates from the tree's n nodes; the new node count (-1: no
    node may be extended). Every candidate's support is drawn from the tree as it was at the start
    of the round, so going through them one by one builds the tree a batched round would."""
    # RandomSupportFootstep(T): cumulative weights
    acc = 0.0
    for j in range(n):
        acc += T[j, _WSUP]
        cw[j] = acc
    if acc <= 0:
        return -1
    cwn = cw[:n]
    n0 = n
    br = min(int(q[_Q_N_REGION]), B)
    r0, r1 = int(q[_Q_REACH0]), min(int(q[_Q_REACH1]), B)
    nb = bt.shape[1]
    cand = np.empty(nb, np.int64)  # reach proposals: the boxes within reach of the support
    reach_r = math.sqrt(q[_Q_D2_MAX])
    dx_min, dx_max, lat_min, lat_max = q[_Q_DX_MIN], q[_Q_DX_MAX], q[_Q_LAT_MIN], q[_Q_LAT_MAX]
    yaw_max, hl, hw, clear = q[_Q_YAW_MAX], q[_Q_HL], q[_Q_HW], q[_Q_CLEAR]
    swing_limit = q[_Q_SWING_LIMIT] > 0
    stats[0] += B
    for i in range(B):
        sup = np.searchsorted(cwn, U[0, i] * acc, side="right")
        if sup > n0 - 1:
            sup = n0 - 1
        sx, sy, syaw, c, s = T[sup, _X], T[sup, _Y], T[sup, _YAW], T[sup, _C], T[sup, _S]
        sn = -T[sup, _SIDE]
        g0 = normals[int(U[7, i] * 65535.999)]
        g1 = normals[int(U[8, i] * 65535.999)]
        g2 = normals[int(U[9, i] * 65535.999)]
        # RandomFootstep(q_sup): uniform over the box / nominal Gaussian / region-guided
        if uniform[i]:
            dx = dx_min + (dx_max - dx_min) * U[1, i]
            dy = sn * (lat_min + (lat_max - lat_min) * U[2, i])
            dyaw = yaw_max * (2.0 * U[3, i] - 1.0)
        else:
            dx = T[sup, _NDX] + q[_Q_SIG_DX] * g0
            dy = T[sup, _NDY] + q[_Q_SIG_LAT] * g1
            dyaw = T[sup, _NDYAW] + q[_Q_SIG_YAW] * g2
        x = sx + c * dx - s * dy
        y = sy + s * dx + c * dy
        if i < br:
            # the region under a random point around the nominal one, then a pose in its box
            ndx, ndy = T[sup, _NDX], T[sup, _NDY]
            px, py, pyaw = sx + c * ndx - s * ndy, sy + s * ndx + c * ndy, syaw + T[sup, _NDYAW]
            sig = q[_Q_SIG_CHOICE]
            g3 = normals[int(U[10, i] * 65535.999)]
            g4 = normals[int(U[11, i] * 65535.999)]
            row = box_row[reg[_cell(geo, px + sig * g3, py + sig * g4)] + 1]
            if row >= 0:
                bx, by, bth, cb, sb = bt[0, row], bt[1, row], bt[2, row], bt[3, row], bt[4, row]
                k = math.floor(
                    (pyaw - bth) * (1 / _HALF_PI) + 0.5
                )  # the box edge closest to the nominal yaw
                if int(k) & 1:  # the sole's long axis along the box's v
                    ru, rv = bt[7, row], bt[8, row]
                else:
                    ru, rv = bt[5, row], bt[6, row]
                ex, ey = px - bx, py - by
                # a quarter exactly at the box centre (the safest place on a convex stone), the
                # rest between it and the nominal point (clamped to fit), with noise; the yaw along
                # the box's edge, turned toward the nominal yaw for half of them
                u6 = U[6, i]
                exact = u6 < 0.25
                lam = 0.0 if exact else U[5, i]
                noise = 0.0 if exact else q[_Q_SIG_POS]
                qu = _clamp(cb * ex + sb * ey, -ru, ru)
                qv = _clamp(cb * ey - sb * ex, -rv, rv)
                blend = q[_Q_BLEND_MAX]
                qu = (lam * qu if ru < blend else qu) + noise * g0
                qv = (lam * qv if rv < blend else qv) + noise * g1
                al = bth + k * _HALF_PI
                mu = max(2.0 * u6 - 1.0, 0.0)
                lim = q[_Q_YAW_LIM]
                dyaw = (
                    _clamp(al + mu * mu * (pyaw - al) - syaw, -lim, lim)
                    + (noise * q[_Q_YAW_PER_POS]) * g2
                )
                x = bx + cb * qu - sb * qv
                y = by + sb * qu + cb * qv
                ex, ey = x - sx, y - sy
                dx = c * ex + s * ey
                dy = c * ey - s * ex
        elif i >= r0 and i < r1:
            # a region whose box comes within reach of the support (uniformly among them), the
            # sole along the box axis nearest the nominal yaw, uniformly at a point of the box's
            # room that the support's reachable box (dx, lateral) overlaps: a stone within reach
            # only at one end gets every proposal there
            nc = 0
            own = I[sup, _REGION] if U[5, i] < q[_Q_REACH_LEAVE] else -2
            for r in range(nb):
                if int(bt[15, r]) == own:
                    continue
                ex, ey = bt[0, r] - sx, bt[1, r] - sy
                if math.sqrt(ex * ex + ey * ey) - math.sqrt(bt[13, r] ** 2 + bt[14, r] ** 2) <= (
                    reach_r
                ):
                    cand[nc] = r
                    nc += 1
            if nc == 0:
                continue
            row = cand[min(int(U[4, i] * nc), nc - 1)]
            bx, by, bth, cb, sb = bt[0, row], bt[1, row], bt[2, row], bt[3, row], bt[4, row]
            pyaw = syaw + T[sup, _NDYAW]
            k = math.floor((pyaw - bth) * (1 / _HALF_PI) + 0.5)
            if int(k) & 1:
                ru, rv = bt[11, row], bt[12, row]
            else:
                ru, rv = bt[9, row], bt[10, row]
            if ru < 0.0 or rv < 0.0:
                continue  # the sole does not fit this way round
            # the reachable box (dx, lateral) less the soles' overlap: in front of the support
            # sole (dx past its length plus the clearance) or beside it (lateral past its width
            # plus the clearance), one of the two by turns; its corners' bounds in the box frame,
            # cut to the room
            if U[6, i] < 0.5:
                a_lo, a_hi = min(2.0 * hl + clear, dx_max), dx_max
                l_lo, l_hi = lat_min, lat_max
            else:
                a_lo, a_hi = dx_min, dx_max
                l_lo, l_hi = max(2.0 * hw + clear, lat_min), lat_max
            ulo, uhi, vlo, vhi = ru, -ru, rv, -rv
            for ci in range(4):
                pdx = a_lo if ci < 2 else a_hi
                pdy = sn * (l_lo if ci % 2 == 0 else l_hi)
                ex = sx + c * pdx - s * pdy - bx
                ey = sy + s * pdx + c * pdy - by
                pu, pv = cb * ex + sb * ey, cb * ey - sb * ex
                ulo, uhi = min(ulo, pu), max(uhi, pu)
                vlo, vhi = min(vlo, pv), max(vhi, pv)
            ulo, uhi = max(ulo, -ru), min(uhi, ru)
            vlo, vhi = max(vlo, -rv), min(vhi, rv)
            if ulo > uhi or vlo > vhi:
                continue  # no reachable part of this room
            qu = ulo + (uhi - ulo) * U[1, i]
            qv = vlo + (vhi - vlo) * U[2, i]
            # the sole along the box axis or turned toward the nominal yaw (a stone's axis need not
            # be the way on: along an arc the feet must keep turning), uniformly between the two
            lim = q[_Q_YAW_LIM]
            al = bth + k * _HALF_PI
            al += U[3, i] * _wrap1(pyaw - al)
            dyaw = _clamp(al - syaw + q[_Q_REACH_SIG_YAW] * g2, -lim, lim)
            x = bx + cb * qu - sb * qv
            y = by + sb * qu + cb * qv
            ex, ey = x - sx, y - sy
            dx = c * ex + s * ey
            dy = c * ey - s * ex
        # kinematic reachability (reachability.reachable, dz once z is known). The soles'
        # separation is taken on the support sole's axes only: a lower bound of the
        # separating-axis gap, so the test is slightly conservative
        lat = sn * dy
        if not (
            dx >= dx_min
            and dx <= dx_max
            and lat >= lat_min
            and lat <= lat_max
            and abs(dyaw) <= yaw_max
        ):
            continue
        ca, sa = abs(math.cos(dyaw)), abs(math.sin(dyaw))
        if max(abs(dx) - (hl + hl * ca + hw * sa), abs(dy) - (hw + hl * sa + hw * ca)) < clear:
            continue
        if swing_limit and sup == 0:
            ex, ey = x - q[_Q_SWING_X], y - q[_Q_SWING_Y]
            if ex * ex + ey * ey > q[_Q_SWING_R2]:
                continue
        stats[1] += 1
        # ValidityTest(q_rand, G): the sole centre first (cheap), then the whole footprint
        kc = _cell(geo, x, y)
        rid = label[kc]  # -1 where a sole cannot be centred
        if rid < 0:
            continue
        z = np.float64(height[kc])
        dz = z - T[sup, _Z]
        if not (dx * dx + dy * dy + dz * dz <= q[_Q_D2_MAX] and abs(dz) <= q[_Q_DZ_MAX]):
            continue
        stats[2] += 1
        yaw = syaw + dyaw
        ok, score = _footprint(
            x, y, yaw, rid, geo, reg, deep, grade, lu, lv, n_cover, w_ring, w_centre
        )
        if not ok:
            continue
        stats[3] += 1
        if i < br:
            stats[4] += 1
        _insert_node(T, I, pw, q, n, sup, x, y, z, yaw, dx, dy, dyaw, score, rid)
        n += 1
    return n


def footprints(pm: PreparedMap, x, y, yaw) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The planner's compiled ValidityTest + Eq. 2 for poses (N,): (valid, region id or -1, z or NaN,
    score or 0). The same definitions as `safety.validity_test` / `safety.safety_score`."""
    x, y, yaw = (np.ascontiguousarray(v, dtype=np.float64).reshape(-1) for v in (x, y, yaw))
    k = len(x)
    ok, rid, z, score = np.zeros(k, np.bool_), np.zeros(k, np.int64), np.zeros(k), np.zeros(k)
    _footprints_kernel(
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


class FootstepPlanner:
    """Algorithm 1 with a preallocated tree; `plan()` is the per-request call (not thread-safe).

    The tree is one (capacity, 16) float table (pose, side, the nominal step its children are
    sampled around, progress direction, objective, Eq. 2 score, support weight) plus one
    (capacity, 4) int table (depth, parent, depth-1 ancestor, region). Node data needed to sample
    children is computed once, when a node is inserted. Yaws are kept unwrapped inside the tree
    (wrapped on output).
    """

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg = cfg or PlannerConfig()
        cap = cfg.sample_budget_max + 2 + 16  # the budget, the root, the swing target and a hint
        self._t = np.zeros((cap, _NCOL))
        self._ti = np.zeros((cap, 4), np.int64)
        self._cw = np.zeros(cap)
        self._stats = np.zeros(5, np.int64)
        self._pow = cfg.depth_bias ** np.arange(cfg.max_footsteps + 1, dtype=float)
        self._pow[cfg.max_footsteps] = 0.0  # full-length paths are not extended
        b0 = cfg.batch_size
        self._n_region = round(
            cfg.p_region * b0
        )  # candidates [0, n_region) of a round: region-guided
        n_uni = round(
            cfg.p_uniform * b0
        )  # [n_region, n_region + n_uni): uniform; then reach-guided; the rest: nominal
        self._uniform = np.zeros(b0, np.bool_)
        self._uniform[self._n_region : self._n_region + n_uni] = True
        self._reach = (self._n_region + n_uni, self._n_region + n_uni + round(cfg.p_reach * b0))
        rc = cfg.reach
        q = self._q = np.zeros(_NQ)
        q[_Q_TURN] = cfg.turn_fraction * rc.dyaw_max_rad
        q[_Q_STRIDE], q[_Q_STEP_WIDTH], q[_Q_GOAL_TOL] = (
            cfg.stride_m,
            cfg.step_width_m,
            cfg.goal_tolerance_m,
        )
        q[_Q_PROGRESS_STEP] = cfg.progress_step_m
        q[_Q_INV_SDX], q[_Q_INV_SLAT] = 1 / cfg.sigma_dx_m, 1 / cfg.sigma_lateral_m
        q[_Q_INV_SYAW] = 1 / cfg.sigma_dyaw_rad
        q[_Q_PROGRESS_W], q[_Q_PREF_W] = cfg.progress_weight, cfg.preference_weight
        q[_Q_SUP_FLOOR], q[_Q_SUP_POWER] = cfg.support_pref_floor, cfg.support_pref_power
        q[_Q_DX_MIN], q[_Q_DX_MAX], q[_Q_LAT_MIN], q[_Q_LAT_MAX] = (
            rc.dx_min_m,
            rc.dx_max_m,
            rc.lateral_min_m,
            rc.lateral_max_m,
        )
        q[_Q_YAW_MAX], q[_Q_DZ_MAX], q[_Q_D2_MAX] = (
            rc.dyaw_max_rad,
            rc.dz_max_m,
            rc.distance_max_m**2,
        )
        q[_Q_CLEAR], q[_Q_YAW_LIM] = rc.sole_clearance_m, 0.95 * rc.dyaw_max_rad
        q[_Q_SIG_DX], q[_Q_SIG_LAT], q[_Q_SIG_YAW] = (
            cfg.sigma_dx_m,
            cfg.sigma_lateral_m,
            cfg.sigma_dyaw_rad,
        )
        q[_Q_SIG_CHOICE], q[_Q_SIG_POS] = cfg.region_choice_sigma_m, cfg.region_sigma_m
        q[_Q_YAW_PER_POS] = cfg.region_sigma_yaw_rad / cfg.region_sigma_m
        q[_Q_BLEND_MAX] = cfg.region_blend_max_slack_m
        q[_Q_REACH_SIG_YAW] = cfg.reach_sigma_yaw_rad
        q[_Q_REACH_LEAVE] = cfg.reach_leave_p
        q[_Q_FIRST_SAFE_W] = cfg.first_safety_weight
        q[_Q_HL], q[_Q_HW] = rc.sole_length_m / 2, rc.sole_width_m / 2
        self._wide_planner: FootstepPlanner | None = None  # the controller's limits as reach
        self.collect_stats = (
            False  # put the candidates' count per stage into `last_stats` (debugging)
        )
        self.last_stats: dict[str, int] = {}

    # ---- helpers --------------------------------------------------------------------------
    def _fail(self, reason: str, t0: float, samples: int = 0, nodes: int = 0) -> Plan:
        return Plan((), (), samples, (time.perf_counter() - t0) * 1e3, reason, nodes)

    def _test_child(
        self, pm: PreparedMap, x: float, y: float, yaw: float, parent: int = 0, near: bool = False
    ) -> tuple[bool, float, float, int, tuple[float, float, float], float, float, float]:
        """ValidityTest + reachability of one pose from node `parent`: ok, z, safety, region, step,
        yaw, x, y. With `near` and the pose invalid, the safest valid pose within 1.2 cm and 0.04 rad
        (`_NEAR`): a footstep planned on an earlier map whose edge fell on another cell of this
        one is found again rather than lost."""
        r = self._t[parent]
        if near:
            xs, ys, yaws = x + _NEAR[:, 0], y + _NEAR[:, 1], yaw + _NEAR[:, 2]
        else:
            xs, ys, yaws = np.array([x]), np.array([y]), np.array([yaw])
        dx, dy, dyaw = relative_step(r[_X], r[_Y], r[_YAW], xs, ys, yaws)
        # continuous with the root's yaw, and bit-exact to the pose asked for when no turn wraps
        yaws = yaws + _TWO_PI * np.round((r[_YAW] + dyaw - yaws) / _TWO_PI)
        ok, rid, z, score = footprints(pm, xs, ys, yaws)
        dz = np.where(ok, z - r[_Z], np.inf)
        ok &= reachable(dx, dy, dyaw, dz, -r[_SIDE], self.cfg.reach)
        # the pose itself while it holds (a repeated request plans the same), else the safest nearby
        k = 0 if ok[0] or not near else int(np.argmax(np.where(ok, score, -1.0)))
        step = (float(dx[k]), float(dy[k]), float(dyaw[k]))
        return (
            bool(ok[k]),
            float(z[k]),
            float(score[k]),
            int(rid[k]),
            step,
            float(yaws[k]),
            float(xs[k]),
            float(ys[k]),
        )

    # ---- Algorithm 1 ----------------------------------------------------------------------
    def plan(self, grid: SteppableMap, req: PlanRequest) -> Plan:
        """Plan up to `max_footsteps` footsteps from `req` on `grid`. Never raises on bad input."""
        t0 = time.perf_counter()
        try:
            err = check_request(req)
        except Exception as e:  # noqa: BLE001 - malformed request objects of any kind
            err = f"malformed request ({e})"
        if err:
            return self._fail(f"{FAIL_BAD_REQUEST}: {err}", t0)
        if not isinstance(grid, SteppableMap) or grid.region.size == 0 or grid.is_empty:
            detail = getattr(grid, "reason", None) or "no steppable cell"
            return self._fail(f"{FAIL_EMPTY_MAP}: {detail}", t0)
        try:
            plan = self._plan(prepare_map(grid, self.cfg), req, t0)
        except (ValueError, TypeError, FloatingPointError, IndexError) as e:  # a malformed map
            return self._fail(f"{FAIL_EMPTY_MAP}: unusable map ({type(e).__name__}: {e})", t0)
        if plan.found or not self._needs_the_whole_envelope(req, plan):
            return plan
        # a swing with nowhere to land inside the planner's comfort region (its stone moved out
        # of it): the controller's own step limits, which the Step Data Buffer still enforces
        wide = self._wide()
        again = wide._plan(prepare_map(grid, wide.cfg), req, t0)
        if not again.found:
            return plan
        return dataclasses.replace(again, reason=None, wide=True)

    def _needs_the_whole_envelope(self, req: PlanRequest, plan: Plan) -> bool:
        """Mid-swing, a landing must be found: the swing cannot stop (a standing robot can)."""
        sw = req.swing
        return (
            self.cfg.wide_reach_mid_swing
            and sw is not None
            and sw.remaining_s >= self.cfg.wide_min_remaining_s
            and plan.failure in (FAIL_NO_VALID_SAMPLE, FAIL_BUDGET, FAIL_TIME)
        )

    def _wide(self) -> FootstepPlanner:
        if self._wide_planner is None:
            reach = ReachabilityConfig.of_limits(StepLimits())
            cfg = dataclasses.replace(self.cfg, reach=reach, wide_reach_mid_swing=False)
            self._wide_planner = FootstepPlanner(cfg)
        return self._wide_planner

    def _plan(self, pm: PreparedMap, req: PlanRequest, t0: float) -> Plan:
        cfg, rc = self.cfg, self.cfg.reach
        T, I, q = self._t, self._ti, self._q
        rng = np.random.default_rng(int(req.seed))
        deadline = t0 + cfg.time_budget_ms * 1e-3 if cfg.time_budget_ms > 0 else math.inf

        sx0, sy0, sz0, syaw0 = (float(v) for v in req.stance_pose)
        q[_Q_AHEAD] = (
            req.goal is None
        )  # then progress counts along the stance heading, a full step a footstep
        q[_Q_ROOT_YAW], q[_Q_HEAD_X], q[_Q_HEAD_Y] = syaw0, math.cos(syaw0), math.sin(syaw0)
        if req.goal is not None:
            g = [float(v) for v in req.goal]
            q[_Q_GOAL_X], q[_Q_GOAL_Y] = g[0], g[1]
            q[_Q_GOAL_YAW] = float(_wrap(g[2])) if len(g) == 3 else math.nan
        q[_Q_SWING_LIMIT] = 0.0
        q[_Q_N_REGION] = self._n_region if len(pm.boxes) else 0
        q[_Q_REACH0], q[_Q_REACH1] = self._reach if len(pm.boxes) else (0, 0)

        # T <- {q_init}
        T[0] = 0.0
        T[0, _X], T[0, _Y], T[0, _Z], T[0, _YAW] = sx0, sy0, sz0, syaw0
        T[0, _SIDE] = SIDE_SIGN[req.stance_side]
        T[0, _WSUP] = self._pow[0] * (cfg.support_pref_floor + 1.0) ** cfg.support_pref_power
        I[0] = (0, -1, -1, int(pm.evaluator.region_at(np.array([sx0]), np.array([sy0]))[0]))
        _prepare_node(T, 0, q)
        n, drawn, keep = 1, 0, -1
        sw = req.swing
        target_valid = None
        if sw is not None:
            drawn += 1
            tx, ty, _, tyaw = (float(v) for v in sw.target)
            ok, z, score, rid, (dx, dy, dyaw), tyaw, _, _ = self._test_child(pm, tx, ty, tyaw)
            if sw.trusted:  # unobserved here, planned on an earlier map: keep it as it is
                # its score on this map is that of a half-hidden sole: the hysteresis keeps it
                # whatever it was planned with (trusted is trusted)
                safe = max(score if ok else 0.0, cfg.keep_min_safety, sw.planned_safety or 0.0)
                if not ok:
                    z, rid = float(sw.target[2]), -1
                ok, score = True, safe
            target_valid = bool(ok)
            locked = sw.remaining_s < rc.retarget_lock_s
            if locked and not ok:
                return self._fail(
                    f"{FAIL_LOCKED_TARGET}: the landing target ({tx:.3f}, {ty:.3f}) is not valid "
                    f"on this map and only {sw.remaining_s:.3f} s remain",
                    t0,
                    drawn,
                    n,
                )
            if ok:
                keep = n
                _insert_node(T, I, self._pow, q, n, 0, tx, ty, z, tyaw, dx, dy, dyaw, score, rid)
                n += 1
                T[keep, _WSUP] *= (
                    cfg.keep_support_boost
                )  # grow its subtree first: it must reach full length
            if locked:
                T[0, _WSUP] = 0.0  # the first footstep cannot change: the root has no other child
            q[_Q_SWING_LIMIT] = T[0, _WSUP] > 0
            q[_Q_SWING_R2] = (rc.retarget_speed_max_mps * sw.remaining_s) ** 2
            q[_Q_SWING_X], q[_Q_SWING_Y] = float(sw.xy[0]), float(sw.xy[1])
        # the earlier plan's continuation, as far as it still holds on this map (warm start)
        parent = 0 if sw is None else keep
        for side, hx, hy, _, hyaw in req.hint:
            if parent < 0 or I[parent, _DEPTH] >= cfg.max_footsteps:
                break
            if SIDE_SIGN[side] != -T[parent, _SIDE]:
                break
            ok, z, score, rid, (dx, dy, dyaw), hyaw, hx, hy = self._test_child(
                pm, float(hx), float(hy), float(hyaw), parent, near=True
            )
            if not ok:
                break
            _insert_node(T, I, self._pow, q, n, parent, hx, hy, z, hyaw, dx, dy, dyaw, score, rid)
            parent, n = n, n + 1

        b0 = cfg.batch_size
        stats = self._stats
        stats[:] = 0
        timed_out = False
        budget = cfg.sample_budget
        while drawn < budget:
            if time.perf_counter() > deadline:
                timed_out = True
                break
            B = min(b0, budget - drawn)
            U = rng.random((12, b0))  # fixed-size draws: a larger budget extends the same tree
            drawn += B
            n_new = _round(
                T,
                I,
                n,
                U,
                B,
                q,
                self._pow,
                self._uniform,
                _NORMALS,
                self._cw,
                stats,
                pm.geo,
                pm.box_row,
                pm.proposal,
                pm.label,
                pm.region,
                pm.deep,
                pm.grade,
                pm.height,
                pm.lu,
                pm.lv,
                pm.n_cover,
                pm.w_ring,
                pm.w_centre,
            )
            if n_new < 0:
                break
            n = n_new
            if drawn >= budget and budget < cfg.sample_budget_max:
                # no full-length path yet: a hard place (a narrow beam, a stone within reach only
                # at one end) gets more samples, the rest keep the plain budget
                if I[:n, _DEPTH].max() < cfg.max_footsteps:
                    budget = min(budget + cfg.sample_budget, cfg.sample_budget_max)
        if self.collect_stats:
            self.last_stats = dict(
                zip(
                    ("drawn", "reachable", "prefilter", "valid", "valid_region"),
                    stats.tolist(),
                    strict=True,
                )
            )

        # FootstepPathCandidates(T) + BestFootstepPath: more footsteps first, then the objective
        if n == 1:
            return self._fail(
                f"{FAIL_NO_VALID_SAMPLE}: none of {drawn} samples was a valid footstep",
                t0,
                drawn,
                n,
            )
        depth = I[:n, _DEPTH]
        key = depth * 1e3 + T[:n, _CUM]
        if keep > 0 and T[keep, _SAFE] >= cfg.keep_min_safety:
            key += np.where(I[:n, _FIRST] == keep, cfg.keep_bonus, 0.0)
        key[0] = -np.inf
        best = int(np.argmax(key))
        nd = int(depth[best])
        if nd < cfg.min_footsteps:
            code = FAIL_TIME if timed_out else FAIL_BUDGET
            return self._fail(
                f"{code}: the best path has {nd} footstep(s) after {drawn} samples "
                f"(need {cfg.min_footsteps})",
                t0,
                drawn,
                n,
            )
        path = [best]
        while I[path[-1], _PARENT] > 0:
            path.append(int(I[path[-1], _PARENT]))
        path.reverse()
        P = T[path].tolist()
        steps = tuple(
            Footstep(SIDE_OF_SIGN[int(r[_SIDE])], r[_X], r[_Y], r[_Z], float(_wrap(r[_YAW])))
            for r in P
        )
        return Plan(
            steps,
            tuple(r[_SAFE] for r in P),
            drawn,
            (time.perf_counter() - t0) * 1e3,
            None,
            n,
            float(T[best, _CUM]),
            keep > 0 and path[0] == keep,
            tuple(int(I[j, _REGION]) for j in path),
            target_valid=target_valid,
        )


_PLANNERS: dict[PlannerConfig, FootstepPlanner] = {}


def plan_footsteps(
    grid: SteppableMap, request: PlanRequest, cfg: PlannerConfig | None = None
) -> Plan:
    """Plan footsteps on `grid` for `request` (paper Alg. 1); a failed `Plan` on bad input, never raises."""
    cfg = cfg or PlannerConfig()
    planner = _PLANNERS.get(cfg)
    if planner is None:
        if len(_PLANNERS) > 8:
            _PLANNERS.clear()
        planner = _PLANNERS[cfg] = FootstepPlanner(cfg)
    return planner.plan(grid, request)


def warm_up() -> float:
    """Compile every planner kernel now (or load it from numba's on-disk cache); seconds spent.

    The kernels are compiled on first use (numba, `cache=True`): with a cold cache that takes a few
    seconds, loading cached ones a few tenths. A process that must not stall its first plan (the
    vision node) calls this once at start: a plan from double support, then one mid-swing, on a
    small synthetic map, which runs every kernel with the argument types a real plan passes.
    """
    t0 = time.perf_counter()
    grid = ground_truth_map(
        [Block("floor", (0.3, 0.0, -0.05), (1.6, 0.8, 0.1))],
        (0.0, 0.0, 0.0),
        (-0.5, 1.1),
        (-0.5, 0.5),
        0.01,
    )
    planner = FootstepPlanner()
    first = planner.plan(grid, PlanRequest("right", (0.0, -0.1, 0.0, 0.0), seed=0))
    if not first.found:
        raise RuntimeError(f"planner warm-up plan failed: {first.reason}")
    f = first.footsteps[0]  # then re-plan mid-swing toward it (the swing target's kernels)
    swing = SwingState("left", (-0.1, 0.1), (f.x, f.y, f.z, f.yaw), 0.3)
    again = planner.plan(
        grid, PlanRequest("right", (0.0, -0.1, 0.0, 0.0), swing=swing, goal=(1.0, 0.0), seed=1)
    )
    if not again.found:
        raise RuntimeError(f"planner warm-up plan failed: {again.reason}")
    return time.perf_counter() - t0
