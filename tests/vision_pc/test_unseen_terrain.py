"""What the planner needs on terrain laid out in ways the built-in courses never are (issue 15):
the ground under the feet (known by touch), a re-plan that keeps the way it found, proposals that
reach a stone usable only at its near end, more samples where no full path was found yet, and the
previous plan handed on as the next one's hint."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot import SOLE_LENGTH_M, SOLE_WIDTH_M
from sim.course import Block
from vision_pc.core import plan_hint
from vision_pc.grid import ground_truth_map
from vision_pc.known_ground import with_soles
from vision_pc.plan_types import Footstep, Plan, PlannerConfig, PlanRequest, SwingState
from vision_pc.planner import FootstepPlanner
from vision_pc.prepared_map import footprints, prepare_map
from vision_pc.reachability import ReachabilityConfig, step_violations


def slab(bid, cx, cy, sx, sy, top=0.0, yaw=0.0):
    return Block(bid, (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)


PLATFORM = slab("start", -0.40, 0.0, 0.8, 0.8)  # front edge at x = 0
FEET = ((-0.26, 0.10, 0.0, 0.0), (-0.26, -0.10, 0.0, 0.0))  # standing 0.26 m back from the edge


def camera_view(blocks, pose):
    """A map as the head camera sees it: nothing behind 0.1 m ahead of the torso (pose)."""
    grid = ground_truth_map(blocks, pose, (0.0, 2.0), (-0.5, 0.5), 0.01)
    near = grid.world_to_map(grid.cells_to_world(*np.mgrid[0 : grid.region.shape[0], 0:200]))
    hidden = near[..., 0] < 0.10
    grid.region[hidden], grid.height[hidden] = -1, np.nan
    return type(grid).from_labels(
        grid.region, grid.height, 0.01, grid.pose_world, grid.x_min_m, grid.y_min_m
    )


# ---------------------------------------------------------------------------------------------
# known ground


@pytest.mark.parametrize("map_yaw", [0.0, 0.4])
def test_the_sole_masks_are_those_of_the_whole_grid(map_yaw):
    """`with_soles` computes each sole's cells in a window around it only: the same cells as the
    definition over the whole grid, for soles at any yaw, at the map's border and off it."""
    from vision_pc import known_ground as kg

    grid = ground_truth_map([PLATFORM], (0.1, 0.2, map_yaw), (-0.3, 1.2), (-0.5, 0.5), 0.01)
    w = grid.cells_to_world(*np.mgrid[0 : grid.region.shape[0], 0 : grid.region.shape[1]])
    rng = np.random.default_rng(3)
    for x, y, yaw in [(0.1, 0.2, 0.0), (-0.2, 0.7, 1.0), (1.3, -0.3, -0.5)] + [
        tuple(v) for v in rng.uniform((-0.4, -0.4, -3.0), (1.4, 0.8, 3.0), (20, 3))
    ]:
        for grow in (0.0, 0.025, kg.JOIN_RING_M):
            c, s = math.cos(yaw), math.sin(yaw)
            u = c * (w[..., 0] - x) + s * (w[..., 1] - y)
            v = -s * (w[..., 0] - x) + c * (w[..., 1] - y)
            want = (np.abs(u) <= SOLE_LENGTH_M / 2 + grow) & (np.abs(v) <= SOLE_WIDTH_M / 2 + grow)
            assert np.array_equal(kg._sole_mask(grid, x, y, yaw, grow), want)
        own = grid.region >= 0
        full = kg._hull_mask(grid, (x, y, yaw), own, within_m=10.0)
        near = kg._hull_mask(grid, (x, y, yaw), own, within_m=0.2)
        disc = np.hypot(w[..., 0] - x, w[..., 1] - y) <= 0.2
        assert not (full & disc & ~near).any() and not (near & ~full).any()


def test_the_soles_and_the_plane_they_continue_become_steppable():
    """Standing 0.26 m back from an edge, the camera shows 0.16 m of platform: too short for a
    sole. With the soles on the map (and the plane between them and what is seen), a short step
    to the edge is valid, and the cells under the soles carry the platform's region."""
    grid = camera_view([PLATFORM], (-0.26, 0.0, 0.0))
    x = np.array([-0.14])
    ok, *_ = footprints(prepare_map(grid), x, np.array([0.10]), np.array([0.0]))
    assert not ok[0]  # not on what the camera saw alone
    known = with_soles(grid, FEET)
    assert known is not grid and known.x_min_m < grid.x_min_m  # grown behind to hold the soles
    ok, rid, z, _ = footprints(prepare_map(known), x, np.array([0.10]), np.array([0.0]))
    assert ok[0] and z[0] == pytest.approx(0.0)
    under, _, _ = known.query(np.array([[-0.26, 0.10], [-0.26, -0.10]]))
    seen, _, _ = grid.query(np.array([[-0.05, 0.0]]))
    assert list(under) == [seen[0], seen[0]]  # one region with the visible platform


def test_a_gap_between_the_stones_under_each_foot_is_never_bridged():
    """Each sole joins only its own region: the pit between two stones stays a pit."""
    a, b = slab("a", -0.2, 0.15, 0.3, 0.2), slab("b", -0.2, -0.15, 0.3, 0.2)
    grid = ground_truth_map([a, b], (-0.2, 0.0, 0.0), (-0.4, 2.0), (-0.5, 0.5), 0.01)
    known = with_soles(grid, ((-0.2, 0.15, 0.0, 0.0), (-0.2, -0.15, 0.0, 0.0)))
    gap, _, _ = known.query(np.array([[-0.2, 0.0], [-0.3, 0.0], [-0.1, 0.0]]))
    assert list(gap) == [-1, -1, -1]


def test_a_stone_next_to_the_stance_sole_is_joined_only_where_it_touches():
    """The stance stone out of view, the next stone 5 cm ahead at nearly its height, and a few noisy
    cells of it within the join ring (a moved stone's blurred back edge): the sole joins that region
    only within the ring, so the rest of the gap stays unknown and a landing over it stays invalid
    (the hull to the stone's far cells once bridged it: moving-stone-12 seed 4 landed 1.5 cm over)."""
    b = slab("b", 0.40, 0.0, 0.30, 0.25, top=0.007)  # x 0.25..0.55
    grid = ground_truth_map([b], (0.0, 0.0, 0.0), (0.0, 1.0), (-0.5, 0.5), 0.01)
    noise = grid.world_to_map(np.array([[0.225, y] for y in np.arange(-0.09, -0.02, 0.01)]))
    region, height = grid.region.copy(), grid.height.copy()
    for u, v in noise:  # map-frame metres -> cells
        i, j = int((v - grid.y_min_m) / 0.01), int((u - grid.x_min_m) / 0.01)
        region[i, j], height[i, j] = region[grid.region >= 0][0], 0.007
    grid = type(grid).from_labels(region, height, 0.01, grid.pose_world, grid.x_min_m, grid.y_min_m)
    stance = (0.09, -0.06, 0.0, 0.0)  # front edge at x = 0.20
    known = with_soles(grid, (stance,))
    gap, _, _ = known.query(np.array([[0.24, -0.06], [0.245, 0.0]]))
    assert list(gap) == [-1, -1]
    landing = footprints(prepare_map(known), np.array([0.345]), np.array([-0.03]), np.array([0.0]))
    assert not landing[0][0]  # its heel at 0.235, over the gap
    inside = footprints(prepare_map(known), np.array([0.40]), np.array([0.0]), np.array([0.0]))
    assert inside[0][0]


def test_what_the_camera_sees_is_never_overwritten_and_nothing_added_is_a_no_op():
    stone = slab("s", 0.3, 0.0, 0.3, 0.25, top=0.05)
    grid = camera_view([PLATFORM, stone], (-0.26, 0.0, 0.0))
    known = with_soles(grid, FEET)
    r0, h0, _ = grid.query(np.array([[0.3, 0.0]]))
    r1, h1, _ = known.query(np.array([[0.3, 0.0]]))
    assert r0[0] == r1[0] and h0[0] == h1[0] == pytest.approx(0.05)
    seen = ground_truth_map([PLATFORM], (-0.26, 0.0, 0.0), (-0.4, 2.0), (-0.5, 0.5), 0.01)
    assert with_soles(seen, FEET) is seen  # the soles lie on ground already on the map
    assert with_soles(grid, ()) is grid


def test_a_known_foothold_the_camera_sees_only_in_part_stays_steppable():
    """Close to a stone the camera keeps only its far 0.17 m: too short for a 0.22 m sole. The
    foothold planned on it from further back, filled onto the map as known ground a validity
    margin larger, joins the stone's plane, and a landing there is valid again."""
    stone = slab("s", 0.12, 0.0, 0.30, 0.25, top=0.05)
    grid = camera_view([PLATFORM, stone], (0.0, 0.0, 0.0))
    x, y, yaw = np.array([0.12]), np.array([0.0]), np.array([0.0])
    assert not footprints(prepare_map(grid), x, y, yaw)[0][0]
    bare = with_soles(grid, ((0.12, 0.0, 0.05, 0.0),))  # the sole alone fails the margins
    assert not footprints(prepare_map(bare), x, y, yaw)[0][0]
    known = with_soles(grid, ((0.12, 0.0, 0.05, 0.0),), grow_m=0.025)
    ok, rid, z, _ = footprints(prepare_map(known), x, y, yaw)
    seen, _, _ = grid.query(np.array([[0.2, 0.0]]))
    assert ok[0] and z[0] == pytest.approx(0.05) and rid[0] == seen[0]
    pit, _, _ = known.query(np.array([[-0.06, 0.0]]))  # beyond the grown sole nothing is added
    assert pit[0] == -1


# ---------------------------------------------------------------------------------------------
# hints: a re-plan keeps the way it found


STONES = [
    PLATFORM,
    slab("s1", 0.23, -0.10, 0.30, 0.22),
    slab("s2", 0.55, 0.10, 0.30, 0.22),
    slab("s3", 0.87, -0.10, 0.30, 0.22),
    slab("s4", 1.19, 0.10, 0.30, 0.22),
]
HINT = (
    ("right", 0.23, -0.10, 0.0, 0.0),
    ("left", 0.55, 0.10, 0.0, 0.0),
    ("right", 0.87, -0.10, 0.0, 0.0),
    ("left", 1.19, 0.10, 0.0, 0.0),
)
STANCE = ("left", (-0.12, 0.10, 0.0, 0.0))


def stones_grid():
    return ground_truth_map(STONES, (0.0, 0.0, 0.0), (-0.3, 2.0), (-0.5, 0.5), 0.01)


def test_a_valid_hint_is_a_full_path_even_with_almost_no_samples():
    cfg = PlannerConfig(sample_budget=1, sample_budget_max=1, batch_size=1)
    planner, grid = FootstepPlanner(cfg), stones_grid()
    side, pose = STANCE
    bare = planner.plan(grid, PlanRequest(side, pose, goal=(2.0, 0.0), seed=3))
    assert not bare.found  # one sample cannot find four stones
    plan = planner.plan(grid, PlanRequest(side, pose, goal=(2.0, 0.0), seed=3, hint=HINT))
    assert plan.found and len(plan.footsteps) == 4
    assert [f.side for f in plan.footsteps] == [h[0] for h in HINT]
    for f, h in zip(plan.footsteps, HINT, strict=True):
        assert math.hypot(f.x - h[1], f.y - h[2]) < 0.02


def test_a_hint_is_cut_where_it_no_longer_holds_and_found_again_a_centimetre_off():
    cfg = PlannerConfig(sample_budget=1, sample_budget_max=1, batch_size=1)
    planner, grid = FootstepPlanner(cfg), stones_grid()
    side, pose = STANCE
    # the second footstep lands in the pit: only the first is kept (and the plan fails: 1 < 2)
    pit = (HINT[0], ("left", 0.55, 0.40, 0.0, 0.0), *HINT[2:])
    plan = planner.plan(grid, PlanRequest(side, pose, goal=(2.0, 0.0), seed=3, hint=pit))
    assert plan.nodes == 2 and not plan.found
    # every footstep 1 cm beside where it was planned (the edge fell in another cell): found again
    moved = tuple((s, x + 0.01, y - 0.01, z, yaw) for s, x, y, z, yaw in HINT)
    plan = planner.plan(grid, PlanRequest(side, pose, goal=(2.0, 0.0), seed=3, hint=moved))
    assert plan.found and len(plan.footsteps) == 4
    prev = (side, *pose)
    for f in plan.footsteps:
        assert step_violations(prev, tuple(f), ReachabilityConfig()) == []
        prev = tuple(f)


def test_bad_hints_are_refused_as_a_bad_request():
    side, pose = STANCE
    for hint in ((("left", 0.1, math.nan, 0.0, 0.0),), (("up", 0.1, 0.1, 0.0, 0.0),), [HINT[0]]):
        plan = FootstepPlanner().plan(stones_grid(), PlanRequest(side, pose, hint=hint))
        assert plan.failure == "bad_request", hint


def test_the_vision_side_hands_on_what_follows_the_footstep_now_taken():
    last = Plan(tuple(Footstep(*h) for h in HINT), (0.9, 0.8, 0.7, 0.6), 10, 1.0)
    side, pose = STANCE
    # standing: nothing of the plan was taken yet (its first footstep is the other foot's)
    assert plan_hint(last, PlanRequest(side, pose)).hint == HINT
    # the right foot is swinging onto the first footstep: the rest follows it, and the swing
    # carries that footstep's safety as it was planned
    swing = SwingState("right", (0.0, -0.1), HINT[0][1:], 0.3)
    out = plan_hint(last, PlanRequest(side, pose, swing))
    assert out.hint == HINT[1:] and out.swing.planned_safety == 0.9
    # standing on the first footstep after a stop: the rest follows it
    assert plan_hint(last, PlanRequest("right", HINT[0][1:])).hint == HINT[1:]
    # a swing onto somewhere else: the old plan does not fit
    other = SwingState("right", (0.0, -0.1), (0.23, -0.30, 0.0, 0.0), 0.3)
    assert plan_hint(last, PlanRequest(side, pose, other)) == PlanRequest(side, pose, other)
    assert plan_hint(None, PlanRequest(side, pose)) == PlanRequest(side, pose)


# ---------------------------------------------------------------------------------------------
# proposals and budget


def test_a_stone_reachable_only_at_its_near_end_gets_many_proposals():
    """From the platform's edge, the next stone's centre is out of reach (0.47 m), its near end
    within it. One round of samples from the edge: the reach-guided proposals (the default) put
    several times as many valid footsteps on that stone as the region-guided and Gaussian ones
    alone (the earlier sampler)."""
    blocks = [PLATFORM, slab("s1", 0.32, -0.22, 0.34, 0.24), slab("s2", 0.70, 0.05, 0.34, 0.3)]
    grid = ground_truth_map(blocks, (0.0, 0.0, 0.0), (-0.3, 2.0), (-0.5, 0.5), 0.01)
    stance = ("left", (-0.13, 0.0, 0.0, 0.0))
    assert math.hypot(0.32 + 0.13, -0.22) > ReachabilityConfig().distance_max_m

    def on_s1(**kw) -> int:
        one = dict(max_footsteps=1, min_footsteps=1, sample_budget=256, batch_size=256)
        planner = FootstepPlanner(PlannerConfig(**one, sample_budget_max=256, **kw))
        n = 0
        for seed in range(5):
            plan = planner.plan(grid, PlanRequest(*stance, goal=(2.0, 0.0), seed=seed))
            xy = planner._t[1 : plan.nodes, :2]
            n += int((blocks[1].contains_xy(xy)).sum())
        return n

    reach = on_s1()
    earlier = on_s1(p_reach=0.0, p_region=0.5, p_uniform=0.15)
    assert reach >= 3 * max(earlier, 1), (reach, earlier)


def test_more_samples_only_where_no_full_path_was_found():
    cfg = PlannerConfig()
    planner = FootstepPlanner(cfg)
    easy = ground_truth_map(
        [slab("floor", 0.8, 0.0, 3.0, 1.0)], (0, 0, 0), (-0.3, 2.0), (-0.5, 0.5)
    )
    plan = planner.plan(easy, PlanRequest("left", (0.0, 0.1, 0.0, 0.0), goal=(2.5, 0.0)))
    assert plan.found and len(plan.footsteps) == cfg.max_footsteps
    assert plan.samples == cfg.sample_budget
    # two stones and nothing after them: no path of four, every extension drawn
    two = ground_truth_map(STONES[:3], (0, 0, 0), (-0.3, 2.0), (-0.5, 0.5))
    plan = planner.plan(two, PlanRequest(*STANCE, goal=(2.5, 0.0)))
    assert plan.samples == cfg.sample_budget_max
    with pytest.raises(ValueError):
        PlannerConfig(sample_budget=100, sample_budget_max=50)
