"""Course → MJCF fragments shared by the physics world and the depth camera."""

from __future__ import annotations

import math

from sim.course import Course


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


def _quat(yaw: float, tilt: tuple[float, float] = (0.0, 0.0)) -> str:
    return " ".join(f"{v:.9g}" for v in block_quat(yaw, tilt))


def block_body_name(block_id: str) -> str:
    return f"block_{block_id}"


def blocks_mjcf(
    course: Course, *, rgba_static: str = "0.55 0.55 0.6 1", rgba_movable: str = "0.8 0.5 0.3 1"
) -> str:
    """Worldbody XML for the course's blocks and pit floor.

    Static blocks are geoms of the world body; movable blocks are mocap bodies (moved by events).
    Each block's geom is named `block_<id>`; the floor geom is `pit_floor`.
    """
    parts = []
    if course.floor_z is not None:
        parts.append(
            f'<geom name="pit_floor" type="plane" size="50 50 0.1" pos="0 0 {course.floor_z:.9g}" '
            f'rgba="0.2 0.25 0.3 1"/>'
        )
    for b in course.blocks:
        name = block_body_name(b.id)
        hs = " ".join(f"{s / 2:.9g}" for s in b.size)
        c = " ".join(f"{v:.9g}" for v in b.center)
        if b.movable:
            parts.append(
                f'<body name="{name}" mocap="true" pos="{c}" quat="{_quat(b.yaw, b.tilt)}">'
                f'<geom name="{name}" type="box" size="{hs}" rgba="{rgba_movable}"/></body>'
            )
        else:
            parts.append(
                f'<geom name="{name}" type="box" size="{hs}" pos="{c}" quat="{_quat(b.yaw, b.tilt)}" rgba="{rgba_static}"/>'
            )
    return "\n".join(parts)
