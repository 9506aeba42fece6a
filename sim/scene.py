"""Course -> MuJoCo model elements (through `mujoco.MjSpec`), shared by the physics world and the
depth camera."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from sim.course import Block, Course

if TYPE_CHECKING:  # imported where used: sim.camera picks the GL backend before `import mujoco`
    import mujoco


def block_quat(
    yaw: float, tilt: tuple[float, float] = (0.0, 0.0)
) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a block's orientation: R = Rz(yaw) Ry(pitch) Rx(roll), tilt = (roll, pitch)."""
    roll, pitch = tilt
    cz, sz = math.cos(yaw / 2), math.sin(yaw / 2)
    cy, sy = math.cos(pitch / 2), math.sin(pitch / 2)
    cx, sx = math.cos(roll / 2), math.sin(roll / 2)
    return (
        cz * cy * cx + sz * sy * sx,
        cz * cy * sx - sz * sy * cx,
        cz * sy * cx + sz * cy * sx,
        sz * cy * cx - cz * sy * sx,
    )


def _g9(v: float) -> float:
    """`v` rounded to 9 significant digits, as the former MJCF text had it (`%.9g`): the models,
    and so lockstep runs, stay bit-identical to the ones built from that text."""
    return float(f"{v:.9g}")


def _quat(yaw: float, tilt: tuple[float, float] = (0.0, 0.0)) -> list[float]:
    return [_g9(v) for v in block_quat(yaw, tilt)]


RGBA_STATIC = (0.55, 0.55, 0.6, 1.0)
RGBA_MOVABLE = (0.8, 0.5, 0.3, 1.0)
RGBA_FLOOR = (0.2, 0.25, 0.3, 1.0)


def block_body_name(block_id: str) -> str:
    return f"block_{block_id}"


def add_course(
    worldbody: mujoco.MjsBody,
    course: Course,
    *,
    reverse: bool = False,
    mocap_bodies: Sequence[mujoco.MjsBody] | None = None,
    rgba_static: Sequence[float] = RGBA_STATIC,
    rgba_movable: Sequence[float] = RGBA_MOVABLE,
) -> None:
    """Add the course's pit floor and blocks to `worldbody` through the MjSpec API.

    No course text goes through XML: ids and names are plain attribute values of the spec's
    elements, so nothing in a course can add elements or attributes to the model.
    Static blocks are geoms of the world body; movable blocks are mocap bodies (moved by events).
    Each block's geom is named `block_<id>`; the floor geom is `pit_floor`.

    Order: the floor then the blocks in course order, or (`reverse`) the blocks in reverse course
    order then the floor. `mocap_bodies`: empty bodies already in place (one per movable block, in
    the order they are filled) that the movable blocks fill instead of appending new bodies.
    """
    import mujoco

    items: list[Block | None] = [None, *course.blocks]
    if reverse:
        items.reverse()
    free = list(mocap_bodies) if mocap_bodies is not None else None
    for b in items:
        if b is None:
            if course.floor_z is not None:
                worldbody.add_geom(
                    name="pit_floor",
                    type=mujoco.mjtGeom.mjGEOM_PLANE,
                    size=[50.0, 50.0, 0.1],
                    pos=[0.0, 0.0, _g9(course.floor_z)],
                    rgba=list(RGBA_FLOOR),
                )
            continue
        name = block_body_name(b.id)
        half = [_g9(v / 2) for v in b.size]
        pos = [_g9(v) for v in b.center]
        if b.movable:
            if free is None:
                body = worldbody.add_body()
            elif free:
                body = free.pop(0)
            else:
                raise ValueError("fewer mocap bodies in place than movable blocks")
            body.name = name
            body.mocap = True
            body.pos = pos
            body.quat = _quat(b.yaw, b.tilt)
            body.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half, rgba=list(rgba_movable)
            )
        else:
            worldbody.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=half,
                pos=pos,
                quat=_quat(b.yaw, b.tilt),
                rgba=list(rgba_static),
            )
    if free:
        raise ValueError("more mocap bodies in place than movable blocks")
