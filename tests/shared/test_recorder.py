"""MCAP flight recorder: a synthetic 3-second walk logged through `RunLogger`, read back whole by
the mcap Python reader, by our own recovering reader and by the TypeScript `@mcap/core`; schemas
checked; truncated and SIGKILLed logs recovered."""

from __future__ import annotations

import base64
import io
import json
import math
import os
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from shared import foxglove as fg
from shared.log_reader import LogReader, read_log, recover_log
from shared.log_schemas import CHANNELS, schema_of
from shared.recorder import LogError, Recorder, encode_json
from shared.recorder_bench import bench_logging_overhead
from shared.run_logger import RunLogger, open_run_log
from shared.stats import summarize_ms

REPO = Path(__file__).resolve().parents[2]
TS_READER = Path(__file__).resolve().parent / "ts_reader"

# ---------------------------------------------------------------------------------------------
# A fake 3-second walk (also used by test_analysis.py)

STEP_T_S, SINGLE_T_S = 0.5, 0.4  # one step: single support then 0.1 s double support
MOVED_BLOCK, MOVE_DY_M = "s3", 0.08


def fake_course() -> list[dict]:
    blocks = [{"id": "start", "center": [0.0, 0.0, -0.05], "size": [0.8, 0.8, 0.1]}]
    for k in range(1, 6):
        blocks.append(
            {
                "id": f"s{k}",
                "center": [0.3 + 0.3 * k, 0.1 if k % 2 else -0.1, -0.04],
                "size": [0.28, 0.26, 0.1],
                "yaw": 0.05 * k,
                "movable": k == 3,
            }
        )
    blocks.append({"id": "end", "center": [2.3, 0.0, -0.05], "size": [0.8, 0.8, 0.1]})
    return blocks


def write_fake_walk(
    path: Path,
    seed: int = 0,
    duration_s: float = 3.0,
    depth_every: int = 3,
    pause_every: int = 0,
    **recorder_kw: object,
) -> dict:
    """Log a plausible 3 s walk with every channel; returns what was written (the ground truth).
    `pause_every` > 0 sleeps 2 ms every that many ticks (lets the writer flush, and rotate, mid-run);
    `recorder_kw` go to the `Recorder`."""
    rng = np.random.default_rng(seed)
    lg = open_run_log(path, t0_ns=1_700_000_000_000_000_000, depth_every=depth_every, **recorder_kw)
    blocks = fake_course()
    lg.log_config({"course": "fake", "controller": {"step_time_s": STEP_T_S, "gains": [1.0, 2.0]}})
    lg.log_course(blocks, sim_time_s=0.0)
    lg.log_event("start", "walk started", sim_time_s=0.0)
    # footholds: one per stone, alternating, left first (s1 at y=+0.1)
    plan = [
        [
            "left" if k % 2 else "right",
            b["center"][0],
            b["center"][1],
            b["center"][2] + 0.05,
            b["yaw"],
        ]
        for k, b in enumerate(blocks[1:6], start=1)
    ]
    lat: dict[str, list[float]] = {"mapping": [], "planning": [], "link": [], "replan": []}
    period_ms, compute_ms, overruns, steps, mid_swing = [], [], 0, [], []
    n_ticks = int(round(duration_s * 500))
    spikes = set(rng.choice(np.arange(100, n_ticks), size=4, replace=False).tolist())
    lg.log_sdb("initial", True, "", True, plan, False, sim_time_s=0.0)
    step_k = 0
    next_map, next_grid, map_seq, plan_seq = 0.0, 0.0, 0, 0
    q = np.zeros(12)
    moved = False
    feet = {"left": [0.0, 0.1, 0.0, 0.0], "right": [0.0, -0.1, 0.0, 0.0]}  # sole poses x, y, z, yaw
    for tick in range(n_ticks):
        if pause_every and tick % pause_every == 0:
            time.sleep(0.002)
        t = tick * 0.002
        spike = tick in spikes
        c = float(rng.normal(0.35, 0.03)) + (2.4 if spike else 0.0)
        p = float(rng.normal(2.0, 0.01)) + (c - 2.0 if spike else 0.0)
        overrun = c > 2.0
        overruns += overrun
        period_ms.append(p)
        compute_ms.append(c)
        lg.log_tick(t, p, c, p - c, overrun, tick)
        # gait: step k is in single support on [k*T, k*T + Ts), landing at k*T + Ts
        k, tau = int(t // STEP_T_S), t % STEP_T_S
        single = tau < SINGLE_T_S and k < len(plan)
        com_ref = np.array([0.6 * t, 0.05 * math.sin(math.pi * t / STEP_T_S), 0.8])
        com = com_ref + rng.normal(0, 0.002, 3)
        support = plan[k - 1] if 0 < k <= len(plan) else ["both", 0.0, 0.0, 0.0, 0.0]
        zmp_ref = np.array([support[1], support[2]])
        zmp = zmp_ref + rng.normal(0, 0.005, 2)
        swing = None
        if single:
            tgt = plan[k]
            s = tau / SINGLE_T_S
            swing = np.array(
                [tgt[1] - 0.6 * (1 - s), tgt[2], tgt[3] + 0.05 * math.sin(math.pi * s)]
            )
        q[:] = 0.1 * np.sin(t + np.arange(12))
        lg.log_state(
            t,
            com_ref=com_ref,
            com=com,
            zmp_ref=zmp_ref,
            zmp=zmp,
            cp_ref=com_ref[:2],
            cp=com[:2],
            swing_ref=swing,
            phase=f"single_{plan[k][0]}" if single else "double",
            q=q,
            q_ref=q * 0.9,
        )
        if swing is not None:  # the swinging sole follows its reference, the other one stands
            feet[plan[k][0]] = [*swing, plan[k][4]]
        lg.log_tf(
            t,
            com,
            (1.0, 0.0, 0.0, 0.0),
            (0.1, 0.0, 0.3),
            (0.96, 0.0, 0.28, 0.0),
            feet_pos=[feet["left"][:3], feet["right"][:3]],
            feet_rot=[fg.quat_yaw(feet["left"][3]), fg.quat_yaw(feet["right"][3])],
        )
        # the movable stone is pulled 0.1 s into the swing onto it; vision replans mid-swing
        if single and plan[k][0] and k == 2 and not moved and tau >= 0.1:
            moved = True
            b = blocks[3]
            new_c = [b["center"][0], b["center"][1] + MOVE_DY_M, b["center"][2]]
            lg.log_block_moved(MOVED_BLOCK, new_c, sim_time_s=t)
            lg.log_sdb(
                "vision",
                False,
                "reach: footstep 0 too far",
                False,
                plan[k:],
                True,
                sim_time_s=t + 0.01,
                attempted=[[plan[k][0], 5.0, 0.0, 0.0, 0.0]],
            )
            old = list(plan[k])
            plan[k] = [old[0], old[1], old[2] + MOVE_DY_M, old[3], old[4]]
            lg.log_sdb("vision", True, "", True, plan[k:], True, sim_time_s=t + 0.03)
            mid_swing.append({"sim_time_s": t + 0.03, "shift_m": MOVE_DY_M})
        if single and tau + 0.002 >= SINGLE_T_S - 1e-9 and k == step_k:
            tgt = plan[k]
            landed = [
                tgt[1] + float(rng.normal(0, 0.004)),
                tgt[2] + float(rng.normal(0, 0.004)),
                tgt[3],
                tgt[4] + float(rng.normal(0, 0.01)),
            ]
            rec = {
                "index": k,
                "foot": tgt[0],
                "block": f"s{k + 1}",
                "target": [tgt[1], tgt[2], tgt[3], tgt[4]],
                "landed": landed,
                "edge_margin_m": round(0.13 / 2 - 0.03 - abs(landed[1] - tgt[2]), 4),
                "replanned_mid_swing": k == 2,
            }
            rec["landing_error_m"] = math.hypot(landed[0] - tgt[1], landed[1] - tgt[2])
            lg.log_step_landed(rec, sim_time_s=t + 0.002)
            steps.append(rec)
            step_k += 1
        # vision at 15 Hz: map, plan, link; grid at 2 Hz; depth frames
        if t >= next_map:
            next_map += 1 / 15
            map_seq += 1
            m_ms, pl_ms, li_ms = (
                float(rng.lognormal(np.log(30), 0.2)),
                float(rng.lognormal(np.log(5), 0.3)),
                float(rng.lognormal(np.log(0.4), 0.3)),
            )
            rp_ms = 33.0 + m_ms + pl_ms + li_ms + float(rng.uniform(0, 2))
            lg.log_map_summary(
                map_seq,
                {"points": 4.0, "segment": m_ms - 8, "grid": 4.0},
                [
                    {
                        "id": i,
                        "height_m": b["center"][2] + 0.05,
                        "outline": [
                            [x, y]
                            for x, y in np.array(b["center"][:2])
                            + 0.13 * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
                        ],
                    }
                    for i, b in enumerate(blocks[1:4])
                ],
                sim_time_s=t,
            )
            depth = np.full((48, 64), 1.2) + 0.01 * rng.standard_normal((48, 64))
            lg.log_depth(
                depth,
                frame_seq=map_seq,
                intrinsics=(50.0, 50.0, 32.0, 24.0),
                camera_pos=(t * 0.6, 0, 1.1),
                camera_quat_wxyz=(0.96, 0.0, 0.28, 0.0),
                sim_time_s=t,
            )
            for kind, v in (
                ("mapping", m_ms),
                ("planning", pl_ms),
                ("link", li_ms),
                ("replan", rp_ms),
            ):
                lg.log_latency(kind, v, sim_time_s=t)
                lat[kind].append(v)
            plan_seq += 1
            lg.log_footsteps_received(
                plan_seq,
                plan_seq,
                plan[min(k, len(plan) - 1) :],
                [0.9] * len(plan[min(k, len(plan) - 1) :]),
                mapping_ms=m_ms,
                planning_ms=pl_ms,
                link_ms=li_ms,
                replan_ms=rp_ms,
                frame_age_ms=40.0,
                sim_time_s=t,
            )
        if t >= next_grid:
            next_grid += 0.5
            h = np.full((40, 30), np.nan)
            h[5:20, 5:25] = -0.0
            lg.log_grid(h, (t * 0.6, -0.15), 0.01, sim_time_s=t)
    lg.log_event("stop", "reached the goal", sim_time_s=duration_s)
    summary = {
        "course": "fake",
        "seed": seed,
        "mode": "lockstep",
        "result": "completed",
        "sim_time_s": duration_s,
        "distance_m": 1.5,
        "mean_speed_mps": 0.5,
        "steps": [
            {
                k: s[k]
                for k in (
                    "index",
                    "foot",
                    "block",
                    "target",
                    "landed",
                    "edge_margin_m",
                    "replanned_mid_swing",
                )
            }
            for s in steps
        ],
        "latency_ms": {
            k: {kk: summarize_ms(v)[kk] for kk in ("p50", "p99", "max", "n")}
            for k, v in lat.items()
        },
        "loop": {
            "rate_hz": 500,
            "period_ms": {kk: summarize_ms(period_ms)[kk] for kk in ("p50", "p99", "max")},
            "compute_ms": {kk: summarize_ms(compute_ms)[kk] for kk in ("p50", "p99", "max")},
            "overruns": overruns,
            "ticks": n_ticks,
        },
        "log": str(path),
        "wall_s": 2.0,
        "cpu": {
            "motion": {
                "cpu_s": 0.5,
                "core_share": 0.25,
                "threads": {"loop": {"cpu_s": 0.4, "core_share": 0.2}, "log_writer": None},
            },
            "vision": {"cpu_s": 0.75, "core_share": 0.375},
            "camera": None,
            "total_core_share": 0.625,
            "measured": ["motion", "vision"],
        },
    }
    lg.log_summary(summary, sim_time_s=duration_s)
    stats = lg.close()
    return {
        "latency": lat,
        "period_ms": period_ms,
        "compute_ms": compute_ms,
        "overruns": overruns,
        "ticks": n_ticks,
        "steps": steps,
        "mid_swing": mid_swing,
        "summary": summary,
        "stats": stats,
        "blocks": blocks,
    }


@pytest.fixture(scope="module")
def walk(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("rec") / "walk.mcap"
    return path, write_fake_walk(path)


def _mcap_messages(path: Path) -> list[tuple]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [
            (ch.topic, msg.log_time, msg.data, sc.name if sc else None)
            for sc, ch, msg in reader.iter_messages(log_time_order=False)
        ]


# ---------------------------------------------------------------------------------------------
# The log reads whole, every channel has a schema, Foxglove schemas are used and payloads match


def test_log_reads_whole_with_the_mcap_reader(walk: tuple[Path, dict]) -> None:
    path, truth = walk
    assert truth["stats"]["dropped"] == 0 and truth["stats"]["errors"] == 0
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts: dict[str, int] = {}
        for _, ch, _ in reader.iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    assert summary.statistics.message_count == sum(counts.values()) == truth["stats"]["written"]
    assert summary.statistics.chunk_count > 1  # chunked
    assert {c.compression for c in summary.chunk_indexes} <= {"zstd", "lz4"}  # compressed
    assert {k: v for k, v in truth["stats"]["per_topic"].items() if v} == counts
    assert counts["/loop"] == truth["ticks"] == 1500
    assert set(counts) == set(CHANNELS)  # the fake walk exercises every channel
    for ch in summary.channels.values():
        sc = summary.schemas[ch.schema_id]
        assert ch.schema_id != 0 and sc.encoding == "jsonschema" and ch.message_encoding == "json"
        assert json.loads(sc.data) == schema_of(ch.topic)


def test_foxglove_well_known_schemas_are_used(walk: tuple[Path, dict]) -> None:
    path, _ = walk
    r = LogReader(path).scan()
    used = {c.schema_name for c in r.channels.values() if c.schema_name.startswith("foxglove.")}
    assert used >= {
        "foxglove.SceneUpdate",
        "foxglove.FrameTransform",
        "foxglove.Grid",
        "foxglove.Log",
    }
    for c in r.channels.values():
        if c.schema_name.startswith("foxglove."):
            assert c.schema == fg.SCHEMAS[c.schema_name]


def test_every_payload_validates_against_its_channel_schema(walk: tuple[Path, dict]) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path, _ = walk
    reader = LogReader(path)
    validators: dict[str, object] = {}
    n = 0
    for m in reader.messages():
        if m.topic not in validators:
            ch = next(c for c in reader.channels.values() if c.topic == m.topic)
            cls = jsonschema.validators.validator_for(
                ch.schema, default=jsonschema.Draft202012Validator
            )
            cls.check_schema(ch.schema)
            validators[m.topic] = cls(ch.schema)
        validators[m.topic].validate(m.data)
        n += 1
    assert n == sum(reader.counts().values())
    # the schemas are strict enough to catch a broken payload
    v = jsonschema.Draft202012Validator(fg.SCHEMAS["foxglove.FrameTransform"])
    good = fg.frame_transform(5, "world", "torso", (0, 0, 1), (1, 0, 0, 0))
    assert v.is_valid(good)
    assert not v.is_valid({k: val for k, val in good.items() if k != "rotation"})
    loop = jsonschema.Draft202012Validator(schema_of("/loop"))
    assert not loop.is_valid(
        {
            "tick": 1,
            "sim_time_s": 0.0,
            "period_ms": "2",
            "compute_ms": 0.1,
            "slack_ms": 1.9,
            "overrun": False,
        }
    )


def test_scene_and_grid_contents(walk: tuple[Path, dict]) -> None:
    path, truth = walk
    scenes = [m.data for m in read_log(path, topics=["/scene"])]
    course = [e for s in scenes for e in s["entities"] if e["id"] == "course"]
    assert len(course[0]["cubes"]) == len(truth["blocks"])
    moved0 = course[0]["cubes"][3]["pose"]["position"]["y"]
    moved1 = course[-1]["cubes"][3]["pose"]["position"]["y"]
    assert moved1 - moved0 == pytest.approx(MOVE_DY_M)
    landed = [e for s in scenes for e in s["entities"] if e["id"] == "landed"]
    assert len(landed[-1]["cubes"]) == len(truth["steps"])
    planned = [e for s in scenes for e in s["entities"] if e["id"] == "planned"]
    assert planned and planned[0]["cubes"][0]["color"] != landed[-1]["cubes"][0]["color"]
    grid = next(read_log(path, topics=["/map/grid"])).data
    h, origin, res = fg.grid_heights(grid)
    assert h.shape == (40, 30) and res == 0.01 and origin[1] == -0.15
    assert np.isnan(h[0, 0]) and h[10, 10] == 0.0
    tfs = [m.data for m in read_log(path, topics=["/tf"])]
    assert {(t["parent_frame_id"], t["child_frame_id"]) for t in tfs} == {
        ("world", "torso"),
        ("torso", "camera"),
        ("world", "left_foot"),
        ("world", "right_foot"),
    }
    robot_ents = [e for s in scenes for e in s["entities"] if e["id"].startswith("robot_")]
    assert sorted((e["id"], e["frame_id"], e["frame_locked"]) for e in robot_ents) == [
        ("robot_camera", "camera", True),
        ("robot_left_foot", "left_foot", True),
        ("robot_right_foot", "right_foot", True),
        ("robot_torso", "torso", True),
    ]


def test_depth_frames_are_16bit_pngs(walk: tuple[Path, dict]) -> None:
    path, _ = walk
    imgs = [m for m in read_log(path, topics=["/depth"])]
    infos = [m for m in read_log(path, topics=["/depth/info"])]
    assert imgs and len(imgs) == len(infos)
    assert [i.log_time_ns for i in imgs] == [i.log_time_ns for i in infos]
    png = base64.b64decode(imgs[0].data["data"])
    depth = fg.decode_png16(png).astype(float) * infos[0].data["depth_scale_m"]
    assert depth.shape == (48, 64) and np.allclose(depth, 1.2, atol=0.05)
    frames = [i.data["frame_seq"] for i in infos]
    assert frames == sorted(frames) and frames[1] - frames[0] == 3  # depth_every=3


def test_png16_round_trip_and_other_decoders(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    img = (rng.random((37, 53)) * 65535).astype(np.uint16)
    png = fg.encode_png16(img)
    assert np.array_equal(fg.decode_png16(png), img)
    # Foxglove's CompressedImage "png": a 16-bit (bit depth 16), grayscale (colour type 0) PNG
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR"
    w, h, bits, colour = struct.unpack(">IIBB", png[16:26])
    assert (w, h, bits, colour) == (53, 37, 16, 0)
    # another decoder (libpng, through open3d) reads the same values
    o3d = pytest.importorskip("open3d")
    (tmp_path / "d.png").write_bytes(png)
    assert np.array_equal(np.asarray(o3d.io.read_image(str(tmp_path / "d.png"))), img)
    # and ours refuses what is not 16-bit grayscale, saying so
    pil = pytest.importorskip("PIL.Image")
    buf = io.BytesIO()
    pil.fromarray((img >> 8).astype(np.uint8)).save(buf, "PNG")
    with pytest.raises(ValueError, match="16-bit"):
        fg.decode_png16(buf.getvalue())
    with pytest.raises(ValueError, match="PNG"):
        fg.decode_png16(b"not a png at all")


def test_read_log_matches_the_mcap_reader(walk: tuple[Path, dict]) -> None:
    path, _ = walk
    ours = [(m.topic, m.log_time_ns, encode_json(m.data)) for m in read_log(path)]
    theirs = [(t, lt, data) for t, lt, data, _ in _mcap_messages(path)]
    assert [(t, lt) for t, lt, _ in ours] == [(t, lt) for t, lt, _ in theirs]
    assert all(
        json.loads(a) == json.loads(b) for (_, _, a), (_, _, b) in zip(ours, theirs, strict=True)
    )
    r = LogReader(path).scan()
    assert r.complete and r.truncated_bytes == 0 and r.bad_chunks == 0
    assert r.metadata["recorder"]["dropped"] == "0"


# ---------------------------------------------------------------------------------------------
# Crash safety


def test_truncated_log_yields_a_prefix_of_the_messages(
    walk: tuple[Path, dict], tmp_path: Path
) -> None:
    path, _ = walk
    full = [(m.topic, m.log_time_ns, m.sequence) for m in read_log(path)]
    data = path.read_bytes()
    cuts = sorted({*np.linspace(9, len(data) - 1, 40).astype(int).tolist(), len(data) - 30})
    last = -1
    for cut in cuts:
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        got = [(m.topic, m.log_time_ns, m.sequence) for m in read_log(p)]
        assert got == full[: len(got)]
        assert len(got) >= last  # more file, never fewer messages
        last = len(got)
    assert last == len(full)  # cut inside the summary section: every message is still there
    p.write_bytes(data[: len(data) - 30])  # inside the footer record
    r = LogReader(p).scan()
    assert r.complete is False and r.message_count == len(full)


def test_recover_log_rewrites_an_indexed_file(walk: tuple[Path, dict], tmp_path: Path) -> None:
    path, _ = walk
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    expect = [(m.topic, m.log_time_ns) for m in read_log(cut)]
    assert 0 < len(expect)
    fixed = tmp_path / "fixed.mcap"
    assert recover_log(cut, fixed) == len(expect)
    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary().statistics.message_count == len(expect)
        got = [(ch.topic, m.log_time) for _, ch, m in reader.iter_messages(log_time_order=False)]
    assert got == expect


CHILD = textwrap.dedent("""
    import os, sys, time
    from shared.run_logger import open_run_log
    log = open_run_log(sys.argv[1], t0_ns=0)
    fd = os.open(sys.argv[2], os.O_WRONLY | os.O_CREAT, 0o644)
    n, period, t_next = 0, 0.001, time.perf_counter()
    while True:
        if log.log_tick(n * 0.002, 2.0, 0.3, 1.7, False, n):
            n += 1
        if n % 10 == 0:
            os.pwrite(fd, b"%12d" % n, 0)  # messages handed to the recorder so far
        t_next += period
        d = t_next - time.perf_counter()
        if d > 0:
            time.sleep(d)
""")


@pytest.mark.slow
def test_sigkilled_writer_leaves_a_readable_log(tmp_path: Path) -> None:
    log, counter = tmp_path / "killed.mcap", tmp_path / "count"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(log), str(counter)], env=env)
    try:
        deadline = time.monotonic() + 30
        reported = 0
        while reported < 2500 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            if counter.exists() and counter.stat().st_size:
                reported = int(counter.read_bytes().strip() or 0)
        assert proc.poll() is None, "the logging child died by itself"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    written = int(counter.read_bytes().strip())
    assert written >= 2500
    reader = LogReader(log)
    ticks = [m.data["tick"] for m in reader.messages(topics=["/loop"])]
    assert not reader.complete  # no footer: the writer never closed the file
    assert ticks == list(range(len(ticks)))  # a gap-free prefix
    assert len(ticks) >= 0.9 * written, f"recovered {len(ticks)} of {written}"


# ---------------------------------------------------------------------------------------------
# The real-time side never blocks or raises


def test_record_drops_and_counts_instead_of_blocking_or_raising(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "q.mcap", queue_size=5)
    cid = rec.add_channel("/x", "X", {"type": "object"})
    with rec._lock:  # the writer thread cannot drain while we hold its lock: the queue fills
        accepted = [rec.record("/x", i, {"i": i}) for i in range(8)]
        assert rec.record("/nope", 0, {}) is False
    assert accepted == [True] * 5 + [False] * 3
    while rec.stats()["queued"]:  # let the writer drain
        time.sleep(0.01)
    assert rec.record_id(cid, 9, object()) is True  # queued; fails to encode on the writer thread
    assert rec.record_id(cid, 10, {"nan": float("nan"), "arr": np.arange(3)}) is True
    st = rec.close()
    assert (
        st["dropped"] == 3 and st["unknown_topic"] == 1 and st["errors"] == 1 and st["written"] == 6
    )
    assert rec.record("/x", 11, {}) is False  # after close: dropped, not raised
    msgs = list(read_log(tmp_path / "q.mcap"))
    assert [m.data for m in msgs][-1] == {"nan": None, "arr": [0, 1, 2]}


def test_run_logger_never_raises_on_bad_arguments(tmp_path: Path) -> None:
    lg = open_run_log(tmp_path / "bad.mcap")
    assert lg.log_tick(float("nan"), 2.0, 0.3, 1.7, False, 0) is False
    assert (
        lg.log_state(
            0.0,
            com_ref=None,
            com=1,
            zmp_ref=(0, 0),
            zmp=(0, 0),
            cp_ref=(0, 0),
            cp=(0, 0),
            swing_ref=None,
            phase="x",
            q=(),
            q_ref=(),
        )
        is False
    )
    assert lg.log_step_landed({"index": 0}) is False
    assert lg.log_block_moved("no-such-block", (0, 0, 0)) is False
    assert lg.log_sdb("v", True, "", True, [("left", "a", 0, 0, 0)], False) is False
    st = lg.close()
    assert st["logger_errors"] == 5


def test_state_is_decimated_to_its_rate(tmp_path: Path) -> None:
    lg = RunLogger(Recorder(tmp_path / "rate.mcap"), state_rate_hz=100.0, t0_ns=0)
    z3, z2 = np.zeros(3), np.zeros(2)
    kept = sum(
        lg.log_state(
            k * 0.002,
            com_ref=z3,
            com=z3,
            zmp_ref=z2,
            zmp=z2,
            cp_ref=z2,
            cp=z2,
            swing_ref=None,
            phase="double",
            q=np.zeros(12),
            q_ref=np.zeros(12),
        )
        for k in range(1000)
    )
    lg.close()
    times = [
        m.data["sim_time_s"] for m in read_log(tmp_path / "rate.mcap", topics=["/robot/state"])
    ]
    assert kept == len(times) == 200  # 2 s at 100 Hz
    assert np.allclose(np.diff(times), 0.01)


def test_state_snapshot_is_taken_at_the_call(tmp_path: Path) -> None:
    """The controller reuses its arrays every tick: the log must hold the values at call time."""
    lg = RunLogger(Recorder(tmp_path / "snap.mcap"), t0_ns=0)
    com, z2 = np.array([1.0, 2.0, 3.0]), np.zeros(2)
    lg.log_state(
        0.0,
        com_ref=com,
        com=com,
        zmp_ref=z2,
        zmp=z2,
        cp_ref=z2,
        cp=z2,
        swing_ref=None,
        phase="double",
        q=np.zeros(12),
        q_ref=np.zeros(12),
    )
    com[:] = -1.0
    lg.close()
    (m,) = list(read_log(tmp_path / "snap.mcap", topics=["/robot/state"]))
    assert m.data["com"] == [1.0, 2.0, 3.0] and m.log_time_ns == 0


def test_unreadable_files_raise_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="no such file"):
        LogReader(tmp_path / "missing.mcap")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        LogReader(tmp_path / "empty.mcap")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(LogError, match="not an MCAP"):
        LogReader(tmp_path / "junk.mcap")


def test_bench_logging_overhead_reports_its_figures() -> None:
    r = bench_logging_overhead(n=40, block=10)
    assert r["n"] == 40 and r["tick_without_ms"]["n"] == 40 and r["dropped"] == 0
    # 40 ticks; state and 3 frames at 100 Hz over 40 ticks at 500 Hz in blocks of 10; the robot
    assert r["messages"] == 40 + 8 + 3 * 8 + 1
    assert {"p50_ms", "p99_ms", "added_p50_ms", "added_p99_ms"} <= set(r)


# ---------------------------------------------------------------------------------------------
# An independent reader: TypeScript @mcap/core


def _ts_reader_ready() -> str | None:
    """None when node + @mcap/core are usable (installing them if needed), else why not."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        return "node/npm not installed"
    if (TS_READER / "node_modules" / "@mcap" / "core").is_dir():
        return None
    cmd = [
        npm,
        "ci" if (TS_READER / "package-lock.json").exists() else "install",
        "--ignore-scripts",
        "--no-audit",
        "--no-fund",
        "--loglevel=error",
    ]
    try:
        r = subprocess.run(cmd, cwd=TS_READER, capture_output=True, text=True, timeout=180)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"npm install failed: {e}"
    if r.returncode != 0:
        return f"npm install failed (registry unreachable?): {r.stderr.strip()[-300:]}"
    return None


def test_typescript_mcap_reader_agrees(walk: tuple[Path, dict]) -> None:
    why = _ts_reader_ready()
    if why is not None:
        pytest.skip(f"independent TypeScript reader unavailable: {why}")
    path, truth = walk
    r = subprocess.run(
        ["node", str(TS_READER / "read_mcap.mjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    python_counts = LogReader(path).scan().counts()
    assert out["indexed"] == python_counts == out["stream"]
    assert out["statisticsMessageCount"] == truth["stats"]["written"] and out["streamDone"]
    assert all(
        c["schemaEncoding"] == "jsonschema" and c["schemaName"] for c in out["channels"].values()
    )


# ---------------------------------------------------------------------------------------------
# Rotation: size-capped parts, each a complete MCAP; the set reads back as one log


def _rotated_walk(tmp_path: Path, **kw: object) -> tuple[Path, dict]:
    path = tmp_path / "rot.mcap"
    truth = write_fake_walk(path, pause_every=40, chunk_size=8 * 1024, flush_interval_s=0.002, **kw)
    return path, truth


def test_rotated_parts_are_each_a_complete_self_contained_mcap(tmp_path: Path) -> None:
    path, truth = _rotated_walk(tmp_path, max_file_bytes=40_000)
    files = [Path(f) for f in truth["stats"]["files"]]
    assert len(files) >= 3 and files[0] == path and truth["stats"]["parts_deleted"] == 0
    assert files[1].name == "rot.0001.mcap" and all(f.exists() for f in files)
    run_ids = set()
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, validate_crcs=True)
            summary = reader.get_summary()  # a footer and summary section: a finished file
            assert summary is not None and summary.statistics is not None
            topics = {ch.topic for ch in summary.channels.values()}
            assert topics == set(CHANNELS), f.name  # every channel and schema in every part
            for ch in summary.channels.values():
                assert json.loads(summary.schemas[ch.schema_id].data) == schema_of(ch.topic)
            msgs = [(ch.topic, m) for _, ch, m in reader.iter_messages(log_time_order=False)]
            assert sum(1 for t, _ in msgs if t == "/config") >= 1, f.name  # latched copy
            scene = [json.loads(m.data) for t, m in msgs if t == "/scene"]
            assert any(e["id"] == "course" for s_ in scene for e in s_["entities"]), f.name
            # the robot, drawn once at the start, is latched into every part
            assert any(e["id"] == "robot_torso" for s_ in scene for e in s_["entities"]), f.name
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            assert "run_logger" in meta and meta["stepstone"]["first_file"] == "rot.mcap"
            run_ids.add(meta["stepstone"]["run_id"])
    assert len(run_ids) == 1
    # a part given alone reads alone (latched state included)
    alone = {m.topic for m in read_log(files[1])}
    assert "/config" in alone and "/loop" in alone


def test_rotated_set_reads_back_as_one_log(tmp_path: Path) -> None:
    path, truth = _rotated_walk(tmp_path, max_file_bytes=40_000)
    plain = tmp_path / "plain.mcap"
    write_fake_walk(plain)

    def rows(p: Path) -> list[tuple]:
        out = []
        for m in read_log(p):
            d = dict(m.data, log="") if m.topic == "/summary" else m.data  # the path differs
            out.append((m.topic, m.sequence, encode_json(d)))
        return out

    got, want = rows(path), rows(plain)
    assert sorted(got) == sorted(want)  # each message exactly once: latched copies skipped
    ticks = [m.data["tick"] for m in read_log(path, topics=["/loop"])]
    assert ticks == list(range(truth["ticks"]))  # in order across the parts
    reader = LogReader(path).scan()
    assert reader.complete and len(reader.parts) == len(truth["stats"]["files"])
    assert reader.skipped_latched > 0
    assert reader.counts() == LogReader(plain).scan().counts()


def test_keep_bounds_the_files_on_disk_and_keeps_the_first(tmp_path: Path) -> None:
    path, truth = _rotated_walk(tmp_path, max_file_bytes=25_000, max_files=3)
    st = truth["stats"]
    on_disk = sorted(tmp_path.glob("rot*.mcap"))
    assert len(on_disk) == 3 and path in on_disk
    assert st["parts_deleted"] >= 1 and st["parts_written"] == 3 + st["parts_deleted"]
    assert st["bytes_on_disk"] == sum(p.stat().st_size for p in on_disk)
    reader = LogReader(path)
    msgs = list(reader.messages())
    topics = {m.topic for m in msgs}
    assert {"/config", "/summary", "/events", "/loop"} <= topics
    ticks = [m.data["tick"] for m in msgs if m.topic == "/loop"]
    assert ticks[0] == 0 and ticks[-1] == truth["ticks"] - 1  # start and end, a gap between
    assert ticks == sorted(ticks) and len(ticks) < truth["ticks"]


def test_time_based_rotation(tmp_path: Path) -> None:
    path, truth = _rotated_walk(tmp_path, max_file_s=0.05)
    assert truth["stats"]["parts_written"] >= 2
    assert [m.data["tick"] for m in read_log(path, topics=["/loop"])] == list(range(truth["ticks"]))


def test_landed_soles_in_the_scene_are_bounded(tmp_path: Path) -> None:
    from shared.run_logger import LANDED_CUBES_MAX

    lg = open_run_log(tmp_path / "many.mcap")
    n = LANDED_CUBES_MAX + 40
    for k in range(n):
        lg.log_step_landed(
            {
                "index": k,
                "foot": "left",
                "block": "b",
                "target": [k, 0, 0, 0],
                "landed": [k, 0, 0, 0],
                "edge_margin_m": 0.05,
            },
            sim_time_s=k * 0.5,
        )
    lg.close()
    scenes = [m.data for m in read_log(tmp_path / "many.mcap", topics=["/scene"])]
    last = [e for e in scenes[-1]["entities"] if e["id"] == "landed"][0]["cubes"]
    assert len(last) == LANDED_CUBES_MAX
    assert last[-1]["pose"]["position"]["x"] == n - 1  # the newest are kept
    assert len(list(read_log(tmp_path / "many.mcap", topics=["/steps/landed"]))) == n


def test_rotation_arguments_are_checked(tmp_path: Path) -> None:
    for kw in ({"max_file_bytes": 0}, {"max_file_s": -1.0}, {"max_files": 1}):
        with pytest.raises(ValueError):
            Recorder(tmp_path / "x.mcap", **kw)


def test_analyze_reads_a_rotated_set_like_one_file(tmp_path: Path) -> None:
    from shared.analysis import analyze

    path, _ = _rotated_walk(tmp_path, max_file_bytes=40_000)
    plain = tmp_path / "plain.mcap"
    write_fake_walk(plain)
    a, b = analyze(path), analyze(plain)
    assert len(a["files"]) >= 3 and b["files"] == [str(plain)]
    assert a["agreement"]["ok"], a["agreement"]
    for k in ("latency_ms", "loop", "steps", "mid_swing", "sdb", "topics", "messages", "events"):
        assert a[k] == b[k], k
