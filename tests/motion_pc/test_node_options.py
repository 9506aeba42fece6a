"""motion_pc/node_config.py: `MotionOptions` from the `stepstone motion` command line."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from deploy.cli import build_parser
from motion_pc.node_config import MotionOptions


def test_every_option_comes_from_its_flag() -> None:
    ns = build_parser().parse_args(
        ["motion", "--course", "flat", "--seed", "4", "--mode", "lockstep", "--log", "a.mcap"]
        + ["--summary", "s.json", "--timeout", "12.5", "--wait-peers", "3", "--log-depth", "2"]
        + ["--log-rotate-mb", "5", "--log-rotate-s", "60", "--log-keep", "3"]
    )
    assert MotionOptions.from_args(ns) == MotionOptions(
        mode="lockstep",
        seed=4,
        timeout_s=12.5,
        log="a.mcap",
        log_depth=2,
        log_rotate_mb=5.0,
        log_rotate_s=60.0,
        log_keep=3,
        wait_peers_s=3.0,
        summary="s.json",
    )


def test_the_defaults_are_the_parsers() -> None:
    opts = MotionOptions.from_args(build_parser().parse_args(["motion", "--course", "flat"]))
    assert opts.mode == "realtime" and not opts.lockstep
    assert opts.timeout_s is None and opts.log is None and opts.summary is None
    assert opts.wait_peers_s == 30.0 and opts.log_depth == 0


def test_a_namespace_without_the_rotation_flags_has_none() -> None:
    ns = argparse.Namespace(
        mode="lockstep", seed=0, timeout=None, log=None, log_depth=0, wait_peers=1.0, summary=None
    )
    opts = MotionOptions.from_args(ns)
    assert opts.lockstep and (opts.log_rotate_mb, opts.log_rotate_s, opts.log_keep) == (None,) * 3


def test_the_options_are_frozen() -> None:
    opts = MotionOptions(mode="lockstep", seed=0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.seed = 1  # type: ignore[misc]
