"""Sampling-based footstep planner (paper §V, Algorithm 1, Eq. 1–2).

Algorithm 1, batched:

    T <- {q_init}                                    root = the stance foot (or the locked target)
    repeat until the sample budget (or time budget) is spent, `batch_size` samples per round:
        q_sup  <- RandomSupportFootstep(T)           weight depth_bias**depth * (0.1 + pref)**2
        q_rand <- RandomFootstep(q_sup)              inside the reachable region (reachability.py)
        if ValidityTest(q_rand, G): connect, insert  footprint on one plane (safety.py)
    P <- FootstepPathCandidates(T)                   root-to-node paths
    return BestFootstepPath(P, G)                    more footsteps first, then the objective

The tree lives in preallocated numpy arrays; a round samples all its candidates at once and tests
them with two table lookups (the sole centre, then the footprint and the Eq. 2 test points). The
default is 4 rounds of 192 samples (a path of 4 footsteps needs 4 rounds). What a map needs once
(padded lookup grids, region boxes) is computed by `prepare_map` and cached on the map object.

**Sampling (RandomFootstep).** A mixture, each component inside the reachable region:
- the paper's *forward-driven bias*: a Gaussian around the nominal step (stride ahead, step width to
  the side), turned toward the goal when there is one (`goal` = x, y[, yaw]; without one, toward the
  stance foot's heading). Near the goal the nominal stride shrinks and the yaw turns to the goal's;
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
but when its stone moved it becomes invalid or unsafe and the target moves.

Deterministic for a given map, request (its `seed`) and config when `time_budget_ms` is 0; each
round draws its random numbers in fixed-size blocks, so a larger sample budget extends the same tree
(the best path never gets worse with more samples).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from vision_pc.grid import SteppableMap
from vision_pc.reachability import (
    SIDE_NAME,
    SIDE_SIGN,
    ReachabilityConfig,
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
    sample_budget: int = 768  # RandomFootstep draws per plan (deterministic termination)
    batch_size: int = 192  # draws per round
    time_budget_ms: float = 0.0  # > 0: also stop after this long (realtime cap; not deterministic)
    depth_bias: float = 3.0  # RandomSupportFootstep weight per node:
    support_pref_power: float = 2.0  # depth_bias**depth * (support_pref_floor + pref)**support_pref_power
    support_pref_floor: float = 0.1
    # forward-driven bias: the nominal step
    stride_m: float = 0.30  # nominal forward advance per footstep
    step_width_m: float = 0.20  # nominal lateral distance between consecutive footsteps
    turn_fraction: float = 0.75  # nominal yaw change toward the goal, as a fraction of dyaw_max
    sigma_dx_m: float = 0.12  # spread of the nominal proposal and width of the preference
    sigma_lateral_m: float = 0.08
    sigma_dyaw_rad: float = 0.20
    # sampling mixture (the rest is the nominal Gaussian)
    p_region: float = 0.5  # region-guided proposals
    p_uniform: float = 0.15  # uniform over the reachable box
    region_sigma_m: float = 0.004  # position noise of region-guided proposals
    region_sigma_yaw_rad: float = 0.02  # yaw noise of region-guided proposals
    region_margin_m: float = 0.03  # sole half-extents grown by this when fitting into a region's box
    region_blend_max_slack_m: float = 0.15  # blend toward the box centre only along tighter axes
    region_choice_sigma_m: float = 0.12  # regions are chosen by distance from the nominal point
    # objective
    progress_weight: float = 1.0  # per footstep, times min(1, advance toward the goal / progress_step_m)
    progress_step_m: float = 0.18  # advance per footstep that earns the full progress term
    goal_tolerance_m: float = 0.05  # closer than this to the goal, every footstep earns it
    preference_weight: float = 0.3  # per footstep, times the preference for the nominal step
    # mid-swing hysteresis
    keep_bonus: float = 0.5  # added to the objective of paths that keep the current target
    keep_min_safety: float = 0.6  # ... if the current target's own safety score is at least this
    keep_support_boost: float = 8.0  # its RandomSupportFootstep weight is this many times a sibling's

    def __post_init__(self) -> None:
        if not 1 <= self.min_footsteps <= self.max_footsteps <= 16:
            raise ValueError("need 1 <= min_footsteps <= max_footsteps <= 16")
        if self.sample_budget < 1 or self.batch_size < 1:
            raise ValueError("sample_budget and batch_size must be >= 1")
        if not (0 <= self.p_region and 0 <= self.p_uniform and self.p_region + self.p_uniform <= 1):
            raise ValueError("p_region, p_uniform must be >= 0 with a sum <= 1")
        if self.depth_bias <= 0 or self.time_budget_ms < 0:
            raise ValueError("depth_bias must be > 0 and time_budget_ms >= 0")
        if min(self.sigma_dx_m, self.sigma_lateral_m, self.sigma_dyaw_rad) <= 0:
            raise ValueError("sigma_* must be > 0")


@dataclass(frozen=True)
class SwingState:
    """The swinging foot during single support (world frame)."""

    side: str  # "left" / "right": the swinging foot
    xy: tuple[float, float]  # its current horizontal position [m]
    target: tuple[float, float, float, float]  # its current landing target x, y, z, yaw
    remaining_s: float  # swing time left [s]
    # the target's ground is outside the view of this map (unobserved, not unsafe): keep it valid
    trusted: bool = False


@dataclass(frozen=True)
class PlanRequest:
    """What the Motion PC asks for: plan from the stance foot (and the current swing, if any)."""

    stance_side: str  # "left" / "right": the foot on the ground that the first footstep is relative to
    stance_pose: tuple[float, float, float, float]  # x, y, z, yaw [m, rad] world
    swing: SwingState | None = None  # None in double support
    goal: tuple[float, ...] | None = None  # (x, y) or (x, y, yaw); None: walk ahead
    seed: int = 0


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

    @property
    def found(self) -> bool:
        return self.reason is None

    @property
    def failure(self) -> str | None:
        """The FAIL_* code without its detail."""
        return None if self.reason is None else self.reason.split(":", 1)[0]

    def as_array(self) -> np.ndarray:
        """(M, 5) rows side (+1 left, -1 right), x, y, z, yaw."""
        return np.array([[SIDE_SIGN[f.side], f.x, f.y, f.z, f.yaw] for f in self.footsteps], float).reshape(-1, 5)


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
            return f"swing side {sw.side!r} must be the other foot than the stance {req.stance_side!r}"
        if not _finite(sw.xy, 2) or not _finite(sw.target, 4):
            return "swing xy / target are not finite"
        if not (isinstance(sw.remaining_s, int | float) and math.isfinite(sw.remaining_s) and sw.remaining_s >= 0):
            return f"swing remaining_s {sw.remaining_s!r} is not a finite time >= 0"
    try:
        int(req.seed)
    except (TypeError, ValueError):
        return f"seed {req.seed!r} is not an integer"
    return None


_NO_BOXES = np.zeros((0, 6))


def region_boxes(grid: SteppableMap, min_area_m2: float) -> np.ndarray:
    """Oriented boxes of the map's regions: (R, 6) rows cx, cy, theta, half_u, half_v, region id.

    The minimum-area rectangle around each region's outline (rotating calipers: one side of it lies
    along an outline edge), all regions at once. theta is in [-pi/4, pi/4). Regions smaller than
    `min_area_m2` are left out.
    """
    regs = [r for r in grid.regions if r.n_cells * grid.resolution_m**2 >= min_area_m2 and len(r.outline_xy) >= 3]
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
    return np.stack([ct * uc - st * vc, st * uc + ct * vc, th, (umax[best] - umin[best]) / 2,
                     (vmax[best] - vmin[best]) / 2, np.array([r.id for r in regs], float)], -1)


@dataclass
class PreparedMap:
    """What the planner derives from one map, once: the footprint evaluator and the region boxes."""

    evaluator: FootprintEvaluator
    boxes: np.ndarray  # (R, 6) region_boxes rows
    box_row: np.ndarray  # region id + 1 -> row of `boxes`, -1 for none
    proposal: np.ndarray  # (9, R): cx, cy, theta, cos, sin, the sole's room along the box's u, v
    #                      when its long axis is along u, then when it is along v
    prepare_ms: float = 0.0


def prepare_map(grid: SteppableMap, cfg: PlannerConfig | None = None) -> PreparedMap:
    """Per-map preprocessing for the planner, cached on the map object (a map is not changed once built).

    A node can call this as soon as a map arrives so that the first plan request on it does not pay
    for it; `plan_footsteps` calls it anyway.
    """
    cfg = cfg or PlannerConfig()
    key = (cfg.safety, cfg.reach.sole_length_m, cfg.reach.sole_width_m, cfg.p_region > 0, cfg.region_margin_m)
    store = getattr(grid, "__dict__", None)
    cached = store.get("_planner_prepared") if store is not None else None
    if cached is not None and cached[0] == key and cached[1] is grid.regions and cached[2] is grid.region:
        return cached[3]
    t0 = time.perf_counter()
    ev = FootprintEvaluator(grid, cfg.safety, _layout_for(cfg.safety))
    sc = cfg.safety
    ev.centre_region(np.zeros(1), np.zeros(1), sc.sole_width_m / 2 + sc.inflation_m - ev.res)  # its label grid
    rc = cfg.reach
    boxes = region_boxes(grid, rc.sole_length_m * rc.sole_width_m) if cfg.p_region > 0 else _NO_BOXES
    max_id = max([r.id for r in grid.regions] + [int(grid.region.max()) if grid.region.size else -1])
    box_row = np.full(max(max_id, 0) + 2, -1, np.intp)  # every region id of the map + 1 is an index
    if len(boxes):
        box_row[boxes[:, 5].astype(np.intp) + 1] = np.arange(len(boxes))
    l2, w2 = rc.sole_length_m / 2 + cfg.region_margin_m, rc.sole_width_m / 2 + cfg.region_margin_m
    bx, by, th, hu, hv = boxes[:, :5].T
    room = np.maximum(np.stack([hu - l2, hv - w2, hu - w2, hv - l2]), 0.0)
    proposal = np.concatenate([np.stack([bx, by, th, np.cos(th), np.sin(th)]), room])
    pm = PreparedMap(ev, boxes, box_row, proposal, (time.perf_counter() - t0) * 1e3)
    if store is not None:
        store["_planner_prepared"] = (key, grid.regions, grid.region, pm)
    return pm


_LAYOUTS: dict[SafetyConfig, tuple] = {}


def _layout_for(sc: SafetyConfig) -> tuple:
    lay = _LAYOUTS.get(sc)
    if lay is None:
        lay = _LAYOUTS[sc] = evaluator_layout(sc)
    return lay


# node table columns
_X, _Y, _Z, _YAW, _C, _S, _SIDE, _NDX, _NDY, _NDYAW, _GX, _GY, _NEED, _CUM, _SAFE, _WSUP = range(16)
_NCOL = 16
_NORMALS = np.random.default_rng(0x5EED).standard_normal(1 << 16)  # normal variates by table lookup


class FootstepPlanner:
    """Algorithm 1 with a preallocated tree; `plan()` is the per-request call (not thread-safe).

    The tree is one (capacity, 16) float table (pose, side, the nominal step its children are
    sampled around, progress direction, objective, Eq. 2 score, support weight) plus int arrays
    (parent, depth, depth-1 ancestor, region). Node data needed to sample children is computed
    once, when a node is inserted. Yaws are kept unwrapped inside the tree (wrapped on output).
    """

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg = cfg or PlannerConfig()
        cap = cfg.sample_budget + 2
        self._t = np.zeros((cap, _NCOL))
        self._depth = np.zeros(cap, np.intp)
        self._parent = np.zeros(cap, np.intp)
        self._first = np.zeros(cap, np.intp)
        self._region = np.zeros(cap, np.int16)
        self._pow = cfg.depth_bias ** np.arange(cfg.max_footsteps + 1, dtype=float)
        self._pow[cfg.max_footsteps] = 0.0  # full-length paths are not extended
        sc = cfg.safety
        self._prefilter_edge_m = sc.sole_width_m / 2 + sc.inflation_m
        b0 = cfg.batch_size
        self._n_region = round(cfg.p_region * b0)  # candidates [0, n_region) of a round: region-guided
        n_uni = round(cfg.p_uniform * b0)  # [n_region, n_region + n_uni): uniform; the rest: nominal
        self._uniform = np.zeros(b0, bool)
        self._uniform[self._n_region:self._n_region + n_uni] = True
        self._goal: tuple[float, float, float] = (0.0, 0.0, math.nan)
        self._ahead = True  # no goal: walk along the stance foot's heading
        self.collect_stats = False  # count candidates per stage into `last_stats` (debugging)
        self.last_stats: dict[str, int] = {}

    # ---- helpers --------------------------------------------------------------------------
    def _fail(self, reason: str, t0: float, samples: int = 0, nodes: int = 0) -> Plan:
        return Plan((), (), samples, (time.perf_counter() - t0) * 1e3, reason, nodes)

    def _prepare(self, lo: int, hi: int) -> None:
        """Per-node data for sampling the children of nodes [lo, hi): the nominal step and progress."""
        cfg = self.cfg
        t = self._t[lo:hi]
        x, y, yaw, side = t[:, _X], t[:, _Y], t[:, _YAW], t[:, _SIDE]
        c, s = np.cos(yaw), np.sin(yaw)
        t[:, _C], t[:, _S] = c, s
        turn = cfg.turn_fraction * cfg.reach.dyaw_max_rad
        if self._ahead:  # the forward-driven bias: straight along the root's heading
            ndyaw = np.minimum(np.maximum(self._t[0, _YAW] - yaw, -turn), turn)
            step = cfg.stride_m
        else:  # toward the goal, seen from the feet's midpoint; its yaw near it
            gx, gy, gyaw = self._goal
            hw = side * (cfg.step_width_m / 2)
            ex = gx - (x + s * hw)
            ey = gy - (y - c * hw)
            dist = np.sqrt(ex * ex + ey * ey)
            inv = 1.0 / np.maximum(dist, 1e-9)
            t[:, _GX], t[:, _GY] = ex * inv, ey * inv  # direction in which the children's progress counts
            t[:, _NEED] = np.where(dist < cfg.goal_tolerance_m, 0.0, np.minimum(dist, cfg.progress_step_m))
            head = _wrap(np.arctan2(ey, ex) - yaw)
            if gyaw == gyaw:
                head = np.where(dist < cfg.stride_m, _wrap(gyaw - yaw), head)
            ndyaw = np.minimum(np.maximum(head, -turn), turn)
            hy = yaw + ndyaw
            step = np.minimum(np.maximum(ex * np.cos(hy) + ey * np.sin(hy), 0.0), cfg.stride_m)
        ch, sh = np.cos(0.5 * ndyaw), np.sin(0.5 * ndyaw)
        lat = side * -cfg.step_width_m  # the children are on the other side
        ndx, ndy = ch * step - sh * lat, sh * step + ch * lat
        t[:, _NDX], t[:, _NDY], t[:, _NDYAW] = ndx, ndy, ndyaw

    def _insert(self, n: int, sup, sp: np.ndarray, x, y, z, yaw, dx, dy, dyaw, safe, region) -> int:
        """Insert children (x, y, z, yaw) of nodes `sup` (whose table rows are `sp`); new node count."""
        cfg = self.cfg
        k = len(x)
        # the objective's bias terms: preference for the nominal step, progress toward the goal
        ex = (dx - sp[:, _NDX]) * (1 / cfg.sigma_dx_m)
        ey = (dy - sp[:, _NDY]) * (1 / cfg.sigma_lateral_m)
        ez = (dyaw - sp[:, _NDYAW]) * (1 / cfg.sigma_dyaw_rad)
        pref = np.exp(-0.5 * (ex * ex + ey * ey + ez * ez))
        adv = (x - sp[:, _X]) * sp[:, _GX] + (y - sp[:, _Y]) * sp[:, _GY]
        if self._ahead:
            prog = np.minimum(adv * (1 / cfg.progress_step_m), 1.0)
        else:
            need = sp[:, _NEED]
            prog = np.where(need > 0, np.minimum(adv / np.maximum(need, 1e-9), 1.0), 1.0)  # 1 at the goal
        np.maximum(prog, -1.0, out=prog)
        t = self._t[n:n + k]
        t[:, _X], t[:, _Y], t[:, _Z], t[:, _YAW] = x, y, z, yaw
        t[:, _SIDE] = -sp[:, _SIDE]
        t[:, _SAFE] = safe
        t[:, _CUM] = sp[:, _CUM] + safe + cfg.progress_weight * prog + cfg.preference_weight * pref
        depth = self._depth[sup] + 1
        self._depth[n:n + k] = depth
        w = cfg.support_pref_floor + pref
        t[:, _WSUP] = self._pow[depth] * (w * w if cfg.support_pref_power == 2.0 else w**cfg.support_pref_power)
        self._parent[n:n + k] = sup
        self._first[n:n + k] = np.where(sup == 0, np.arange(n, n + k), self._first[sup])
        self._region[n:n + k] = region
        self._prepare(n, n + k)
        return n + k

    def _test_root_child(self, ev: FootprintEvaluator, x: float, y: float, yaw: float
                         ) -> tuple[bool, float, float, int, tuple[float, float, float], float]:
        """ValidityTest + reachability of one pose from the root: ok, z, safety, region, step, yaw."""
        r = self._t[0]
        dx, dy, dyaw = (float(v) for v in relative_step(r[_X], r[_Y], r[_YAW], x, y, yaw))
        yaw = float(r[_YAW] + dyaw)  # continuous with the root's yaw
        xa, ya, yawa = np.array([x]), np.array([y]), np.array([yaw])
        rid, _, h = ev.centre(xa, ya)
        ok, score = ev.footprints(xa, ya, yawa, rid)
        dz = float(h[0]) - r[_Z] if np.isfinite(h[0]) else math.inf
        ok = bool(ok[0]) and bool(reachable(dx, dy, dyaw, dz, -r[_SIDE], self.cfg.reach))
        return ok, float(h[0]), float(score[0]), int(rid[0]), (dx, dy, dyaw), yaw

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
            return self._plan(prepare_map(grid, self.cfg), req, t0)
        except (ValueError, TypeError, FloatingPointError, IndexError) as e:  # a malformed map
            return self._fail(f"{FAIL_EMPTY_MAP}: unusable map ({type(e).__name__}: {e})", t0)

    def _plan(self, pm: PreparedMap, req: PlanRequest, t0: float) -> Plan:
        cfg, rc = self.cfg, self.cfg.reach
        T = self._t
        ev, box_row, bt = pm.evaluator, pm.box_row, pm.proposal
        nbox = len(pm.boxes)
        rng = np.random.default_rng(int(req.seed))
        deadline = t0 + cfg.time_budget_ms * 1e-3 if cfg.time_budget_ms > 0 else math.inf
        stats = dict.fromkeys(("drawn", "reachable", "prefilter", "valid", "valid_region"), 0)

        sx0, sy0, sz0, syaw0 = (float(v) for v in req.stance_pose)
        self._ahead = req.goal is None
        if self._ahead:  # progress counts along the stance foot's heading, a full step per footstep
            T[:, _GX], T[:, _GY], T[:, _NEED] = math.cos(syaw0), math.sin(syaw0), cfg.progress_step_m
        else:
            g = [float(v) for v in req.goal]
            self._goal = (g[0], g[1], float(_wrap(g[2])) if len(g) == 3 else math.nan)

        # T <- {q_init}
        T[0] = 0.0
        T[0, _X], T[0, _Y], T[0, _Z], T[0, _YAW] = sx0, sy0, sz0, syaw0
        T[0, _SIDE] = SIDE_SIGN[req.stance_side]
        T[0, _WSUP] = self._pow[0] * (cfg.support_pref_floor + 1.0) ** cfg.support_pref_power
        if self._ahead:
            T[0, _GX], T[0, _GY], T[0, _NEED] = math.cos(syaw0), math.sin(syaw0), cfg.progress_step_m
        self._parent[0], self._first[0], self._depth[0], self._region[0] = -1, -1, 0, -1
        self._prepare(0, 1)
        n, drawn, keep = 1, 0, -1
        sw = req.swing
        swing_r2, swx, swy = math.inf, 0.0, 0.0
        if sw is not None:
            drawn += 1
            tx, ty, _, tyaw = (float(v) for v in sw.target)
            ok, z, score, rid, (dx, dy, dyaw), tyaw = self._test_root_child(ev, tx, ty, tyaw)
            if not ok and sw.trusted:  # unobserved, planned on an earlier map: keep it as it is
                ok, z, score, rid = True, float(sw.target[2]), cfg.keep_min_safety, -1
            locked = sw.remaining_s < rc.retarget_lock_s
            if locked and not ok:
                return self._fail(f"{FAIL_LOCKED_TARGET}: the landing target ({tx:.3f}, {ty:.3f}) is not valid "
                                  f"on this map and only {sw.remaining_s:.3f} s remain", t0, drawn, n)
            if ok:
                keep = n
                a = np.array
                n = self._insert(n, np.zeros(1, np.intp), T[:1], a([tx]), a([ty]), a([z]), a([tyaw]), a([dx]),
                                 a([dy]), a([dyaw]), a([score]), a([rid]))
                T[keep, _WSUP] *= cfg.keep_support_boost  # grow its subtree first: it must reach full length
            if locked:
                T[0, _WSUP] = 0.0  # the first footstep cannot change: the root has no other child
            swing_r2 = (rc.retarget_speed_max_mps * sw.remaining_s) ** 2
            swx, swy = float(sw.xy[0]), float(sw.xy[1])
        swing_limit = sw is not None and T[0, _WSUP] > 0

        # constants of the loop
        b0 = cfg.batch_size
        hl, hw = rc.sole_length_m / 2, rc.sole_width_m / 2
        dx_lo, dx_span = rc.dx_min_m, rc.dx_max_m - rc.dx_min_m
        lat_lo, lat_span = rc.lateral_min_m, rc.lateral_max_m - rc.lateral_min_m
        dxmin, dxmax, latmin, latmax = rc.dx_min_m, rc.dx_max_m, rc.lateral_min_m, rc.lateral_max_m
        yaw_max, dz_max, d2_max, clear = rc.dyaw_max_rad, rc.dz_max_m, rc.distance_max_m**2, rc.sole_clearance_m
        yaw_lim = 0.95 * yaw_max
        sig_dx, sig_lat, sig_yaw = cfg.sigma_dx_m, cfg.sigma_lateral_m, cfg.sigma_dyaw_rad
        sig_choice, sig_pos = cfg.region_choice_sigma_m, cfg.region_sigma_m
        yaw_per_pos = cfg.region_sigma_yaw_rad / cfg.region_sigma_m
        blend_max = cfg.region_blend_max_slack_m
        edge_min = self._prefilter_edge_m - ev.res
        uniform = self._uniform
        n_region = self._n_region if nbox else 0
        timed_out = False
        while drawn < cfg.sample_budget:
            if time.perf_counter() > deadline:
                timed_out = True
                break
            B = min(b0, cfg.sample_budget - drawn)
            U = rng.random((12, b0))[:, :B]  # fixed-size draws: a larger budget extends the same tree
            drawn += B
            # RandomSupportFootstep(T)
            cw = np.cumsum(T[:n, _WSUP])
            if cw[-1] <= 0:
                break
            sup = np.searchsorted(cw, U[0] * cw[-1], side="right")
            np.minimum(sup, n - 1, out=sup)
            S = T[sup]
            sx, sy, syaw, c, s = S[:, _X], S[:, _Y], S[:, _YAW], S[:, _C], S[:, _S]
            sn = -S[:, _SIDE]
            # RandomFootstep(q_sup): nominal Gaussian / uniform over the box / region-guided
            G = _NORMALS[(U[7:12] * 65535.999).astype(np.intp)]
            uni = uniform[:B]
            dx = np.where(uni, dx_lo + dx_span * U[1], S[:, _NDX] + sig_dx * G[0])
            dy = np.where(uni, sn * (lat_lo + lat_span * U[2]), S[:, _NDY] + sig_lat * G[1])
            dyaw = np.where(uni, yaw_max * (2.0 * U[3] - 1.0), S[:, _NDYAW] + sig_yaw * G[2])
            x = sx + c * dx - s * dy
            y = sy + s * dx + c * dy
            br = min(n_region, B)
            if br:
                # the region under a random point around the nominal one, then a pose in its box
                Sr, cr, sr, syr = S[:br], c[:br], s[:br], syaw[:br]
                ndx, ndy = Sr[:, _NDX], Sr[:, _NDY]
                px, py, pyaw = sx[:br] + cr * ndx - sr * ndy, sy[:br] + sr * ndx + cr * ndy, syr + Sr[:, _NDYAW]
                row = box_row[ev.region_at(px + sig_choice * G[3, :br], py + sig_choice * G[4, :br]) + 1]
                bx, by, bth, cb, sb, rue, rve, ruo, rvo = bt[:, row]
                k = np.floor((pyaw - bth) * (1 / _HALF_PI) + 0.5)  # the box edge closest to the nominal yaw
                odd = (k.astype(np.intp) & 1).astype(bool)  # the sole's long axis along the box's v
                ru, rv = np.where(odd, ruo, rue), np.where(odd, rvo, rve)
                ex, ey = px - bx, py - by
                # a quarter exactly at the box centre (the safest place on a convex stone), the
                # rest between it and the nominal point (clamped to fit), with noise; the yaw along
                # the box's edge, turned toward the nominal yaw for half of them
                u6 = U[6, :br]
                exact = u6 < 0.25
                lam = np.where(exact, 0.0, U[5, :br])
                noise = np.where(exact, 0.0, sig_pos)
                qu = np.minimum(np.maximum(cb * ex + sb * ey, -ru), ru)
                qv = np.minimum(np.maximum(cb * ey - sb * ex, -rv), rv)
                qu = np.where(ru < blend_max, lam * qu, qu) + noise * G[0, :br]
                qv = np.where(rv < blend_max, lam * qv, qv) + noise * G[1, :br]
                al = bth + k * _HALF_PI
                mu = np.maximum(2.0 * u6 - 1.0, 0.0)
                ya = np.minimum(np.maximum(al + mu * mu * (pyaw - al) - syr, -yaw_lim), yaw_lim)
                ya += (noise * yaw_per_pos) * G[2, :br]
                has = row >= 0
                xr = np.where(has, bx + cb * qu - sb * qv, x[:br])
                yr = np.where(has, by + sb * qu + cb * qv, y[:br])
                x[:br], y[:br] = xr, yr
                dyaw[:br] = np.where(has, ya, dyaw[:br])
                ex, ey = xr - sx[:br], yr - sy[:br]
                dx[:br] = cr * ex + sr * ey
                dy[:br] = cr * ey - sr * ex
            # kinematic reachability (reachability.reachable, inlined; dz once z is known). The
            # soles' separation is taken on the support sole's axes only: a lower bound of the
            # separating-axis gap, so the test is slightly conservative
            lat = sn * dy
            ok = (dx >= dxmin) & (dx <= dxmax) & (lat >= latmin) & (lat <= latmax) & (np.abs(dyaw) <= yaw_max)
            ca, sa = np.abs(np.cos(dyaw)), np.abs(np.sin(dyaw))
            gap = np.maximum(np.abs(dx) - (hl + hl * ca + hw * sa), np.abs(dy) - (hw + hl * sa + hw * ca))
            ok &= gap >= clear
            if swing_limit:
                ok &= (sup != 0) | ((x - swx) ** 2 + (y - swy) ** 2 <= swing_r2)
            idx = np.flatnonzero(ok)
            if self.collect_stats:
                stats["drawn"] += B
                stats["reachable"] += idx.size
            if idx.size == 0:
                continue
            # ValidityTest(q_rand, G): the sole centre first (cheap), then the whole footprint
            xi, yi, dxi, dyi = x[idx], y[idx], dx[idx], dy[idx]
            rid, h = ev.centre_region(xi, yi, edge_min)  # -1 where a sole cannot be centred
            dz = h - S[idx, _Z]
            ok2 = (rid >= 0) & (dxi * dxi + dyi * dyi + dz * dz <= d2_max) & (np.abs(dz) <= dz_max)
            sel = np.flatnonzero(ok2)
            if self.collect_stats:
                stats["prefilter"] += sel.size
            if sel.size == 0:
                continue
            idx = idx[sel]
            yawi = syaw[idx] + dyaw[idx]
            valid, score = ev.footprints(xi[sel], yi[sel], yawi, rid[sel])
            good = np.flatnonzero(valid)
            if self.collect_stats:
                stats["valid"] += good.size
                stats["valid_region"] += int((idx[good] < br).sum())
            if good.size == 0:
                continue
            ig, sg = idx[good], sel[good]
            n = self._insert(n, sup[ig], S[ig], x[ig], y[ig], h[sg], yawi[good], dx[ig], dy[ig], dyaw[ig],
                             score[good], rid[sg])
        self.last_stats = stats

        # FootstepPathCandidates(T) + BestFootstepPath: more footsteps first, then the objective
        if n == 1:
            return self._fail(f"{FAIL_NO_VALID_SAMPLE}: none of {drawn} samples was a valid footstep", t0, drawn, n)
        key = self._depth[:n] * 1e3 + T[:n, _CUM]
        if keep > 0 and T[keep, _SAFE] >= cfg.keep_min_safety:
            key += np.where(self._first[:n] == keep, cfg.keep_bonus, 0.0)
        key[0] = -np.inf
        best = int(np.argmax(key))
        nd = int(self._depth[best])
        if nd < cfg.min_footsteps:
            code = FAIL_TIME if timed_out else FAIL_BUDGET
            return self._fail(f"{code}: the best path has {nd} footstep(s) after {drawn} samples "
                              f"(need {cfg.min_footsteps})", t0, drawn, n)
        path = [best]
        while self._parent[path[-1]] > 0:
            path.append(int(self._parent[path[-1]]))
        path.reverse()
        P = T[path].tolist()
        steps = tuple(Footstep(SIDE_NAME[int(r[_SIDE])], r[_X], r[_Y], r[_Z], float(_wrap(r[_YAW]))) for r in P)
        return Plan(steps, tuple(r[_SAFE] for r in P), drawn, (time.perf_counter() - t0) * 1e3,
                    None, n, float(T[best, _CUM]), keep > 0 and path[0] == keep,
                    tuple(int(self._region[j]) for j in path))


_PLANNERS: dict[PlannerConfig, FootstepPlanner] = {}


def plan_footsteps(grid: SteppableMap, request: PlanRequest, cfg: PlannerConfig | None = None) -> Plan:
    """Plan footsteps on `grid` for `request` (paper Alg. 1); a failed `Plan` on bad input, never raises."""
    cfg = cfg or PlannerConfig()
    planner = _PLANNERS.get(cfg)
    if planner is None:
        if len(_PLANNERS) > 8:
            _PLANNERS.clear()
        planner = _PLANNERS[cfg] = FootstepPlanner(cfg)
    return planner.plan(grid, request)
