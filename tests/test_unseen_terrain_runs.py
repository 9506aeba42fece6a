"""Issue 15's regression runs: seeds of every random course family walked in lockstep, each a full
`stepstone run` (camera, vision and motion over Zenoh on loopback), two at a time through
`stepstone eval`'s own task runner. Each must complete with every landing on its block.

Per family, the first seed failed on the code before issue 15 (the cause that code gave is noted
beside it, from `docs/2026-12-20-unseen-terrain.md`) and the second is one more; later seeds
failed on the code before a later fix (noted beside them).

Every seed here walks under other draws of the depth noise too (`[camera] noise_draw` 1 and 2):
lockstep is deterministic on one machine, but another machine's floating point differs in the last
bits, and a seed that only some draws walk passes or fails by the machine, not by the code
(`docs/2026-12-21-knife-edge-seeds.md`: random-turn 23 stops in 3 of 9 draws, and is left out).
"""

from __future__ import annotations

import pytest

from deploy.evaluate import Task, failure_cause, run_local

pytestmark = pytest.mark.slow

SEEDS: dict[str, tuple[int, ...]] = {
    "random-stones": (1, 4),  # before: stopped at step 2, no valid footstep off the platform
    # 9, 3: before: stopped at step 0, no valid footstep off the platform; on 8aa0539 (before
    # the remembered ground), 25: the stone moved back under the torso, landed 3.4 cm over its
    # edge; 10: stopped at step 0, no room on the start platform to turn; on bc08bdd, 29: the
    # old target kept (trusted where the swing foot hid the moved stone's edge), landed 2 cm over
    # it; 12: the re-target 2.9 cm away held back by motion's deadband, landed 0.4 cm over; on
    # fadec15, 24 (since redrawn: its stone moved into a dead end, docs/courses.md) landed over
    # the moved stone's edge; walks with the stone fitted against the swing's first map
    # (LandingMemory, also pinned by tests/vision_pc/test_remembered_ground.py)
    "random-moving": (9, 3, 25, 10, 29, 12),
    "random-narrow": (2, 3),  # before: stopped at step 0, no valid footstep onto the beam
    # 0, 1: before: stopped at step 0, no valid footstep; on cb6545b, 23: fell after a 32 cm
    # mid-swing re-target for a better objective
    "random-stairs": (0, 1, 23),
    # 0, 5: before: stopped at step 0, no valid footstep (23, which pinned the beam lanes of
    # `_strip_margins`, walks in 6 of 9 noise draws only; the lanes are pinned by
    # tests/vision_pc/test_planner.py)
    "random-turn": (0, 5),
    "random-mixed": (3, 7),  # before: stopped at step 17, 4.6 m in, no valid footstep
}


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, int], dict]:
    tasks = [Task(c, s) for c, seeds in SEEDS.items() for s in seeds]
    return {(r["task_course"], r["seed"]): r for r in run_local(tasks, 2, lambda r: None)}


@pytest.mark.parametrize(("course", "seed"), [(c, s) for c, seeds in SEEDS.items() for s in seeds])
def test_the_course_is_walked_with_every_landing_on_its_block(runs, course, seed) -> None:
    r = runs[(course, seed)]
    assert r["result"] == "completed", failure_cause(r)
    assert r["failure"] is None, failure_cause(r)
    assert all(st["block"] is not None and st["edge_margin_m"] >= 0 for st in r["steps"])
