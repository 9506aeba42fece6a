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
compiled kernel, `sample_round` (numba, `cache=True`), that goes through the candidates one by one: the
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
All kernels live in `vision_pc/planner_kernels.py`: numba's cache notices edits of a kernel's own
file only.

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

import numpy as np

from robot.side import SIDE_OF_SIGN, SIDE_SIGN
from sim.course import Block
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.plan_types import (
    FAIL_BAD_REQUEST,
    FAIL_BUDGET,
    FAIL_EMPTY_MAP,
    FAIL_LOCKED_TARGET,
    FAIL_NO_VALID_SAMPLE,
    FAIL_TIME,
    Footstep,
    Plan,
    PlannerConfig,
    PlanRequest,
    SwingState,
    check_request,
)
from vision_pc.planner_kernels import (
    COL_CUM,
    COL_SAFE,
    COL_SIDE,
    COL_WSUP,
    COL_X,
    COL_Y,
    COL_YAW,
    COL_Z,
    ICOL_DEPTH,
    ICOL_FIRST,
    ICOL_PARENT,
    ICOL_REGION,
    N_COL,
    N_Q,
    NEAR,
    NORMALS,
    Q_AHEAD,
    Q_BLEND_MAX,
    Q_CLEAR,
    Q_D2_MAX,
    Q_DX_MAX,
    Q_DX_MIN,
    Q_DZ_MAX,
    Q_FIRST_SAFE_W,
    Q_GOAL_TOL,
    Q_GOAL_X,
    Q_GOAL_Y,
    Q_GOAL_YAW,
    Q_HEAD_X,
    Q_HEAD_Y,
    Q_HL,
    Q_HW,
    Q_INV_SDX,
    Q_INV_SLAT,
    Q_INV_SYAW,
    Q_LAT_MAX,
    Q_LAT_MIN,
    Q_N_REGION,
    Q_PREF_W,
    Q_PROGRESS_STEP,
    Q_PROGRESS_W,
    Q_REACH0,
    Q_REACH1,
    Q_REACH_LEAVE,
    Q_REACH_SIG_YAW,
    Q_ROOT_YAW,
    Q_SIG_CHOICE,
    Q_SIG_DX,
    Q_SIG_LAT,
    Q_SIG_POS,
    Q_SIG_YAW,
    Q_STEP_WIDTH,
    Q_STRIDE,
    Q_SUP_FLOOR,
    Q_SUP_POWER,
    Q_SWING_LIMIT,
    Q_SWING_R2,
    Q_SWING_X,
    Q_SWING_Y,
    Q_TURN,
    Q_YAW_LIM,
    Q_YAW_MAX,
    Q_YAW_PER_POS,
    insert_node,
    prepare_node,
    sample_round,
)
from vision_pc.prepared_map import PreparedMap, footprints, prepare_map
from vision_pc.reachability import (
    ReachabilityConfig,
    StepLimits,
    reachable,
    relative_step,
)

_TWO_PI = 2 * math.pi


def _wrap(a):
    """Angle(s) to [-pi, pi) (arithmetic only: cheaper than `%` on small arrays)."""
    return a - _TWO_PI * np.floor((a + math.pi) * (1 / _TWO_PI))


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
        self._t = np.zeros((cap, N_COL))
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
        q = self._q = np.zeros(N_Q)
        q[Q_TURN] = cfg.turn_fraction * rc.dyaw_max_rad
        q[Q_STRIDE], q[Q_STEP_WIDTH], q[Q_GOAL_TOL] = (
            cfg.stride_m,
            cfg.step_width_m,
            cfg.goal_tolerance_m,
        )
        q[Q_PROGRESS_STEP] = cfg.progress_step_m
        q[Q_INV_SDX], q[Q_INV_SLAT] = 1 / cfg.sigma_dx_m, 1 / cfg.sigma_lateral_m
        q[Q_INV_SYAW] = 1 / cfg.sigma_dyaw_rad
        q[Q_PROGRESS_W], q[Q_PREF_W] = cfg.progress_weight, cfg.preference_weight
        q[Q_SUP_FLOOR], q[Q_SUP_POWER] = cfg.support_pref_floor, cfg.support_pref_power
        q[Q_DX_MIN], q[Q_DX_MAX], q[Q_LAT_MIN], q[Q_LAT_MAX] = (
            rc.dx_min_m,
            rc.dx_max_m,
            rc.lateral_min_m,
            rc.lateral_max_m,
        )
        q[Q_YAW_MAX], q[Q_DZ_MAX], q[Q_D2_MAX] = (
            rc.dyaw_max_rad,
            rc.dz_max_m,
            rc.distance_max_m**2,
        )
        q[Q_CLEAR], q[Q_YAW_LIM] = rc.sole_clearance_m, 0.95 * rc.dyaw_max_rad
        q[Q_SIG_DX], q[Q_SIG_LAT], q[Q_SIG_YAW] = (
            cfg.sigma_dx_m,
            cfg.sigma_lateral_m,
            cfg.sigma_dyaw_rad,
        )
        q[Q_SIG_CHOICE], q[Q_SIG_POS] = cfg.region_choice_sigma_m, cfg.region_sigma_m
        q[Q_YAW_PER_POS] = cfg.region_sigma_yaw_rad / cfg.region_sigma_m
        q[Q_BLEND_MAX] = cfg.region_blend_max_slack_m
        q[Q_REACH_SIG_YAW] = cfg.reach_sigma_yaw_rad
        q[Q_REACH_LEAVE] = cfg.reach_leave_p
        q[Q_FIRST_SAFE_W] = cfg.first_safety_weight
        q[Q_HL], q[Q_HW] = rc.sole_length_m / 2, rc.sole_width_m / 2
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
        (`NEAR`): a footstep planned on an earlier map whose edge fell on another cell of this
        one is found again rather than lost."""
        r = self._t[parent]
        if near:
            xs, ys, yaws = x + NEAR[:, 0], y + NEAR[:, 1], yaw + NEAR[:, 2]
        else:
            xs, ys, yaws = np.array([x]), np.array([y]), np.array([yaw])
        dx, dy, dyaw = relative_step(r[COL_X], r[COL_Y], r[COL_YAW], xs, ys, yaws)
        # continuous with the root's yaw, and bit-exact to the pose asked for when no turn wraps
        yaws = yaws + _TWO_PI * np.round((r[COL_YAW] + dyaw - yaws) / _TWO_PI)
        ok, rid, z, score = footprints(pm, xs, ys, yaws)
        dz = np.where(ok, z - r[COL_Z], np.inf)
        ok &= reachable(dx, dy, dyaw, dz, -r[COL_SIDE], self.cfg.reach)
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
        q[Q_AHEAD] = (
            req.goal is None
        )  # then progress counts along the stance heading, a full step a footstep
        q[Q_ROOT_YAW], q[Q_HEAD_X], q[Q_HEAD_Y] = syaw0, math.cos(syaw0), math.sin(syaw0)
        if req.goal is not None:
            g = [float(v) for v in req.goal]
            q[Q_GOAL_X], q[Q_GOAL_Y] = g[0], g[1]
            q[Q_GOAL_YAW] = float(_wrap(g[2])) if len(g) == 3 else math.nan
        q[Q_SWING_LIMIT] = 0.0
        q[Q_N_REGION] = self._n_region if len(pm.boxes) else 0
        q[Q_REACH0], q[Q_REACH1] = self._reach if len(pm.boxes) else (0, 0)

        # T <- {q_init}
        T[0] = 0.0
        T[0, COL_X], T[0, COL_Y], T[0, COL_Z], T[0, COL_YAW] = sx0, sy0, sz0, syaw0
        T[0, COL_SIDE] = SIDE_SIGN[req.stance_side]
        T[0, COL_WSUP] = self._pow[0] * (cfg.support_pref_floor + 1.0) ** cfg.support_pref_power
        I[0] = (0, -1, -1, int(pm.evaluator.region_at(np.array([sx0]), np.array([sy0]))[0]))
        prepare_node(T, 0, q)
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
                insert_node(T, I, self._pow, q, n, 0, tx, ty, z, tyaw, dx, dy, dyaw, score, rid)
                n += 1
                T[keep, COL_WSUP] *= (
                    cfg.keep_support_boost
                )  # grow its subtree first: it must reach full length
            if locked:
                T[0, COL_WSUP] = (
                    0.0  # the first footstep cannot change: the root has no other child
                )
            q[Q_SWING_LIMIT] = T[0, COL_WSUP] > 0
            q[Q_SWING_R2] = (rc.retarget_speed_max_mps * sw.remaining_s) ** 2
            q[Q_SWING_X], q[Q_SWING_Y] = float(sw.xy[0]), float(sw.xy[1])
        # the earlier plan's continuation, as far as it still holds on this map (warm start)
        parent = 0 if sw is None else keep
        for side, hx, hy, _, hyaw in req.hint:
            if parent < 0 or I[parent, ICOL_DEPTH] >= cfg.max_footsteps:
                break
            if SIDE_SIGN[side] != -T[parent, COL_SIDE]:
                break
            ok, z, score, rid, (dx, dy, dyaw), hyaw, hx, hy = self._test_child(
                pm, float(hx), float(hy), float(hyaw), parent, near=True
            )
            if not ok:
                break
            insert_node(T, I, self._pow, q, n, parent, hx, hy, z, hyaw, dx, dy, dyaw, score, rid)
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
            n_new = sample_round(
                T,
                I,
                n,
                U,
                B,
                q,
                self._pow,
                self._uniform,
                NORMALS,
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
                if I[:n, ICOL_DEPTH].max() < cfg.max_footsteps:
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
        depth = I[:n, ICOL_DEPTH]
        key = depth * 1e3 + T[:n, COL_CUM]
        if keep > 0 and T[keep, COL_SAFE] >= cfg.keep_min_safety:
            key += np.where(I[:n, ICOL_FIRST] == keep, cfg.keep_bonus, 0.0)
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
        while I[path[-1], ICOL_PARENT] > 0:
            path.append(int(I[path[-1], ICOL_PARENT]))
        path.reverse()
        P = T[path].tolist()
        steps = tuple(
            Footstep(
                SIDE_OF_SIGN[int(r[COL_SIDE])],
                r[COL_X],
                r[COL_Y],
                r[COL_Z],
                float(_wrap(r[COL_YAW])),
            )
            for r in P
        )
        return Plan(
            steps,
            tuple(r[COL_SAFE] for r in P),
            drawn,
            (time.perf_counter() - t0) * 1e3,
            None,
            n,
            float(T[best, COL_CUM]),
            keep > 0 and path[0] == keep,
            tuple(int(I[j, ICOL_REGION]) for j in path),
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
