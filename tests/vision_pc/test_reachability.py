"""Reachable region of a support footstep (paper §V, Fig. 4-a): limits, sole separation, checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from robot.sole import sole_corners
from shared.config import ConfigError, load
from vision_pc.plan_types import PlannerConfig
from vision_pc.reachability import (
    ReachabilityConfig,
    StepLimits,
    reachable,
    relative_step,
    retarget_violations,
    sole_separation,
    step_to_world,
    step_violations,
)


def test_planner_region_is_inside_the_controllers_limits():
    lim, rc = StepLimits(), PlannerConfig().reach
    assert rc.violations_of(lim) == []
    assert lim.dx_min_m <= rc.dx_min_m < rc.dx_max_m <= lim.dx_max_m
    assert lim.lateral_min_m <= rc.lateral_min_m < rc.lateral_max_m <= lim.lateral_max_m
    assert rc.dyaw_max_rad <= lim.dyaw_max_rad and rc.dz_max_m <= lim.dz_max_m
    assert rc.distance_max_m <= lim.distance_max_m and rc.sole_clearance_m >= lim.sole_clearance_m
    assert (
        rc.retarget_speed_max_mps <= lim.retarget_speed_max_mps
        and rc.retarget_lock_s >= lim.retarget_lock_s
    )


@pytest.mark.parametrize(
    "change",
    [
        {"dx_max_m": 0.5},
        {"lateral_min_m": 0.05},
        {"dyaw_max_rad": 0.5},
        {"sole_clearance_m": 0.0},
        {"retarget_lock_s": 0.05},
    ],
)
def test_a_region_beyond_the_controllers_limits_is_refused(change):
    with pytest.raises(ValueError):
        ReachabilityConfig(**change)
    with pytest.raises(ConfigError):
        load(PlannerConfig, {"reach": change})


def test_in_line_stepping_on_a_beam_is_reachable():
    rc = ReachabilityConfig()
    # right foot 5 cm right of a beam's axis, next left foot 5 cm left of it, one stride ahead
    assert reachable(0.30, 0.10, 0.0, 0.0, +1, rc)
    assert not reachable(0.10, 0.10, 0.0, 0.0, +1, rc)  # soles would overlap
    assert not reachable(0.30, -0.10, 0.0, 0.0, +1, rc)  # a left foot to the right of the right one


def test_relative_step_round_trip():
    rng = np.random.default_rng(1)
    sx, sy, syaw = rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50), rng.uniform(-3, 3, 50)
    dx, dy, dyaw = rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.5, 0.5, 50), rng.uniform(-1, 1, 50)
    x, y, yaw = step_to_world(sx, sy, syaw, dx, dy, dyaw)
    rdx, rdy, rdyaw = relative_step(sx, sy, syaw, x, y, yaw)
    np.testing.assert_allclose(np.stack([rdx, rdy, rdyaw]), np.stack([dx, dy, dyaw]), atol=1e-12)


def _rect_points(x, y, yaw, n=25):
    """Dense points filling a sole rectangle (edges included)."""
    u, v = np.meshgrid(np.linspace(-0.11, 0.11, n), np.linspace(-0.065, 0.065, n))
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([x + c * u - s * v, y + s * u + c * v], -1).reshape(-1, 2)


def _inside(pts, x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    d = pts - [x, y]
    u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(u) <= 0.11) & (np.abs(v) <= 0.065)


@settings(max_examples=300, deadline=None)
@given(st.floats(-0.45, 0.45), st.floats(-0.35, 0.35), st.floats(-1.0, 1.0))
def test_sole_separation_is_a_lower_bound_of_the_distance(dx, dy, dyaw):
    gap = float(sole_separation(dx, dy, dyaw))
    a, b = _rect_points(0, 0, 0), _rect_points(dx, dy, dyaw)
    if gap > 0:  # disjoint, and no closer than the gap
        assert not _inside(b, 0, 0, 0).any() and not _inside(a, dx, dy, dyaw).any()
        ca, cb = sole_corners(0, 0, 0), sole_corners(dx, dy, dyaw)
        edge_a = np.concatenate([np.linspace(ca[i], ca[(i + 1) % 4], 60) for i in range(4)])
        edge_b = np.concatenate([np.linspace(cb[i], cb[(i + 1) % 4], 60) for i in range(4)])
        dmin = np.sqrt(((edge_a[:, None] - edge_b[None]) ** 2).sum(-1)).min()
        assert dmin >= gap - 2e-3
    elif gap < -0.01:  # clearly overlapping: some point of one is inside the other
        assert _inside(b, 0, 0, 0).any() or _inside(a, dx, dy, dyaw).any()


def limit_margin(dx, dy, dyaw, dz, side_new, rc):
    """How far a step is from the nearest limit of `rc` (0: exactly on one)."""
    lat = side_new * dy
    gap = float(sole_separation(dx, dy, dyaw, rc.sole_length_m, rc.sole_width_m))
    return min(
        abs(dx - rc.dx_min_m),
        abs(dx - rc.dx_max_m),
        abs(lat - rc.lateral_min_m),
        abs(lat - rc.lateral_max_m),
        abs(abs(dyaw) - rc.dyaw_max_rad),
        abs(abs(dz) - rc.dz_max_m),
        abs(math.sqrt(dx * dx + dy * dy + dz * dz) - rc.distance_max_m),
        abs(gap - rc.sole_clearance_m),
    )


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-0.3, 0.5),
    st.floats(-0.45, 0.45),
    st.floats(-0.6, 0.6),
    st.floats(-0.25, 0.25),
    st.sampled_from(["left", "right"]),
)
@example(0.0, 0.16, 0.0, 0.0, "left").via("a step next to a limit: soles 3 cm apart, 2 cm needed")
def test_reachable_agrees_with_the_scalar_check(dx, dy, dyaw, dz, side):
    rc = ReachabilityConfig()
    # exactly on a limit (e.g. soles exactly `sole_clearance_m` apart), the world-frame round trip of
    # the scalar check decides the tie by rounding: no answer is the right one there
    assume(limit_margin(dx, dy, dyaw, dz, 1 if side == "left" else -1, rc) > 1e-9)
    prev_side = "right" if side == "left" else "left"
    x, y, yaw = (float(v) for v in step_to_world(0.3, -0.2, 0.4, dx, dy, dyaw))
    violations = step_violations(
        (prev_side, 0.3, -0.2, 0.05, 0.4), (side, x, y, 0.05 + dz, yaw), rc
    )
    ok = bool(reachable(dx, dy, dyaw, dz, 1 if side == "left" else -1, rc))
    assert ok == (violations == []), violations


def test_step_violations_name_what_is_wrong():
    prev = ("right", 0.0, -0.1, 0.0, 0.0)
    assert step_violations(prev, ("left", 0.3, 0.1, 0.0, 0.0)) == []
    assert any("alternate" in v for v in step_violations(prev, ("right", 0.3, -0.3, 0.0, 0.0)))
    assert any("dx" in v for v in step_violations(prev, ("left", 0.5, 0.1, 0.0, 0.0)))
    assert any("dz" in v for v in step_violations(prev, ("left", 0.3, 0.1, 0.25, 0.0)))
    assert any("dyaw" in v for v in step_violations(prev, ("left", 0.3, 0.1, 0.0, 0.6)))
    assert any("closer" in v for v in step_violations(prev, ("left", 0.1, 0.0, 0.0, 0.0)))
    assert step_violations(prev, ("left", math.nan, 0.1, 0.0, 0.0)) == ["not finite"]


def test_retarget_limits():
    lim = StepLimits()
    assert (
        retarget_violations((0, 0), (0.3, 0.1), (0.3, 0.1), 0.01, lim) == []
    )  # unchanged: always fine
    assert retarget_violations(
        (0, 0), (0.3, 0.1), (0.32, 0.1), 0.05, lim
    )  # moved with < 0.08 s left
    assert retarget_violations((0, 0), (0.3, 0.1), (0.32, 0.1), 0.2, lim) == []  # 0.34 m / 0.2 s
    assert retarget_violations((0, 0), (0.3, 0.1), (0.5, 0.1), 0.1, lim)  # 0.51 m / 0.1 s > 3 m/s
