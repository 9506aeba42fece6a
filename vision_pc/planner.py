"""Sampling-based footstep planner (paper §V, Algorithm 1, Eq. 1–2).

Algorithm 1, batched:

    T <- {q_init}                                    root = the stance foot (or the locked target)
    repeat until the sample budget (or time budget) is spent, `batch_size` samples per round:
        q_sup  <- RandomSupportFootstep(T)           nodes drawn with weight depth_bias**depth
        q_rand <- RandomFootstep(q_sup)              inside the reachable region (reachability.py)
        if ValidityTest(q_rand, G): connect, insert  footprint on one plane (safety.py)
    P <- FootstepPathCandidates(T)                   root-to-node paths
    return BestFootstepPath(P, G)                    more footsteps first, then the objective

The tree lives in preallocated numpy arrays; a round samples all its candidates at once and tests
them with two table lookups (the sole centre, then the footprint and the Eq. 2 test points).

**Sampling (RandomFootstep).** A mixture, each component inside the reachable region:
- the paper's *forward-driven bias*: a Gaussian around the nominal step (stride ahead, step width to
  the side), turned toward the goal when there is one (`goal` = x, y[, yaw]; without one, toward the
  stance foot's heading). Near the goal the nominal stride shrinks and the yaw turns to the goal's;
- uniform over the whole reachable box (keeps the search complete);
- beyond the paper: *region-guided* proposals. A random steppable region's oriented box is
  estimated from its outline; the sole is aligned with the box (the edge direction closest to the
  nominal yaw) and placed between the box centre and the nominal point (clamped to fit), plus a
  little noise. Without these, tight stones (a 0.22 m sole on a 0.26 m stone) are hit by well under
  1 % of uniform samples. `p_region = 0` gives the plain paper sampler.

**Objective (BestFootstepPath).** Paths are ranked by number of footsteps first (up to
`max_footsteps`), then by `sum(safety_m) + preference_weight * sum(pref_m)`: Eq. 2's safety score
(each footstep's in [0, 1]) plus a preference `pref_m = exp(-d^2 / 2)` for steps close to the nominal
one, `d` the distance in (dx, lateral, dyaw) scaled by the `sigma_*`. The preference is flat near
the nominal step, so among the places on one stone the safety score decides (the footsteps land at
stone centres, paper §VII-A), while between stepping forward and stepping back onto the big safe
start platform the preference decides (progress).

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
    batch_size: int = 128  # draws per round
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
    preference_weight: float = 1.0
    # mid-swing hysteresis
    keep_bonus: float = 0.3  # added to the objective of paths that keep the current target
    keep_min_safety: float = 0.6  # ... if the current target's own safety score is at least this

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


def region_boxes(grid: SteppableMap, min_area_m2: float) -> np.ndarray:
    """Oriented boxes of the map's regions: (R, 5) rows cx, cy, theta, half_u, half_v (world frame).

    The minimum-area rectangle around each region's outline (rotating calipers: one side of it lies
    along an outline edge), all regions at once. theta is in [-pi/4, pi/4). Regions smaller than
    `min_area_m2` are left out.
    """
    outs = [r.outline_xy for r in grid.regions
            if r.n_cells * grid.resolution_m**2 >= min_area_m2 and len(r.outline_xy) >= 3]
    if not outs:
        return np.zeros((0, 5))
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
                     (vmax[best] - vmin[best]) / 2], -1)


class FootstepPlanner:
    """Algorithm 1 with a preallocated tree; `plan()` is the per-request call (not thread-safe).

    Per node the tree keeps its pose, side, depth, parent, Eq. 2 score and objective, and what its
    children are sampled from (nominal step, support weight, region-choice weights), computed once
    when the node is inserted. Yaws are kept unwrapped inside the tree (wrapped on output).
    """

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg = cfg or PlannerConfig()
        cap = cfg.sample_budget + 2
        self._cap = cap
        (self._x, self._y, self._z, self._yaw, self._c, self._s, self._sidef, self._cum, self._safe,
         self._wsup, self._ndx, self._ndy, self._ndyaw, self._px, self._py, self._pyaw) = np.empty((16, cap))
        self._depth = np.empty(cap, np.intp)
        self._parent, self._first = np.empty(cap, np.intp), np.empty(cap, np.intp)
        self._region = np.empty(cap, np.int16)
        self._rcw = np.empty((cap, 8))  # cumulative region-choice weights (grown with the map)
        self._pow = cfg.depth_bias ** np.arange(cfg.max_footsteps + 1, dtype=float)
        self._pow[cfg.max_footsteps] = 0.0  # full-length paths are not extended
        sc = cfg.safety
        self._layout = evaluator_layout(sc)
        self._prefilter_edge_m = sc.sole_width_m / 2 + sc.inflation_m
        b0 = cfg.batch_size
        self._n_region = round(cfg.p_region * b0)  # candidates [0, n_region) of a round: region-guided
        n_uni = round(cfg.p_uniform * b0)  # [n_region, n_region + n_uni): uniform; the rest: nominal
        self._uniform = np.zeros(b0, bool)
        self._uniform[self._n_region:self._n_region + n_uni] = True
        self._uniform_if_no_regions = np.zeros(b0, bool)
        self._uniform_if_no_regions[:n_uni] = True
        self.collect_stats = False  # count candidates per stage into `last_stats` (debugging)
        self.last_stats: dict[str, int] = {}

    # ---- helpers --------------------------------------------------------------------------
    def _fail(self, reason: str, t0: float, samples: int = 0, nodes: int = 0) -> Plan:
        return Plan((), (), samples, (time.perf_counter() - t0) * 1e3, reason, nodes)

    def _prepare(self, lo: int, hi: int, pref, goal: tuple[float, float, float], boxes: np.ndarray) -> None:
        """Per-node data for sampling the children of nodes [lo, hi): nominal step and weights."""
        cfg = self.cfg
        sl = slice(lo, hi)
        x, y, yaw, side = self._x[sl], self._y[sl], self._yaw[sl], self._sidef[sl]
        c, s = np.cos(yaw), np.sin(yaw)
        self._c[sl], self._s[sl] = c, s
        # the forward-driven bias: a nominal step toward the goal, seen from the feet's midpoint
        hw = side * (cfg.step_width_m / 2)
        ex = goal[0] - (x + s * hw)
        ey = goal[1] - (y - c * hw)
        head = _wrap(np.arctan2(ey, ex) - yaw)
        if goal[2] == goal[2]:  # a goal yaw: turn to it near the goal
            head = np.where(ex * ex + ey * ey < cfg.stride_m**2, _wrap(goal[2] - yaw), head)
        turn = cfg.turn_fraction * cfg.reach.dyaw_max_rad
        ndyaw = np.minimum(np.maximum(head, -turn), turn)
        hy = yaw + ndyaw
        step = np.minimum(np.maximum(ex * np.cos(hy) + ey * np.sin(hy), 0.0), cfg.stride_m)
        ch, sh = np.cos(ndyaw / 2), np.sin(ndyaw / 2)
        lat = side * -cfg.step_width_m  # the children are on the other side
        ndx, ndy = ch * step - sh * lat, sh * step + ch * lat
        self._ndx[sl], self._ndy[sl], self._ndyaw[sl] = ndx, ndy, ndyaw
        px, py = x + c * ndx - s * ndy, y + s * ndx + c * ndy
        self._px[sl], self._py[sl], self._pyaw[sl] = px, py, hy
        self._wsup[sl] = self._pow[self._depth[sl]] * (cfg.support_pref_floor + pref) ** cfg.support_pref_power
        if len(boxes):
            # region choice: by the distance of each region's box from the nominal point
            bx, by, cb, sb, bu, bv = self._box_choice
            dx, dy = px[:, None] - bx, py[:, None] - by
            du = np.maximum(np.abs(cb * dx + sb * dy) - bu, 0.0)
            dv = np.maximum(np.abs(cb * dy - sb * dx) - bv, 0.0)
            wr = np.exp((du * du + dv * dv) * (-0.5 / cfg.region_choice_sigma_m**2))
            np.cumsum(wr + 1e-9, axis=1, out=self._rcw[sl, : len(boxes)])

    def _insert(self, n: int, sup, x, y, z, yaw, safe, pref, region, goal, boxes) -> int:
        """Insert len(x) children of nodes `sup`; returns the new node count."""
        k = len(x)
        sl = slice(n, n + k)
        self._x[sl], self._y[sl], self._z[sl], self._yaw[sl] = x, y, z, yaw
        self._sidef[sl] = -self._sidef[sup]
        self._parent[sl] = sup
        self._depth[sl] = self._depth[sup] + 1
        self._safe[sl] = safe
        self._cum[sl] = self._cum[sup] + safe + self.cfg.preference_weight * pref
        self._first[sl] = np.where(sup == 0, np.arange(n, n + k), self._first[sup])
        self._region[sl] = region
        self._prepare(n, n + k, pref, goal, boxes)
        return n + k

    def _preference(self, dx, dy, dyaw, sup) -> np.ndarray:
        """exp(-d^2/2), d = scaled distance of the steps from their supports' nominal steps."""
        cfg = self.cfg
        ex = (dx - self._ndx[sup]) * (1 / cfg.sigma_dx_m)
        ey = (dy - self._ndy[sup]) * (1 / cfg.sigma_lateral_m)
        ez = (dyaw - self._ndyaw[sup]) * (1 / cfg.sigma_dyaw_rad)
        return np.exp(-0.5 * (ex * ex + ey * ey + ez * ez))

    def _test_root_child(self, ev: FootprintEvaluator, x: float, y: float, yaw: float
                         ) -> tuple[bool, float, float, int, float, float]:
        """ValidityTest + reachability of one pose from the root: ok, z, safety, region, pref, yaw."""
        dx, dy, dyaw = relative_step(self._x[0], self._y[0], self._yaw[0], x, y, yaw)
        yaw = float(self._yaw[0] + dyaw)  # continuous with the root's yaw
        xa, ya, yawa = np.array([x]), np.array([y]), np.array([yaw])
        rid, _, h = ev.centre(xa, ya)
        ok, score = ev.footprints(xa, ya, yawa, rid)
        dz = float(h[0]) - self._z[0] if np.isfinite(h[0]) else math.inf
        ok = bool(ok[0]) and bool(reachable(dx, dy, dyaw, dz, -self._sidef[0], self.cfg.reach))
        pref = float(self._preference(dx, dy, dyaw, 0))
        return ok, float(h[0]), float(score[0]), int(rid[0]), pref, yaw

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
            return self._plan(grid, req, t0)
        except (ValueError, TypeError, FloatingPointError, IndexError) as e:  # a malformed map
            return self._fail(f"{FAIL_EMPTY_MAP}: unusable map ({type(e).__name__}: {e})", t0)

    def _plan(self, grid: SteppableMap, req: PlanRequest, t0: float) -> Plan:
        cfg, rc = self.cfg, self.cfg.reach
        ev = FootprintEvaluator(grid, cfg.safety, self._layout)
        boxes = region_boxes(grid, rc.sole_length_m * rc.sole_width_m) if cfg.p_region > 0 else np.zeros((0, 5))
        nbox = len(boxes)
        if nbox:
            if nbox > self._rcw.shape[1]:
                self._rcw = np.empty((self._cap, max(nbox, 2 * self._rcw.shape[1])))
            bt = boxes.T
            self._box_choice = (bt[0], bt[1], np.cos(bt[2]), np.sin(bt[2]), bt[3], bt[4])
        rng = np.random.default_rng(int(req.seed))
        deadline = t0 + cfg.time_budget_ms * 1e-3 if cfg.time_budget_ms > 0 else math.inf
        stats = dict.fromkeys(("drawn", "reachable", "prefilter", "valid", "valid_region"), 0)

        sx0, sy0, sz0, syaw0 = (float(v) for v in req.stance_pose)
        if req.goal is None:  # walk ahead: a far goal straight along the stance foot's heading
            goal = (sx0 + 1e3 * math.cos(syaw0), sy0 + 1e3 * math.sin(syaw0), math.nan)
        else:
            g = [float(v) for v in req.goal]
            goal = (g[0], g[1], float(_wrap(g[2])) if len(g) == 3 else math.nan)

        # T <- {q_init}
        self._x[0], self._y[0], self._z[0], self._yaw[0] = sx0, sy0, sz0, syaw0
        self._sidef[0] = SIDE_SIGN[req.stance_side]
        self._parent[0], self._first[0], self._depth[0] = -1, -1, 0
        self._cum[0] = self._safe[0] = 0.0
        self._region[0] = -1
        self._prepare(0, 1, 1.0, goal, boxes)
        n, drawn, keep = 1, 0, -1
        sw = req.swing
        swing_r2, swx, swy = math.inf, 0.0, 0.0
        if sw is not None:
            drawn += 1
            tx, ty, _, tyaw = (float(v) for v in sw.target)
            ok, z, score, rid, pref, tyaw = self._test_root_child(ev, tx, ty, tyaw)
            locked = sw.remaining_s < rc.retarget_lock_s
            if locked and not ok:
                return self._fail(f"{FAIL_LOCKED_TARGET}: the landing target ({tx:.3f}, {ty:.3f}) is not valid "
                                  f"on this map and only {sw.remaining_s:.3f} s remain", t0, drawn, n)
            if ok:
                keep = n
                n = self._insert(n, np.zeros(1, np.intp), [tx], [ty], [z], [tyaw], [score], np.array([pref]),
                                 [rid], goal, boxes)
            if locked:
                self._wsup[0] = 0.0  # the first footstep cannot change: the root has no other child
            swing_r2 = (rc.retarget_speed_max_mps * sw.remaining_s) ** 2
            swx, swy = float(sw.xy[0]), float(sw.xy[1])
        swing_limit = sw is not None and self._wsup[0] > 0

        b0 = cfg.batch_size
        l2, w2 = rc.sole_length_m / 2 + cfg.region_margin_m, rc.sole_width_m / 2 + cfg.region_margin_m
        d2_max = rc.distance_max_m**2
        yaw_lim = 0.95 * rc.dyaw_max_rad
        uniform = self._uniform if nbox else self._uniform_if_no_regions
        edge_min = self._prefilter_edge_m - ev.res
        timed_out = False
        while drawn < cfg.sample_budget:
            if time.perf_counter() > deadline:
                timed_out = True
                break
            B = min(b0, cfg.sample_budget - drawn)
            U = rng.random((8, b0))  # fixed-size draws: a larger budget extends the same tree
            drawn += B
            # RandomSupportFootstep(T)
            cw = np.cumsum(self._wsup[:n])
            if cw[-1] <= 0:
                break
            sup = np.minimum(np.searchsorted(cw, U[0, :B] * cw[-1], side="right"), n - 1)
            sx, sy, syaw = self._x[sup], self._y[sup], self._yaw[sup]
            c, s, sn = self._c[sup], self._s[sup], -self._sidef[sup]
            # RandomFootstep(q_sup): nominal Gaussian / uniform box / region-guided
            u1, u2, u3, u4 = U[1, :B], U[2, :B], U[3, :B], U[4, :B]
            rad = np.sqrt(-2.0 * np.log1p(-u1))
            t = _TWO_PI * u2
            g0, g1 = rad * np.cos(t), rad * np.sin(t)
            g2 = np.sqrt(-2.0 * np.log1p(-u3)) * np.cos(_TWO_PI * u4)
            uni = uniform[:B]
            dx = np.where(uni, rc.dx_min_m + (rc.dx_max_m - rc.dx_min_m) * u1, self._ndx[sup] + cfg.sigma_dx_m * g0)
            dy = sn * np.where(uni, rc.lateral_min_m + (rc.lateral_max_m - rc.lateral_min_m) * u2,
                               sn * self._ndy[sup] + cfg.sigma_lateral_m * g1)
            dyaw = np.where(uni, rc.dyaw_max_rad * (2 * u3 - 1), self._ndyaw[sup] + cfg.sigma_dyaw_rad * g2)
            x = sx + c * dx - s * dy
            y = sy + s * dx + c * dy
            br = min(self._n_region, B) if nbox else 0
            if br:
                sr = sup[:br]
                rcw = self._rcw[sr, :nbox]
                r = (rcw < (U[5, :br] * rcw[:, -1])[:, None]).sum(1)
                bx, by, bth, bu, bv = bt[:, r]
                pyaw = self._pyaw[sr]
                k = np.floor((pyaw - bth) * (1 / _HALF_PI) + 0.5)
                al = bth + k * _HALF_PI  # the box edge direction closest to the nominal yaw
                odd = (k.astype(np.intp) & 1).astype(bool)
                hu, hv = np.where(odd, bv, bu), np.where(odd, bu, bv)
                ca, sa = np.cos(al), np.sin(al)
                ex, ey = self._px[sr] - bx, self._py[sr] - by
                slu, slv = np.maximum(hu - l2, 0.0), np.maximum(hv - w2, 0.0)
                qu = np.minimum(np.maximum(ca * ex + sa * ey, -slu), slu)
                qv = np.minimum(np.maximum(ca * ey - sa * ex, -slv), slv)
                lam = U[6, :br]
                qu = np.where(slu < cfg.region_blend_max_slack_m, lam * qu, qu) + cfg.region_sigma_m * g0[:br]
                qv = np.where(slv < cfg.region_blend_max_slack_m, lam * qv, qv) + cfg.region_sigma_m * g1[:br]
                xr, yr = bx + ca * qu - sa * qv, by + sa * qu + ca * qv
                mu = np.maximum(2.0 * U[7, :br] - 1.0, 0.0)
                syr = syaw[:br]
                ya = al + mu * mu * (pyaw - al) - syr
                ya = np.minimum(np.maximum(ya, -yaw_lim), yaw_lim) + cfg.region_sigma_yaw_rad * g2[:br]
                x[:br], y[:br], dyaw[:br] = xr, yr, ya
                ex, ey, cr, sr_ = xr - sx[:br], yr - sy[:br], c[:br], s[:br]
                dx[:br] = cr * ex + sr_ * ey
                dy[:br] = cr * ey - sr_ * ex
            # kinematic reachability (dz and the 3-D distance once z is known)
            ok = reachable(dx, dy, dyaw, 0.0, sn, rc)
            if swing_limit:
                ok &= (sup != 0) | ((x - swx) ** 2 + (y - swy) ** 2 <= swing_r2)
            idx = np.flatnonzero(ok)
            if self.collect_stats:
                stats["drawn"] += B
                stats["reachable"] += idx.size
            if idx.size == 0:
                continue
            # ValidityTest(q_rand, G): the sole centre first (cheap), then the whole footprint
            xi, yi, si = x[idx], y[idx], sup[idx]
            rid, ed, h = ev.centre(xi, yi)
            dz = h - self._z[si]
            dxi, dyi = dx[idx], dy[idx]
            ok2 = (ed >= edge_min) & (dxi * dxi + dyi * dyi + dz * dz <= d2_max) & (np.abs(dz) <= rc.dz_max_m)
            sel = np.flatnonzero(ok2)
            if self.collect_stats:
                stats["prefilter"] += sel.size
            if sel.size == 0:
                continue
            idx, rid, h, si = idx[sel], rid[sel], h[sel], si[sel]
            yawi = syaw[idx] + dyaw[idx]
            valid, score = ev.footprints(x[idx], y[idx], yawi, rid)
            good = np.flatnonzero(valid)
            if self.collect_stats:
                stats["valid"] += good.size
                stats["valid_region"] += int((idx[good] < br).sum())
            if good.size == 0:
                continue
            ig, sg = idx[good], si[good]
            pref = self._preference(dx[ig], dy[ig], dyaw[ig], sg)
            n = self._insert(n, sg, x[ig], y[ig], h[good], yawi[good], score[good], pref, rid[good], goal, boxes)
        self.last_stats = stats

        # FootstepPathCandidates(T) + BestFootstepPath: more footsteps first, then the objective
        if n == 1:
            return self._fail(f"{FAIL_NO_VALID_SAMPLE}: none of {drawn} samples was a valid footstep", t0, drawn, n)
        key = self._depth[:n] * 1e3 + self._cum[:n]
        if keep > 0 and self._safe[keep] >= cfg.keep_min_safety:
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
        steps = tuple(Footstep(SIDE_NAME[int(self._sidef[j])], float(self._x[j]), float(self._y[j]),
                               float(self._z[j]), float(_wrap(self._yaw[j]))) for j in path)
        return Plan(steps, tuple(float(self._safe[j]) for j in path), drawn, (time.perf_counter() - t0) * 1e3,
                    None, n, float(self._cum[best]), keep > 0 and path[0] == keep,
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
