"""Ground seen before and ground stood on (vision_pc/remembered_ground.py, the standing patch of
vision_pc/known_ground.py): the map under and behind the robot, which the head camera never sees,
filled from what an earlier frame saw while it still holds; a stone that moved found again."""

from __future__ import annotations

import numpy as np
import pytest

from sim.course import Block
from vision_pc.grid import SteppableMap, ground_truth_map
from vision_pc.known_ground import with_standing_patch
from vision_pc.remembered_ground import LandingMemory, recall, recall_tracked, track_shift


def slab(bid, cx, cy, sx, sy, top=0.0, yaw=0.0):
    return Block(bid, (cx, cy, top - 0.05), (sx, sy, 0.1), yaw)


def seen_from(blocks, pose_x: float, near_x: float) -> tuple[SteppableMap, object]:
    """A map of `blocks` with nothing behind world x = `near_x` (the camera's blind zone), and the
    view test that goes with it."""
    grid = ground_truth_map(blocks, (pose_x, 0.0, 0.0), (-0.2, 1.6), (-0.5, 0.5), 0.01)
    w = grid.cells_to_world(*np.mgrid[0 : grid.region.shape[0], 0 : grid.region.shape[1]])
    hidden = w[..., 0] < near_x
    grid.region[hidden], grid.height[hidden] = -1, np.nan
    grid = SteppableMap.from_labels(
        grid.region, grid.height, 0.01, grid.pose_world, grid.x_min_m, grid.y_min_m
    )
    return grid, lambda pts: np.asarray(pts)[:, 0] >= near_x


def steppable(grid: SteppableMap, *xy) -> list[bool]:
    rid, _, _ = grid.query(np.array(xy, float))
    return [bool(r >= 0) for r in rid]


PLATFORM = slab("p", 0.0, 0.0, 1.2, 0.8)  # x from -0.6 to 0.6


def test_a_platform_walked_across_is_remembered_where_the_camera_no_longer_sees_it():
    before, _ = seen_from([PLATFORM], -0.5, -0.4)
    now, in_view = seen_from([PLATFORM], -0.1, 0.0)
    assert steppable(now, (-0.2, 0.1), (-0.3, -0.2)) == [False, False]  # out of view now
    got = recall(before, now, in_view)
    assert steppable(got, (-0.2, 0.1), (-0.3, -0.2)) == [True, True]
    # one surface with the part in view, at its height
    rid, h, _ = got.query(np.array([[-0.2, 0.1], [0.3, 0.1]]))
    assert rid[0] == rid[1] and h[0] == pytest.approx(0.0)
    assert steppable(got, (-0.5, 0.1)) == [False]  # never seen, never made up


def test_what_the_camera_sees_now_always_wins():
    """A region whose visible part is gone (the stone was taken away) is not recalled at all."""
    stone = slab("s", 0.3, 0.0, 0.3, 0.25)
    before, _ = seen_from([stone], 0.0, 0.0)
    now, in_view = seen_from([], 0.0, 0.25)  # only its far half is in view, and it is empty
    got = recall(before, now, in_view)
    assert steppable(got, (0.2, 0.0), (0.3, 0.0)) == [False, False]


def test_a_stone_that_moved_is_found_where_it_went():
    """The near half out of view and the stone shifted (-8, +6) cm: its far part in view shows
    the move; the remembered stone is laid where that part fits, hidden half included."""
    old = slab("s", 0.40, 0.0, 0.30, 0.25)
    new = slab("s", 0.32, 0.06, 0.30, 0.25)
    before, _ = seen_from([old], 0.0, 0.0)
    now, in_view = seen_from([new], 0.0, 0.32)
    # the moved stone's hidden near part: unknown in this frame alone
    assert steppable(now, (0.22, 0.06)) == [False]
    mi, mj = np.nonzero(before.region >= 0)
    shift = track_shift(
        before.cells_to_world(mi, mj), before.height[mi, mj].astype(float), now, in_view
    )
    assert shift == pytest.approx((-0.08, 0.06), abs=0.011)
    got = recall(before, now, in_view)
    assert steppable(got, (0.22, 0.06), (0.20, 0.15)) == [True, True]  # where it went
    assert steppable(got, (0.30, -0.10)) == [False]  # where it was, no longer


def test_a_landing_stone_that_moved_away_is_not_kept_where_its_old_part_still_looks_right():
    """Shifted 7 cm away from the robot with its near part out of view: what the camera sees of
    its old place is still stone, so only a movable region's second test (the stone in view must
    be covered too) shows it moved; the old near part is then not made up."""
    old = slab("s", 0.40, 0.0, 0.30, 0.25)
    new = slab("s", 0.47, 0.0, 0.30, 0.25)
    before, _ = seen_from([old], 0.0, 0.0)
    now, in_view = seen_from([new], 0.0, 0.40)
    (rid,) = before.query(np.array([[0.4, 0.0]]))[0]
    assert steppable(recall(before, now, in_view, [rid]), (0.28, 0.0)) == [True]  # held alone
    got = recall(before, now, in_view, [rid], movable=[rid])
    assert steppable(got, (0.28, 0.0)) == [False]  # where its near end was
    assert steppable(got, (0.35, 0.0), (0.35, 0.1)) == [True, True]  # where it is, out of view


def test_a_landing_surface_larger_than_a_stone_is_not_recalled_as_one():
    """A tread or platform is never all in view, so its shape cannot show where it moved: as the
    landing's region it is left to what the camera sees."""
    before, _ = seen_from([PLATFORM], -0.5, -0.4)
    now, in_view = seen_from([PLATFORM], -0.1, 0.0)
    (rid,) = before.query(np.array([[0.0, 0.0]]))[0]
    assert steppable(recall(before, now, in_view, [rid]), (-0.2, 0.1)) == [True]
    assert recall(before, now, in_view, [rid], movable=[rid]) is now


def test_only_the_regions_asked_for_are_recalled():
    a, b = slab("a", -0.3, 0.2, 0.4, 0.3), slab("b", -0.3, -0.2, 0.4, 0.3, top=0.04)
    before, _ = seen_from([a, b], -0.5, -0.5)
    now, in_view = seen_from([a, b], 0.0, 0.0)  # both behind the view now
    ra, rb = (int(before.query(np.array([p]))[0][0]) for p in ((-0.3, 0.2), (-0.3, -0.2)))
    got = recall(before, now, in_view, [ra])
    assert steppable(got, (-0.3, 0.2), (-0.3, -0.2)) == [True, False]
    assert recall(before, now, in_view, []) is now


FEET = ((-0.26, 0.10, 0.0, 0.0), (-0.26, -0.10, 0.0, 0.0))  # toes at x = -0.15


def test_the_standing_patch_gives_room_beside_and_behind_the_feet_but_never_ahead():
    grid, _ = seen_from([PLATFORM], -0.26, -0.05)  # a blind strip 10 cm deep ahead of the toes
    got = with_standing_patch(grid, FEET)
    # between the feet, beside them and behind the heels (x = -0.37)
    assert steppable(got, (-0.26, 0.0), (-0.26, 0.20), (-0.26, -0.20), (-0.40, 0.1)) == [True] * 4
    # ahead of the toes the camera's blind strip may hide an edge: left unknown
    assert steppable(got, (-0.10, 0.1), (-0.13, -0.1)) == [False, False]
    # farther than the patch reaches: unknown
    assert steppable(got, (-0.50, 0.0), (-0.26, 0.30)) == [False, False]
    # feet at different heights stand on different surfaces: no patch
    assert with_standing_patch(grid, (FEET[0], (-0.26, -0.10, 0.05, 0.0))) is grid


def test_the_shift_a_moved_stone_was_found_by_is_reported():
    """The vision node fits each map of a swing against its first: a landing stone found moved is no longer trusted
    where the camera cannot see it (random-moving 29: the old target, 2 cm over the moved stone's
    hidden edge, was kept because the swing foot hid that edge)."""
    old = slab("s", 0.40, 0.0, 0.30, 0.25)
    new = slab("s", 0.46, -0.04, 0.30, 0.25)
    before, _ = seen_from([old], 0.0, 0.0)
    now, in_view = seen_from([new], 0.0, 0.40)
    (rid,) = before.query(np.array([[0.4, 0.0]]))[0]
    got, moved = recall_tracked(before, now, in_view, [rid], movable=[rid])
    assert moved[int(rid)] == pytest.approx((0.06, -0.04), abs=0.011)
    assert steppable(got, (0.35, -0.04)) == [True]
    _, moved = recall_tracked(before, before, lambda p: np.ones(len(p), bool), [rid], [rid])
    assert moved == {}  # where it was: no shift


@pytest.mark.parametrize("yaw", [0.0, 0.35])
def test_the_largest_stone_at_any_yaw_is_tracked_as_a_stone(yaw):
    """A 0.34 m square top turned 0.35 rad (random-moving 18's s7 was 0.30 m at 0.29 rad): its
    axis-aligned box has a 0.62 m diagonal, more than a stone's, but the stone is no larger for
    being turned; it moved 8 cm toward the robot and is found where it went."""
    old = slab("s", 0.45, 0.0, 0.34, 0.34, yaw=yaw)
    new = slab("s", 0.37, 0.0, 0.34, 0.34, yaw=yaw)
    before, _ = seen_from([old], 0.0, 0.0)
    now, in_view = seen_from([new], 0.0, 0.40)
    (rid,) = before.query(np.array([[0.45, 0.0]]))[0]
    got, moved = recall_tracked(before, now, in_view, [rid], movable=[rid])
    assert moved[int(rid)] == pytest.approx((-0.08, 0.0), abs=0.011)
    assert steppable(got, (0.26, 0.0)) == [True]  # its hidden near part, where it went


def test_a_stone_caught_mid_move_is_found_whole_on_the_next_map():
    """The swing's maps are fitted against its first (LandingMemory). A frame that sees only a strip
    of the stone half-way through its move takes it as held and recalls its old near part beside
    the strip: a smeared stone. Fitted against that map, the next frame found nothing and the
    hidden near part was lost (random-moving 18); fitted against the first, it finds the move."""
    old = slab("s", 0.45, 0.0, 0.30, 0.30, yaw=0.29)
    mid = slab("s", 0.40, -0.01, 0.30, 0.30, yaw=0.29)
    new = slab("s", 0.35, -0.03, 0.30, 0.30, yaw=0.29)
    first, _ = seen_from([old], 0.0, 0.0)
    landing = LandingMemory()
    ref, rid = landing.region_for(7, first, (0.45, 0.0))
    assert ref is first and rid >= 0
    strip, in_view = seen_from([mid], 0.0, 0.52)
    smeared = recall(ref, strip, in_view, [rid], [rid])
    # the rolling memory (that map, stone recalled) is not the swing's reference
    ref2, rid2 = landing.region_for(7, smeared, (0.40, -0.01))
    assert ref2 is first and rid2 == rid
    now, in_view = seen_from([new], 0.0, 0.40)
    got, moved = recall_tracked(ref2, now, in_view, [rid2], [rid2])
    assert moved[rid] == pytest.approx((-0.10, -0.03), abs=0.011)
    assert steppable(got, (0.25, -0.03)) == [True]  # its hidden near part, where it went
    # the next swing starts from the memory it is given
    assert landing.region_for(8, got, (0.35, -0.03))[0] is got
