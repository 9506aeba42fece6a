"""Whether the three processes would take a run's `--config` TOML: the launcher's pre-check.

It lives in deploy (the top layer) because it imports each process's own config loader, so the
pre-check cannot disagree with the processes that read the file.
"""

from __future__ import annotations

import importlib
import tomllib
from pathlib import Path

from shared.config import ConfigError, in_toml_terms

# The sections of the run's config TOML and who reads them: (module, loader). A loader takes the
# file's path (and the run's seed) and returns the process's config, or raises ConfigError /
# ValueError; the processes call the same functions, so the pre-check cannot disagree with them.
CONFIG_SECTIONS: dict[str, tuple[str, str]] = {
    "motion": ("motion_pc.node_config", "load_motion_config"),
    "vision": ("vision_pc.node", "load_vision_config"),
    "camera": ("sim.camera_node", "load_camera_config"),
}


def check_config(path: str | None, seed: int = 0) -> str | None:
    """Why the processes would refuse the `--config` file at `path` (one line, the field named in
    the file's own terms, e.g. "[vision] bogus: unknown setting"), or None if all three take it.

    Refused: an unreadable file, invalid TOML, a top-level table or key that no process reads, and
    whatever the owning process's loader refuses. Only the loaders of the sections present are
    imported, lazily: vision's pulls in the compiled planner, which a motion-only file need not
    pay for (a missing section gives that process its defaults)."""
    if path is None:
        return None
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        return f"cannot read it: {getattr(e, 'strerror', None) or e}"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        return f"not valid TOML: {e}"
    tables = ", ".join(f"[{k}]" for k in CONFIG_SECTIONS)
    for key, value in doc.items():
        if key not in CONFIG_SECTIONS:
            what = "unknown section" if isinstance(value, dict) else "unknown setting"
            return f"[{key}]: {what} (the processes read {tables})"
        if not isinstance(value, dict):
            return f"{key}: expected a table [{key}], got {type(value).__name__}"
    for name in doc:
        module, func = CONFIG_SECTIONS[name]
        loader = getattr(importlib.import_module(module), func)
        try:
            loader(str(path), seed) if name == "camera" else loader(str(path))
        except (ConfigError, ValueError, TypeError) as e:
            return in_toml_terms(str(e).removeprefix(f"{path}: "))
    return None
