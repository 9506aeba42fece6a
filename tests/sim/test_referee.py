"""sim/referee.py: which landings stand, from the course's ground truth."""

from __future__ import annotations

from types import SimpleNamespace

from sim.catalog import load_course
from sim.course import Block
from sim.referee import Referee, landing_held, steps_off_block
from sim.world import World

# two 0.4 m tops meeting flush at x = 0.4 at one height, and a lower one beyond a gap
A = Block("a", (0.2, 0.0, -0.05), (0.4, 0.4, 0.1))
B = Block("b", (0.6, 0.0, -0.05), (0.4, 0.4, 0.1))
LOW = Block("low", (1.2, 0.0, -0.15), (0.4, 0.4, 0.1))
BLOCKS = [A, B, LOW]


def test_a_sole_inside_its_block_stands() -> None:
    assert landing_held("a", 0.05, (0.2, 0.0, 0.0, 0.0), BLOCKS)
    assert landing_held("a", None, (0.2, 0.0, 0.0, 0.0), BLOCKS)  # no margin measured: the block


def test_a_sole_on_no_block_does_not_stand() -> None:
    assert not landing_held(None, None, (0.9, 0.0, -0.1, 0.0), BLOCKS)


def test_a_sole_across_two_flush_tops_at_one_height_stands() -> None:
    # centre on a, 5 cm over its edge onto b (same height): the rest of the sole is on b
    assert landing_held("a", -0.05, (0.4, 0.0, 0.0, 0.0), BLOCKS)


def test_a_sole_over_an_edge_into_a_gap_or_a_step_down_does_not_stand() -> None:
    assert not landing_held("b", -0.03, (0.78, 0.0, 0.0, 0.0), BLOCKS)  # over b's far edge
    assert not landing_held("low", -0.03, (1.02, 0.0, -0.1, 0.0), BLOCKS)  # over low's near edge


def test_steps_off_block_names_the_landings_that_do_not_stand() -> None:
    steps = [
        SimpleNamespace(index=0, block="a", edge_margin_m=0.05, landed=(0.2, 0.0, 0.0, 0.0)),
        SimpleNamespace(index=1, block="b", edge_margin_m=-0.03, landed=(0.78, 0.0, 0.0, 0.0)),
        SimpleNamespace(index=2, block=None, edge_margin_m=None, landed=(0.9, 0.0, -0.1, 0.0)),
    ]
    assert steps_off_block(steps, BLOCKS) == [1, 2]


def test_the_referee_reads_the_worlds_truth_for_the_summary() -> None:
    course = load_course("stepping-stones")
    world = World(course)
    ref = Referee(world)
    left, right = ref.soles()
    assert left == world.sole_pose("left") and right == world.sole_pose("right")
    assert left[1] > right[1]  # left is left
    assert [b.id for b in ref.blocks_now()] == [b.id for b in course.blocks]
    assert ref.fall_reason is None  # standing
