"""Footstep planner (paper §V, Algorithm 1, Eq. 1–2): properties over random maps, reference search,
safety choice, narrow beam, goals, mid-swing re-planning, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robot.sole import sole_corners
from sim.course import Block
from sim.courses import narrow_path
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.plan_types import (
    FAIL_BAD_REQUEST,
    FAIL_EMPTY_MAP,
    FAIL_LOCKED_TARGET,
    FAIL_TIME,
    PlannerConfig,
    PlanRequest,
    SwingState,
)
from vision_pc.planner import FootstepPlanner, plan_footsteps, warm_up
from vision_pc.planner_bench import STANCE, bench_planner, random_stones
from vision_pc.planner_bench import reference_path as bench_reference_path
from vision_pc.prepared_map import _strip_margins, footprints, prepare_map
from vision_pc.reachability import (
    ReachabilityConfig,
    StepLimits,
    reachable,
    relative_step,
    retarget_violations,
    step_violations,
)
from vision_pc.safety import SafetyConfig, safety_score, validity_test

CFG = PlannerConfig()
X_RANGE, Y_RANGE = (-0.30, 1.70), (-0.50, 0.50)
# the test maps: a little roomier stones than the benchmark's smallest (see the reference test)
STONES = {"size_x_m": (0.27, 0.36), "size_y_m": (0.21, 0.28)}


def slab(bid, cx, cy, sx, sy, top=0.0, yaw=0.0):
    return Block(bid, (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)


def stones_map(seed, pose=(0.0, 0.0, 0.0), **kw):
    blocks = random_stones(seed, **{**STONES, **kw})
    return blocks, ground_truth_map(blocks, pose, X_RANGE, Y_RANGE, 0.01)


def req(seed=0, **kw):
    side, pose = STANCE
    return PlanRequest(kw.pop("stance_side", side), kw.pop("stance_pose", pose), seed=seed, **kw)


def check_plan(grid, request, plan, cfg=CFG):
    """Every footstep valid on `grid`, inside both the planner's and the controller's step limits."""
    assert plan.found, plan.reason
    assert cfg.min_footsteps <= len(plan.footsteps) <= cfg.max_footsteps
    assert len(plan.safety) == len(plan.footsteps) == len(plan.regions)
    prev = (request.stance_side, *request.stance_pose)
    for f, score, region in zip(plan.footsteps, plan.safety, plan.regions, strict=True):
        ok, rid, z = validity_test(grid, [f.x], [f.y], [f.yaw], cfg.safety)
        assert ok[0] and rid[0] == region and z[0] == pytest.approx(f.z)
        assert 0.0 < score <= 1.0 and -math.pi <= f.yaw < math.pi
        assert step_violations(prev, tuple(f), cfg.reach) == []
        assert step_violations(prev, tuple(f), StepLimits()) == []
        prev = tuple(f)


# ---------------------------------------------------------------------------------------------
# properties


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.integers(0, 10_000),
    st.integers(0, 2**31 - 1),
    st.floats(-0.4, 0.4),
    st.sampled_from(["left", "right"]),
    st.sampled_from([None, (1.5, 0.0), (0.6, 0.8, 1.0)]),
    st.sampled_from([(0.0, 0.0, 0.0), (0.05, -0.1, 0.3)]),
)
def test_every_footstep_is_valid_and_reachable(map_seed, seed, yaw, side, goal, map_pose):
    _, grid = stones_map(map_seed, map_pose)
    y = -0.1 if side == "right" else 0.1
    request = PlanRequest(side, (-0.1, y, 0.0, yaw), goal=goal, seed=seed)
    plan = plan_footsteps(grid, request)
    assert CFG.sample_budget <= plan.samples <= CFG.sample_budget_max
    if not plan.found:  # the terrain may offer nothing from a turned, shifted stance
        assert plan.failure in ("budget_exhausted", "no_valid_sample") and plan.footsteps == ()
        return
    check_plan(grid, request, plan)
    assert plan.nodes > len(plan.footsteps)


def cells_under(grid, f, grow):
    ii, jj = np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij")
    xy = grid.cells_to_world(ii, jj)
    c, s = math.cos(f.yaw), math.sin(f.yaw)
    d = xy - [f.x, f.y]
    u, v = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    inside = (np.abs(u) <= 0.11 + grow) & (np.abs(v) <= 0.065 + grow)
    return grid.region[inside]


@pytest.mark.parametrize("map_seed", range(6))
def test_planned_soles_are_on_one_plane_cell_by_cell(map_seed):
    _, grid = stones_map(map_seed)
    plan = plan_footsteps(grid, req(map_seed))
    assert plan.found
    for f, region in zip(plan.footsteps, plan.regions, strict=True):
        under = cells_under(grid, f, CFG.safety.inflation_m)
        assert under.size > 0 and (under == region).all()


def test_deterministic_and_seeded():
    _, grid = stones_map(3)
    a, b = plan_footsteps(grid, req(5)), FootstepPlanner(CFG).plan(grid, req(5))
    assert a.footsteps == b.footsteps and a.safety == b.safety and a.nodes == b.nodes
    others = {plan_footsteps(grid, req(s)).footsteps for s in range(6)}
    assert len(others) > 1  # the seed matters


def test_more_samples_never_make_the_best_path_worse():
    budgets = [384, 576, 768, 1152, 1536]
    eq1 = {"preference_weight": 0.0, "progress_weight": 0.0, "first_safety_weight": 0.0}  # Eq. 1
    mean_safety = np.zeros(len(budgets))
    for map_seed in range(12):
        _, grid = stones_map(100 + map_seed)
        for weights in ({}, eq1):
            keys = []
            for k, budget in enumerate(budgets):
                # a fixed budget (no extension while no path is full: that stops at its own steps)
                cfg = PlannerConfig(sample_budget=budget, sample_budget_max=budget, **weights)
                plan = plan_footsteps(grid, req(map_seed), cfg)
                keys.append((len(plan.footsteps), plan.objective))
                if weights:
                    assert plan.objective == pytest.approx(sum(plan.safety))
                    mean_safety[k] += sum(plan.safety) / 12
            # a larger budget extends the same tree: the best path's rank can only improve
            assert keys == sorted(keys), keys
    assert np.all(np.diff(mean_safety) >= -1e-9), mean_safety


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.2, 0.1, -0.4)])
def test_compiled_footprint_test_equals_the_plain_implementation(pose):
    """The planner's compiled ValidityTest + Eq. 2 (the kernels' own copy) against safety.py's plain
    implementation, on poses all over and beyond the map."""
    grid = ground_truth_map(random_stones(7), pose, (-0.5, 1.7), (-0.6, 0.6))
    rng = np.random.default_rng(3)
    n = 20000
    x, y, yaw = rng.uniform(-0.9, 2.1, n), rng.uniform(-0.9, 0.9, n), rng.uniform(-3, 3, n)
    ok, rid, z, score = footprints(prepare_map(grid), x, y, yaw)
    ok_ref, rid_ref, z_ref = validity_test(grid, x, y, yaw)
    assert (ok == ok_ref).all() and ok.sum() > 300
    assert (rid == rid_ref).all() and np.array_equal(z, z_ref, equal_nan=True)
    np.testing.assert_allclose(
        score[ok], safety_score(grid, x[ok], y[ok], yaw[ok], rid_ref[ok]), atol=1e-12
    )
    assert (score[~ok] == 0).all()


def test_warm_up_runs_the_kernels():
    assert warm_up() > 0


# ---------------------------------------------------------------------------------------------
# the safety score decides (Fig. 4-b)


def fork_map():
    """A common first stone, then a fork for the right foot: a roomy stone or a tight one just
    fitting the sole, both reachable with the same progress, then common stones again."""
    blocks = [
        slab("start", -0.235, 0.0, 0.73, 0.8),
        slab("c1", 0.30, 0.12, 0.32, 0.26),
        slab("safe", 0.60, 0.0, 0.34, 0.24),
        slab("edgy", 0.60, -0.235, 0.262, 0.17),
        slab("c3", 0.92, 0.10, 0.34, 0.26),
        slab("c4", 1.22, -0.10, 0.34, 0.26),
    ]
    return blocks, ground_truth_map(blocks, (0, 0, 0), X_RANGE, Y_RANGE, 0.01)


@pytest.mark.parametrize("weights", [{}, {"preference_weight": 0.0}])
def test_the_safer_of_two_valid_paths_is_chosen(weights):
    blocks, grid = fork_map()
    cfg = PlannerConfig(**weights)
    for seed in range(5):
        plan = plan_footsteps(grid, req(seed), cfg)
        check_plan(grid, req(seed), plan, cfg)
        assert plan.regions == (1, 2, 4, 5), plan.regions
        # the edgy stone was a valid, reachable alternative for the second footstep
        f1 = plan.footsteps[0]
        e = blocks[3]
        ok, _, z = validity_test(grid, [e.center[0]], [e.center[1]], [0.0])
        dx, dy, dyaw = relative_step(f1.x, f1.y, f1.yaw, e.center[0], e.center[1], 0.0)
        assert ok[0] and reachable(dx, dy, dyaw, z[0] - f1.z, -1, cfg.reach)


def test_footsteps_land_near_stone_centres():
    """Paper §VII-A: the chosen footsteps were often at the centre of the stones."""
    offsets = []
    for map_seed in range(10):
        blocks, grid = stones_map(200 + map_seed)
        plan = plan_footsteps(grid, req(map_seed))
        for f, region in zip(plan.footsteps, plan.regions, strict=True):
            if region > 0:
                loc = blocks[region].to_local(np.array([[f.x, f.y]]))[0]
                offsets.append(np.abs(loc))
    off = np.array(offsets)
    assert len(off) > 30
    assert np.median(off[:, 0]) < 0.015 and np.median(off[:, 1]) < 0.02, np.median(off, 0)


# ---------------------------------------------------------------------------------------------
# exhaustive reference search over stepping stones


def reference_path(grid, blocks, request, depth, rc, scfg):
    """The exhaustive depth-first reference search (planner_bench.reference_path) for `request`."""
    stance = (request.stance_side, request.stance_pose)
    return bench_reference_path(grid, blocks, stance, depth, rc, scfg)


def found_rate_against_reference(map_seeds):
    """Share of maps with a reference path through stones 1..4 on which the planner finds one too.

    The reference asks for 2.5 mm more clearance than the planner's validity test (inflation
    7.5 mm instead of 5 mm): a sampling planner cannot be expected to hit a pose set of zero
    width, and on maps that are feasible only that way the reference would count what no robot
    should try. Its footsteps keep to the planner's reachable region.
    """
    ref_safety = SafetyConfig(inflation_m=CFG.safety.inflation_m + 0.0025)
    feasible = found = 0
    misses = []
    for map_seed in map_seeds:
        blocks, grid = stones_map(map_seed)
        request = req(map_seed)
        if reference_path(grid, blocks, request, 4, CFG.reach, ref_safety) is None:
            continue
        feasible += 1
        plan = plan_footsteps(grid, request)
        if plan.regions == (1, 2, 3, 4):
            check_plan(grid, request, plan)
            found += 1
        else:
            misses.append((map_seed, plan.regions))
    return feasible, found, misses


def test_reference_search_finds_what_it_should():
    blocks, grid = fork_map()
    assert (
        reference_path(
            grid,
            [blocks[0], blocks[1], blocks[2], blocks[4], blocks[5]],
            req(),
            4,
            CFG.reach,
            CFG.safety,
        )
        is not None
    )
    tiny = [slab("start", -0.235, 0.0, 0.73, 0.8)] + [
        slab(f"s{i}", 0.3 * i, 0.12 * (-1) ** (i + 1), 0.2, 0.2) for i in range(1, 5)
    ]
    g = ground_truth_map(tiny, (0, 0, 0), X_RANGE, Y_RANGE, 0.01)
    assert (
        reference_path(g, tiny, req(), 4, CFG.reach, CFG.safety) is None
    )  # 0.2 m stones: the sole never fits


def test_stepping_stones_found_when_the_reference_finds_a_path_quick():
    feasible, found, misses = found_rate_against_reference(range(1000, 1030))
    assert feasible >= 15
    assert found >= feasible - 1, misses


@pytest.mark.slow
def test_stepping_stones_found_on_99_percent_of_feasible_maps():
    feasible, found, misses = found_rate_against_reference(range(200))
    assert feasible >= 120
    assert found / feasible >= 0.99, (found, feasible, misses)


# ---------------------------------------------------------------------------------------------
# narrow beam (paper §VII-C)


@pytest.mark.parametrize("course_seed", [0, 1, 2])
def test_every_planned_sole_on_the_beam_lies_inside_it(course_seed):
    course = narrow_path(course_seed)
    beam = course.block("beam")
    grid = ground_truth_map(course.blocks, (1.0, 0.0, 0.0), (-1.3, 2.5), (-0.5, 0.5), 0.01)
    rng = np.random.default_rng(course_seed)
    for k in range(12):
        along = rng.uniform(0.3, 1.5)  # four footsteps ahead stay on the beam
        side = "right" if k % 2 else "left"
        off = -0.05 if side == "right" else 0.05
        c, s = math.cos(beam.yaw), math.sin(beam.yaw)
        x = beam.center[0] + (along - 1.5) * c - off * s
        y = beam.center[1] + (along - 1.5) * s + off * c
        request = PlanRequest(side, (x, y, 0.0, beam.yaw), seed=k)
        plan = plan_footsteps(grid, request)
        check_plan(grid, request, plan)
        assert len(plan.footsteps) == 4
        assert plan.regions == (1, 1, 1, 1)
        for f in plan.footsteps:
            assert beam.contains_xy(sole_corners(f.x, f.y, f.yaw)).all(), f
            assert abs(beam.to_local(np.array([[f.x, f.y]]))[0, 1]) < 0.15 - 0.065


@pytest.mark.parametrize("width_m", [0.23, 0.24])
def test_region_proposals_alone_alternate_the_feet_along_a_beam(width_m):
    # a 0.25 m beam looks 0.23-0.24 m wide in a camera's map: with the region proposals' plain
    # 3 cm margin their room across it (+-2-2.5 cm) cannot hold two soles 8 cm apart
    grid = ground_truth_map(
        [slab("beam", 1.0, 0.0, 2.6, width_m)], (0, 0, 0), (-0.4, 2.4), (-0.5, 0.5), 0.01
    )
    only_regions = {"p_region": 1.0, "p_uniform": 0.0, "p_reach": 0.0}
    full = {}
    for give in (True, False):
        cfg = PlannerConfig(**only_regions, strip_margin_min_m=0.012 if give else 0.03)
        planner = FootstepPlanner(cfg)
        plans = [
            planner.plan(grid, PlanRequest("left", (0.2, 0.045, 0.0, 0.0), goal=(3.0, 0.0), seed=k))
            for k in range(20)
        ]
        full[give] = sum(len(p.footsteps) == 4 for p in plans)
        if give:
            for p in plans:
                for f in p.footsteps:
                    assert abs(f.y) + 0.065 <= width_m / 2, f  # each sole inside the beam
    assert full[True] == 20
    assert full[False] <= 10  # the scene needs the give: without it most plans stop short


def test_a_strip_margin_gives_way_only_across_strips_walked_along():
    cfg = PlannerConfig()
    # half extents (u, v): a beam along u, a beam along v, a stone, a platform, a stair tread
    hu = np.array([1.3, 0.115, 0.17, 0.40, 0.15])
    hv = np.array([0.115, 1.3, 0.12, 0.40, 0.50])
    mu, mv = _strip_margins(hu, hv, cfg)
    assert mv[0] == mu[1] == pytest.approx(cfg.strip_margin_min_m)
    assert mu[0] == mv[1] == cfg.region_margin_m  # along a beam, the plain margin
    assert (mu[2:] == cfg.region_margin_m).all() and (mv[2:] == cfg.region_margin_m).all()
    # a wider beam gives way only as far as two soles lateral_min_m apart need
    mu, mv = _strip_margins(np.array([1.3]), np.array([0.13]), cfg)
    rc = cfg.reach
    room = 0.13 - rc.sole_width_m / 2 - mv[0]
    assert room == pytest.approx(rc.lateral_min_m / 2 + cfg.strip_slack_m)


def test_walks_from_the_platform_onto_the_beam():
    course = narrow_path(0)
    beam = course.block("beam")
    grid = ground_truth_map(course.blocks, (1.5, 0.0, 0.0), (-1.8, 2.0), (-0.5, 0.5), 0.01)
    stance = PlanRequest("right", (0.0, -0.1, 0.0, 0.0), seed=1)
    on_beam = 0
    for step in range(5):  # plan, take two footsteps, plan again
        plan = plan_footsteps(grid, stance)
        check_plan(grid, stance, plan)
        for f, region in zip(plan.footsteps, plan.regions, strict=True):
            corners = sole_corners(f.x, f.y, f.yaw)
            assert course.blocks[region].contains_xy(corners).all()  # start, beam or end platform
            on_beam += course.blocks[region] is beam
        f = plan.footsteps[1]
        stance = PlanRequest(f.side, (f.x, f.y, f.z, f.yaw), seed=step)
    assert stance.stance_pose[0] > 1.5 and on_beam >= 12


# ---------------------------------------------------------------------------------------------
# goals


def flat_map():
    return ground_truth_map(
        [slab("ground", 0.5, 0.0, 4.0, 3.0)], (0, 0, 0), (-1.0, 2.0), (-1.2, 1.2), 0.01
    )


def test_walks_straight_ahead_without_a_goal_and_turns_toward_one():
    grid = flat_map()
    plan = plan_footsteps(grid, req(1))
    check_plan(grid, req(1), plan)
    xs = [f.x for f in plan.footsteps]
    assert xs[-1] > 0.8 and all(abs(f.yaw) < 0.15 for f in plan.footsteps)
    assert all(abs(f.y) < 0.2 for f in plan.footsteps)
    left = req(1, goal=(0.3, 1.5))
    plan = plan_footsteps(grid, left)
    check_plan(grid, left, plan)
    yaws = [f.yaw for f in plan.footsteps]
    assert yaws[-1] > 0.9 and np.all(np.diff(yaws) > -0.05)
    d0 = math.hypot(0.3 - 0.0, 1.5 + 0.1)
    assert math.hypot(0.3 - plan.footsteps[-1].x, 1.5 - plan.footsteps[-1].y) < d0 - 0.3


def test_stops_at_the_goal_and_turns_to_its_yaw():
    grid = flat_map()
    request = req(2, goal=(0.6, 0.0, 0.5))
    side, pose = STANCE
    for _ in range(4):
        plan = plan_footsteps(grid, request)
        check_plan(grid, request, plan)
        f = plan.footsteps[1]
        request = PlanRequest(f.side, (f.x, f.y, f.z, f.yaw), goal=(0.6, 0.0, 0.5), seed=3)
    last = plan.footsteps[-2:]
    mid = np.mean([[f.x, f.y] for f in last], 0)
    assert np.hypot(*(mid - [0.6, 0.0])) < 0.15
    assert all(abs(f.yaw - 0.5) < 0.2 for f in last)


@pytest.mark.parametrize("behind_m", [0.08, 0.2])
def test_past_the_goal_the_feet_close_without_turning_round(behind_m):
    """The feet have walked just past the goal (the course's end line): the plan closes the feet
    where they are. It used to turn round toward the goal behind them (0.3-0.9 rad per footstep),
    and one such mid-swing re-target tipped the robot over at the end of moving-stone-12."""
    grid = flat_map()
    side, (x, y, z, yaw) = STANCE
    goal = (x - behind_m, 0.0)
    request = PlanRequest(side, (x, y, z, yaw), goal=goal, seed=4)
    plan = plan_footsteps(grid, request)
    check_plan(grid, request, plan)
    assert all(abs(f.yaw - yaw) < 0.12 for f in plan.footsteps), plan.footsteps
    assert all(x - 0.1 < f.x < x + 0.12 for f in plan.footsteps), plan.footsteps


# ---------------------------------------------------------------------------------------------
# mid-swing re-planning


def swing_request(target, remaining_s, swing_xy=(0.0, 0.1), seed=0):
    side, pose = STANCE
    return PlanRequest(
        side, pose, swing=SwingState("left", swing_xy, target, remaining_s), seed=seed
    )


def test_locked_target_is_kept_exactly():
    _, grid = stones_map(11)
    f0 = plan_footsteps(grid, req(0)).footsteps[0]
    target = (f0.x, f0.y, f0.z + 0.01, f0.yaw)
    for seed in range(5):
        plan = plan_footsteps(grid, swing_request(target, 0.05, seed=seed))
        check_plan(grid, swing_request(target, 0.05), plan)
        f = plan.footsteps[0]
        assert (f.x, f.y, f.yaw) == pytest.approx(
            (f0.x, f0.y, f0.yaw), abs=1e-12
        ) and plan.kept_target
        assert f.z == pytest.approx(f0.z)  # z from the map


def test_locked_target_that_became_invalid_fails_with_a_reason():
    _, grid = stones_map(11)
    plan = plan_footsteps(grid, swing_request((0.05, 0.45, 0.0, 0.0), 0.05))  # off every stone
    assert not plan.found and plan.failure == FAIL_LOCKED_TARGET and plan.footsteps == ()


def test_a_plan_says_whether_the_swing_target_held_on_its_map():
    """`Plan.target_valid` becomes `FootstepArray.target_invalid`: motion then replaces a held
    landing however close the new one is (motion_pc/deadband.py)."""
    _, grid = stones_map(11)
    f0 = plan_footsteps(grid, req(0)).footsteps[0]
    assert plan_footsteps(grid, req(0)).target_valid is None  # no swing: nothing to say
    held = plan_footsteps(grid, swing_request((f0.x, f0.y, f0.z, f0.yaw), 0.3))
    assert held.found and held.target_valid is True
    stale = plan_footsteps(grid, swing_request((0.05, 0.45, 0.0, 0.0), 0.3))  # off every stone
    assert stale.target_valid is False


def test_retargets_only_within_the_swing_speed_limit():
    _, grid = stones_map(12)
    lim = StepLimits()
    for remaining in (0.12, 0.2, 0.35):
        for seed in range(4):
            stale = (0.05, 0.45, 0.0, 0.0)  # an invalid old target: the planner must pick a new one
            swing_xy = (0.05, 0.12)
            plan = plan_footsteps(grid, swing_request(stale, remaining, swing_xy, seed))
            if not plan.found:
                assert plan.failure in ("budget_exhausted", "no_valid_sample")
                continue
            check_plan(grid, swing_request(stale, remaining), plan)
            f = plan.footsteps[0]
            assert retarget_violations(swing_xy, stale[:2], (f.x, f.y), remaining, lim) == []
            assert math.hypot(f.x - swing_xy[0], f.y - swing_xy[1]) <= 2.7 * remaining + 1e-9


def test_hysteresis_keeps_a_valid_target_across_replans():
    for map_seed in (24, 25, 26):
        _, grid = stones_map(map_seed)
        plan0 = plan_footsteps(grid, req(0))
        assert plan0.regions == (1, 2, 3, 4)
        f0 = plan0.footsteps[0]
        target = (f0.x, f0.y, f0.z, f0.yaw)
        for seed in range(1, 16):  # a new plan every frame during the swing, new samples each time
            plan = plan_footsteps(grid, swing_request(target, 0.4 - 0.02 * seed, seed=seed))
            assert plan.kept_target and (plan.footsteps[0].x, plan.footsteps[0].y) == (f0.x, f0.y)


@pytest.mark.parametrize("shift", [0.08, -0.08, 0.12, -0.12])
def test_target_moves_with_a_pulled_stone(shift):
    blocks, grid = stones_map(
        35
    )  # its first stone can move 12 cm either way without touching another
    plan0 = plan_footsteps(grid, req(0))
    f0 = plan0.footsteps[0]
    k = plan0.regions[0]
    b = blocks[k]
    moved = list(blocks)
    moved[k] = Block(b.id, (b.center[0], b.center[1] + shift, b.center[2]), b.size, b.yaw)
    assert all(b2 is moved[k] or _gap(moved[k], b2) > 0.01 for b2 in moved)
    grid2 = ground_truth_map(moved, (0, 0, 0), X_RANGE, Y_RANGE, 0.01)
    target = (f0.x, f0.y, f0.z, f0.yaw)
    ok_old, _, _ = validity_test(grid2, [f0.x], [f0.y], [f0.yaw])
    for seed in range(4):
        plan = plan_footsteps(grid2, swing_request(target, 0.35, swing_xy=(0.12, 0.1), seed=seed))
        check_plan(grid2, swing_request(target, 0.35), plan)
        f = plan.footsteps[0]
        assert plan.regions[0] == k and not plan.kept_target
        assert abs((f.y - f0.y) - shift) < 0.05  # followed the stone
        assert moved[k].edge_distance_xy(np.array([[f.x, f.y]]))[0] > 0.08
    assert not ok_old[0] or abs(shift) < 0.1


def _gap(a, b):
    from vision_pc.planner_bench import obb_gap

    return obb_gap(a, b)


# ---------------------------------------------------------------------------------------------
# bad input, budgets, benchmark


def test_bad_input_gives_a_failed_plan_with_a_reason():
    _, grid = stones_map(1)
    side, pose = STANCE
    cases = [
        (SteppableMap.empty("no depth frame yet"), req(), FAIL_EMPTY_MAP),
        (None, req(), FAIL_EMPTY_MAP),
        (ground_truth_map([], (0, 0, 0), X_RANGE, Y_RANGE), req(), FAIL_EMPTY_MAP),
        (grid, PlanRequest(side, (math.nan, 0.0, 0.0, 0.0)), FAIL_BAD_REQUEST),
        (grid, PlanRequest(side, (0.0, 0.0, 0.0, math.inf)), FAIL_BAD_REQUEST),
        (grid, PlanRequest(side, (0.0, 0.0, 0.0)), FAIL_BAD_REQUEST),
        (grid, PlanRequest("middle", pose), FAIL_BAD_REQUEST),
        (grid, PlanRequest(side, pose, goal=(1.0,)), FAIL_BAD_REQUEST),
        (grid, PlanRequest(side, pose, goal=(math.nan, 0.0)), FAIL_BAD_REQUEST),
        (
            grid,
            PlanRequest(side, pose, swing=SwingState(side, (0, 0), (0.3, 0.1, 0, 0), 0.2)),
            FAIL_BAD_REQUEST,
        ),
        (
            grid,
            PlanRequest(side, pose, swing=SwingState("left", (0, 0), (0.3, 0.1, 0, 0), -1.0)),
            FAIL_BAD_REQUEST,
        ),
        (grid, PlanRequest(side, pose, seed="x"), FAIL_BAD_REQUEST),
        (grid, "not a request", FAIL_BAD_REQUEST),
    ]
    for g, r, code in cases:
        plan = plan_footsteps(g, r)
        assert not plan.found and plan.failure == code and plan.footsteps == (), (r, plan.reason)
    far = plan_footsteps(
        grid, PlanRequest(side, (30.0, 0.0, 0.0, 0.0))
    )  # nothing steppable in reach
    assert far.failure == "no_valid_sample"


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=32)] * 4),
    st.one_of(st.none(), st.tuples(st.floats(width=32), st.floats(width=32))),
)
def test_never_raises(pose, goal):
    _, grid = stones_map(2)
    plan = plan_footsteps(grid, PlanRequest("left", pose, goal=goal, seed=1))
    assert plan.found or plan.reason


def test_time_budget_stops_early_with_a_reason():
    _, grid = stones_map(4)
    plan = plan_footsteps(grid, req(), PlannerConfig(time_budget_ms=1e-6))
    assert plan.samples < CFG.sample_budget
    assert plan.found or plan.failure in (FAIL_TIME, "no_valid_sample")


def test_config_is_checked():
    with pytest.raises(ValueError):
        PlannerConfig(min_footsteps=3, max_footsteps=2)
    with pytest.raises(ValueError):
        PlannerConfig(p_region=0.9, p_uniform=0.2)
    with pytest.raises(ValueError):
        PlannerConfig(reach=ReachabilityConfig(dx_max_m=0.6))


def test_bench_reports_what_it_ran_on():
    out = bench_planner(n=12, seed=0, n_maps=3)
    assert out["n"] == 12 and out["footsteps"] == 4 and 0.0 <= out["found_rate"] <= 1.0
    assert out["p50_ms"] > 0 and out["p99_ms"] >= out["p50_ms"]
    assert out["map"]["resolution_m"] == 0.01 and out["map"]["kind"] == "random-stepping-stones"
