"""The course reaches the MuJoCo model through `mujoco.MjSpec`, never as XML text (issue 17): block
ids and course names with quotes or angle brackets give exactly the course's blocks, nothing else."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

import robot
from sim.camera import CameraConfig, DepthCamera
from sim.course import Block, Course
from sim.courses import BUILTIN
from sim.scene import block_body_name, block_quat
from sim.world import World, build_mjcf, build_spec

NASTY = (
    's"1',
    "<b>",
    "x' pos='9 9 9",
    'y" pos="9 9 9" contype="0',
    '"/><body name="evil"><geom size="1"/></body><geom name="z',
    "a&amp;b",
)


def nasty_course() -> Course:
    blocks = [Block("start", (0.0, 0.0, -0.05), (0.8, 0.8, 0.1))]
    for i, bid in enumerate(NASTY):
        blocks.append(Block(bid, (0.6 + 0.4 * i, 0.0, -0.05), (0.3, 0.3, 0.1), movable=i % 2 == 1))
    return Course(
        name='evil"<name> & \' model="x',
        blocks=tuple(blocks),
        start=(0.0, 0.0, 0.0),
        goal=(3.0, 0.0),
        floor_z=-0.6,
    )


def _names(m: mujoco.MjModel, obj: mujoco.mjtObj, n: int) -> list[str]:
    return [mujoco.mj_id2name(m, obj, i) or "" for i in range(n)]


def _check_blocks(m: mujoco.MjModel, course: Course, extra_bodies: set[str]) -> None:
    ids = [b.id for b in course.blocks]
    want = {block_body_name(i) for i in ids}
    geoms = [g for g in _names(m, mujoco.mjtObj.mjOBJ_GEOM, m.ngeom) if g.startswith("block_")]
    assert sorted(geoms) == sorted(want)  # one geom per block, exactly the course's names
    bodies = set(_names(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody))
    movable = {block_body_name(b.id) for b in course.blocks if b.movable}
    assert bodies - extra_bodies == movable | {"world"}  # no body the course did not ask for
    for b in course.blocks:
        g = m.geom(block_body_name(b.id))
        assert g.size == pytest.approx([s / 2 for s in b.size])
        assert m.geom_contype[g.id] == 1 and m.geom_conaffinity[g.id] == 1
        if b.movable:
            body = m.body(block_body_name(b.id))
            assert m.body_mocapid[body.id] >= 0
            assert m.body_pos[body.id] == pytest.approx(b.center)
        else:
            assert m.geom_bodyid[g.id] == 0
            assert m.geom_pos[g.id] == pytest.approx(b.center)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pit_floor") >= 0
    # course geoms: the blocks and the pit floor, nothing more
    course_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 or _is_block_body(m, g)]
    assert len(course_geoms) == len(course.blocks) + 1


def _is_block_body(m: mujoco.MjModel, g: int) -> bool:
    return (m.body(m.geom_bodyid[g]).name or "").startswith("block_")


def test_world_model_has_exactly_the_courses_blocks():
    c = nasty_course()
    w = World(c)
    robot_bodies = {
        mujoco.mj_id2name(w.model, mujoco.mjtObj.mjOBJ_BODY, i)
        for i in range(w.model.nbody)
        if w._is_robot_body(i)
    }
    assert robot.TORSO_BODY in robot_bodies
    _check_blocks(w.model, c, robot_bodies)
    # the robot is untouched: the same bodies, joints and actuators as biped.xml alone
    bare = mujoco.MjModel.from_xml_path(str(robot.MODEL_PATH))
    assert w.model.nbody == bare.nbody + sum(b.movable for b in c.blocks)
    assert w.model.njnt == bare.njnt and w.model.nu == bare.nu
    # the world runs: movable blocks reset to their centres
    w.reset(w.data.ctrl[w._act].copy())
    assert w.world_state().blocks[NASTY[1]][:3] == pytest.approx(c.block(NASTY[1]).center)
    w.close()


def test_build_mjcf_escapes_what_it_writes():
    c = nasty_course()
    m = mujoco.MjModel.from_xml_string(build_mjcf(c))
    bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)}
    robot_bodies = {n for n in bodies if n and not n.startswith("block_") and n != "world"}
    _check_blocks(m, c, robot_bodies)


def test_camera_model_has_exactly_the_courses_blocks():
    c = nasty_course()
    with DepthCamera(c, CameraConfig(backend="raycast")) as cam:
        _check_blocks(cam.model, c, {"camera_rig"})
        assert cam.model.ncam == 1
        cam.set_block_pose(NASTY[1], (1.0, 2.0, 3.0))
        assert cam.movable_blocks() == [b.id for b in c.blocks if b.movable]


def _mjb(m: mujoco.MjModel) -> bytes:
    buf = np.zeros(mujoco.mj_sizeModel(m), dtype=np.uint8)
    mujoco.mj_saveModel(m, None, buf)
    return buf.tobytes()


def _reference_mjcf(course: Course) -> str:
    """The MJCF text the world was built from before MjSpec (quoted here, for safe ids only)."""

    def g(vs) -> str:
        return " ".join(f"{v:.9g}" for v in vs)

    parts = []
    if course.floor_z is not None:
        parts.append(
            f'<geom name="pit_floor" type="plane" size="50 50 0.1" pos="0 0 {course.floor_z:.9g}" '
            'rgba="0.2 0.25 0.3 1"/>'
        )
    for b in course.blocks:
        n, hs, c, q = (
            block_body_name(b.id),
            g(s / 2 for s in b.size),
            g(b.center),
            g(block_quat(b.yaw, b.tilt)),
        )
        if b.movable:
            parts.append(
                f'<body name="{n}" mocap="true" pos="{c}" quat="{q}"><geom name="{n}" type="box" '
                f'size="{hs}" rgba="0.8 0.5 0.3 1"/></body>'
            )
        else:
            parts.append(
                f'<geom name="{n}" type="box" size="{hs}" pos="{c}" quat="{q}" '
                'rgba="0.55 0.55 0.6 1"/>'
            )
    root = ET.parse(robot.MODEL_PATH).getroot()
    wb = root.find("worldbody")
    for el in ET.fromstring(f"<worldbody>{''.join(parts)}</worldbody>"):
        wb.insert(0, el)
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("name", ["moving-stone", "stepping-stones", "stairs"])
def test_world_model_is_the_one_the_mjcf_text_gave(name):
    """Same elements in the same order and the same numbers: lockstep runs do not change."""
    c = BUILTIN[name](2)
    ref = mujoco.MjModel.from_xml_string(_reference_mjcf(c))
    assert _mjb(build_spec(c).compile()) == _mjb(ref)
