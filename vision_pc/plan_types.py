"""The planner's API types (paper §V): its config, a request (stance, swing, goal, hint), a plan,
the failure reasons, and the request check; `vision_pc.planner` plans."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from robot.side import SIDE_SIGN
from vision_pc.reachability import (
    ReachabilityConfig,
)
from vision_pc.safety import SafetyConfig

FAIL_BAD_REQUEST = "bad_request"
FAIL_EMPTY_MAP = "empty_map"
FAIL_NO_VALID_SAMPLE = "no_valid_sample"
FAIL_BUDGET = "budget_exhausted"
FAIL_TIME = "time_budget_exhausted"
FAIL_LOCKED_TARGET = "locked_target_invalid"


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
    # added to the objective of paths that keep the current target (docs/2026-12-21-moved-stone-landing.md)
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
