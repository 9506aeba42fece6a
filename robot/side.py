"""The robot's two sides: their names, their index in motion's arrays, their sign along y.

Motion's arrays and the SDB's side column index the feet (`LEFT` 0, `RIGHT` 1, `NO_SIDE` -1);
the planner's rows carry the lateral sign (+1 left, -1 right: the side a foot sits on, +y left).
"""

from __future__ import annotations

from typing import Literal

Side = Literal["left", "right"]

LEFT, RIGHT, NO_SIDE = 0, 1, -1
SIDE_NAMES: tuple[Side, Side] = ("left", "right")  # by index
SIDE_INDEX: dict[str, int] = {"left": LEFT, "right": RIGHT}
SIDE_SIGN: dict[str, int] = {"left": 1, "right": -1}
SIDE_OF_SIGN: dict[int, Side] = {1: "left", -1: "right"}


def other_side(side: str) -> Side:
    """The other foot's side."""
    return "right" if side == "left" else "left"


def alternate_side(i: int) -> Side:
    """The side of the `i`-th footstep of a walk that starts with the left foot."""
    return "left" if i % 2 == 0 else "right"
