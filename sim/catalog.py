"""A course by name (a built-in course or random family of `sim.courses`) or from a JSON file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim import courses
from sim.course import Course, CourseError, clip_text, parse_course


def load_course(name_or_path: str | Path, seed: int = 0) -> Course:
    """A built-in course or random family by name (randomised by `seed` >= 0) or a JSON file."""
    s = str(name_or_path)
    named = courses.BUILTIN.get(s) or courses.RANDOM_FAMILIES.get(s)
    if named is not None:
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise CourseError("seed", f"must be an integer >= 0, got {seed!r}")
        return named(seed)
    p = Path(s)
    shown = clip_text(s, 120, tail=40)  # a path: a little more than other values, file name last
    try:
        exists = p.exists()
    except (OSError, ValueError):  # e.g. a name too long for the file system
        exists = False
    if not exists:
        raise CourseError(
            "course",
            f"{shown!r} is neither a built-in course ({', '.join(courses.BUILTIN)}), a random "
            f"family ({', '.join(courses.RANDOM_FAMILIES)}) nor a file",
        )
    try:
        data = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise CourseError("course", f"cannot read {shown}: {clip_text(str(e), 160)}") from None
    except json.JSONDecodeError as e:
        raise CourseError(
            "course", f"{shown} is not valid JSON: {clip_text(str(e), 160)}"
        ) from None
    except RecursionError:
        raise CourseError(
            "course", f"{shown}: arrays/objects nested too deeply to be a course"
        ) from None
    try:
        return parse_course(data)
    except RecursionError:  # nesting the decoder took but a check could not walk
        raise CourseError(
            "course", f"{shown}: arrays/objects nested too deeply to be a course"
        ) from None
