"""shared.messages: symmetric codecs, strict decoding (only DecodeError ever escapes), property tests."""

from __future__ import annotations

import math
import sys

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from shared import codec
from shared import messages as m
from shared.codec import MESSAGE_TYPES, DecodeError, EncodeError, decode_any
from shared.latency import clock_domain, link_half_rtt_ns, link_one_way_ns, replan_latency_ns
from shared.messages import (
    BlockPose,
    Control,
    DepthFrame,
    Footstep,
    FootstepArray,
    Goal,
    Intrinsics,
    MapSummary,
    PlanRequest,
    Pose,
    Region,
    Status,
    WorldState,
)

IDENTITY = Pose(pos=(0.0, 0.0, 0.8), quat=(1.0, 0.0, 0.0, 0.0))
YAWED = Pose(pos=(0.1, -0.2, 0.75), quat=(math.cos(0.15), 0.0, 0.0, math.sin(0.15)))


# ---------------------------------------------------------------------------------------------
# Reference messages, one of each type
# ---------------------------------------------------------------------------------------------


def ref_footsteps() -> FootstepArray:
    steps = tuple(
        Footstep(
            side=("left", "right")[i % 2], x=0.3 * (i + 1), y=0.1 - 0.2 * (i % 2), z=0.02, yaw=0.1
        )
        for i in range(4)
    )
    return FootstepArray(
        seq=12,
        stamp_ns=5_000_000_000,
        sim_time_s=3.25,
        request_seq=7,
        request_stamp_ns=4_000_000_000,
        request_sim_time_s=3.2,
        frame_seq=98,
        request_to_publish_ns=3_000_000,
        planning_ns=2_500_000,
        mapping_ns=60_000_000,
        capture_to_map_ns=70_000_000,
        frame_age_ns=80_000_000,
        footsteps=steps,
        safety=(0.05, 0.04, 0.06, 0.03),
        score=4.2,
        samples=310,
        status="ok",
    )


def ref_world() -> WorldState:
    return WorldState(
        seq=3,
        stamp_ns=123_456_789,
        sim_time_s=1.5,
        torso=YAWED,
        left_foot=IDENTITY,
        right_foot=YAWED,
        left_contact=True,
        right_contact=False,
        blocks=(
            BlockPose(id="s1", pos=(0.45, 0.1, -0.03), quat=(1.0, 0.0, 0.0, 0.0)),
            BlockPose(id="s2", pos=(0.75, -0.08, -0.05), quat=YAWED.quat),
        ),
        phase="single",
        swing_side="right",
        phase_progress=0.4,
        step_index=2,
        qpos=np.linspace(-1.0, 1.0, 20),
        odom_torso=IDENTITY,
    )


def ref_request() -> PlanRequest:
    return PlanRequest(
        seq=7,
        stamp_ns=4_000_000_000,
        sim_time_s=3.2,
        reason="swing_refresh",
        phase="single",
        swing_side="right",
        step_index=5,
        target=Footstep(side="right", x=0.9, y=-0.1, z=0.0, yaw=0.0),
        stance=Footstep(side="left", x=0.6, y=0.1, z=0.0, yaw=0.0),
        swing_pos=(0.7, -0.1, 0.05),
        swing_remaining_s=0.2,
        goal=Goal(x=3.6, y=0.0),
    )


def ref_depth(h: int = 288, w: int = 320) -> DepthFrame:
    depth = (np.arange(h * w, dtype=np.uint32) % 5000).astype(np.uint16).reshape(h, w)
    return DepthFrame(
        seq=98,
        stamp_ns=4_900_000_000,
        sim_time_s=3.1,
        world_seq=186,
        intrinsics=Intrinsics(fx=252.0, fy=252.0, cx=159.5, cy=143.5, width=w, height=h),
        camera=YAWED,
        base=IDENTITY,
        depth=depth,
        odom_base=YAWED,
    )


def ref_map() -> MapSummary:
    outline = np.array([[0.3, 0.0], [0.6, 0.0], [0.6, 0.25], [0.3, 0.25]])
    grid = np.full((20, 30), np.nan, dtype=np.float32)
    grid[5:10, 5:10] = 0.02
    return MapSummary(
        seq=40,
        stamp_ns=4_970_000_000,
        sim_time_s=3.1,
        frame_seq=98,
        capture_stamp_ns=4_900_000_000,
        mapping_ns=60_000_000,
        stage_ns={"points": 4_000_000, "segment": 45_000_000},
        points=7800,
        regions=(
            Region(id=0, height_m=0.02, normal=(0.0, 0.0, 1.0), outline=outline, area_m2=0.075),
        ),
        grid_z=grid,
        grid_origin_xy=(0.2, -0.5),
        grid_resolution_m=0.05,
    )


def ref_status() -> Status:
    return Status(seq=1, stamp_ns=10, sim_time_s=None, process="vision", state="ready", pid=4242)


def ref_control() -> Control:
    return Control(seq=0, stamp_ns=11, sender="launcher", command="stop", reason="no valid plan")


REFERENCES = [ref_footsteps, ref_world, ref_request, ref_depth, ref_map, ref_status, ref_control]


def wire(msg: codec.Message) -> dict:
    return msgpack.unpackb(msg.encode(), raw=False)


def pack(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


@pytest.mark.parametrize("make", REFERENCES, ids=lambda f: f.__name__)
def test_reference_round_trip(make) -> None:
    msg = make()
    raw = msg.encode()
    back = type(msg).decode(raw)
    assert back == msg
    assert back.encode() == raw  # byte-stable
    assert decode_any(raw) == msg
    obj = msgpack.unpackb(raw, raw=False)
    # v2: WorldState.odom_torso and DepthFrame.odom_base (motion's own torso estimate),
    # FootstepArray.clock_domain (vision's clock), PlanRequest.other_foot (the other sole)
    # v3: FootstepArray.target_invalid (the held landing target failed on the map)
    want = {"world_state": 2, "depth_frame": 2, "footsteps": 3, "plan_request": 2}.get(msg.TYPE, 1)
    assert obj["_t"] == msg.TYPE and obj["_v"] == msg.SCHEMA_VERSION == want


def test_every_message_type_is_registered_and_covered() -> None:
    assert set(MESSAGE_TYPES) == {f().TYPE for f in REFERENCES}


def test_wire_form_of_a_footstep_array() -> None:
    obj = wire(ref_footsteps())
    assert obj["footsteps"][0] == {"side": "left", "x": 0.3, "y": 0.1, "z": 0.02, "yaw": 0.1}
    assert obj["request_stamp_ns"] == 4_000_000_000 and obj["frame_seq"] == 98
    assert len(ref_footsteps().encode()) < 1024  # a 4-footstep array is a small message


def test_depth_array_wire_form_and_read_only_view() -> None:
    frame = ref_depth()
    obj = wire(frame)
    assert obj["depth"]["dtype"] == "<u2" and obj["depth"]["shape"] == [288, 320]
    assert len(obj["depth"]["data"]) == 288 * 320 * 2
    back = DepthFrame.decode(frame.encode())
    assert back.depth.dtype == np.uint16 and not back.depth.flags.writeable
    assert np.array_equal(back.depth, frame.depth)


def test_equality_sees_array_and_field_differences() -> None:
    a, b = ref_depth(), ref_depth()
    assert a == b
    d = b.depth.copy()
    d[0, 0] += 1
    assert a != DepthFrame(**{**vars(b), "depth": d})
    assert ref_footsteps() != FootstepArray(**{**vars(ref_footsteps()), "score": 4.3})
    assert ref_map() == ref_map()  # NaN cells compare equal


def test_numpy_scalars_and_ints_encode_as_floats() -> None:
    fs = Footstep(side="left", x=np.float32(0.5), y=1, z=np.float64(0.0), yaw=np.int64(0))
    back = Footstep._from_wire(wire_record(fs))
    assert back == fs and all(type(v) is float for v in (back.x, back.y, back.z, back.yaw))


def wire_record(rec: object) -> dict:
    return msgpack.unpackb(pack(rec._to_wire()), raw=False)


def test_latency_helpers_without_a_shared_clock() -> None:
    reply = ref_footsteps()  # vision's stamp_ns is on another clock (5 s): never used
    # request sent at 4.000 s (motion clock), answer received at 4.010 s; vision held it 3 ms
    recv = 4_010_000_000
    assert link_half_rtt_ns(reply, recv) == 3_500_000
    assert link_one_way_ns(reply, recv) == (3_500_000, False)
    assert link_one_way_ns(reply, recv, "linux:a:1") == (3_500_000, False)  # reply names none
    assert replan_latency_ns(reply, recv, recv + 1_000_000) == 80_000_000 + 3_500_000 + 1_000_000
    failed = FootstepArray(
        **{
            **vars(reply),
            "frame_seq": None,
            "frame_age_ns": None,
            "footsteps": (),
            "safety": (),
            "status": "failed",
            "reason": "no map yet",
        }
    )
    assert replan_latency_ns(failed, recv, recv) is None
    assert link_one_way_ns(reply, reply.request_stamp_ns) == (0, False)  # clamped, never negative


def test_on_one_clock_the_link_is_the_answers_own_way() -> None:
    # the same exchange, vision on motion's clock: received the request at 4.005 s (a 5 ms way
    # there), held it 3 ms, published at 4.008 s; the answer's way back took 2 ms, not 3.5
    recv = 4_010_000_000
    reply = FootstepArray(
        **{**vars(ref_footsteps()), "stamp_ns": 4_008_000_000, "clock_domain": "linux:a:1"}
    )
    assert link_one_way_ns(reply, recv, "linux:a:1") == (2_000_000, True)
    assert replan_latency_ns(reply, recv, recv + 1_000_000, "linux:a:1") == 83_000_000
    # another host's clock, or none of ours: half the round trip
    assert link_one_way_ns(reply, recv, "linux:b:1") == (3_500_000, False)
    assert link_one_way_ns(reply, recv, "") == (3_500_000, False)
    # stamps that cannot be on one clock (published after the receipt, or before the request
    # reached vision) are not believed
    for stamp in (recv + 1, 4_001_000_000):
        odd = FootstepArray(**{**vars(reply), "stamp_ns": stamp})
        assert link_one_way_ns(odd, recv, "linux:a:1") == (3_500_000, False)


def test_the_clock_domain_names_this_kernels_monotonic_clock() -> None:
    d = clock_domain()
    assert d == clock_domain()
    if sys.platform.startswith("linux"):
        with open("/proc/sys/kernel/random/boot_id") as fh:
            assert fh.read().strip() in d
    arr = FootstepArray(**{**vars(ref_footsteps()), "clock_domain": d})
    assert FootstepArray.decode(arr.encode()).clock_domain == d


# ---------------------------------------------------------------------------------------------
# Strict decoding: each kind of bad payload
# ---------------------------------------------------------------------------------------------


def reject(cls: type[codec.Message], raw: object, *words: str) -> str:
    with pytest.raises(DecodeError) as ei:
        cls.decode(raw)  # type: ignore[arg-type]
    reason = ei.value.reason
    assert isinstance(ei.value, ValueError)
    for w in words:
        assert w in reason, reason
    assert "internal" not in reason
    return reason


def mutated(msg: codec.Message, **changes: object) -> bytes:
    obj = wire(msg)
    for k, v in changes.items():
        if v is DELETE:
            del obj[k]
        else:
            obj[k] = v
    return pack(obj)


DELETE = object()


@pytest.mark.parametrize(
    "raw, words",
    [
        (b"", ["msgpack"]),
        (b"\xc1", ["msgpack"]),  # a byte msgpack never uses
        (b"\x93\x01\x02\x03", ["list", "expected a message map"]),  # not a map
        (b"\x81\xa2_t\xc7\x01\x05x", ["wrong message type"]),  # ext type as the tag
        (b"\x81\x01\x02", ["msgpack"]),  # int map key
        ("not bytes", ["bytes"]),
        (None, ["bytes"]),
    ],
)
def test_garbage_is_refused(raw, words) -> None:
    reject(FootstepArray, raw, *words)
    with pytest.raises(DecodeError):
        decode_any(raw)  # type: ignore[arg-type]


def test_truncated_and_padded_payloads() -> None:
    raw = ref_footsteps().encode()
    for cut in (1, 10, len(raw) // 2, len(raw) - 1):
        reject(FootstepArray, raw[:cut])
    reject(FootstepArray, raw + b"\x00", "msgpack")


def test_wrong_message_type_and_version() -> None:
    reject(FootstepArray, ref_world().encode(), "wrong message type", "world_state")
    reject(FootstepArray, mutated(ref_footsteps(), _v=2), "schema version 2")
    reject(FootstepArray, mutated(ref_footsteps(), _v="1"), "schema version")
    reject(FootstepArray, mutated(ref_footsteps(), _v=DELETE), "schema version")
    with pytest.raises(DecodeError, match="unknown message type"):
        decode_any(mutated(ref_footsteps(), _t="teleport"))


def test_missing_and_extra_fields() -> None:
    reject(FootstepArray, mutated(ref_footsteps(), score=DELETE), "missing fields ['score']")
    reject(FootstepArray, mutated(ref_footsteps(), colour="red"), "unknown fields ['colour']")
    obj = wire(ref_footsteps())
    del obj["footsteps"][1]["yaw"]
    reject(FootstepArray, pack(obj), "footsteps[1]", "missing fields ['yaw']")
    obj = wire(ref_depth(4, 5))
    obj["depth"]["order"] = "F"
    reject(DepthFrame, pack(obj), "depth", "array map keys")


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("seq", True, ["seq", "integer", "bool"]),
        ("seq", 1.0, ["seq", "integer", "float"]),
        ("seq", -1, ["seq", "outside"]),
        ("score", 4, ["score", "float", "int"]),
        ("score", "4.2", ["score", "float", "str"]),
        ("score", float("nan"), ["score", "finite"]),
        ("score", float("inf"), ["score", "finite"]),
        ("status", "great", ["status", "not one of"]),
        ("reason", "x" * 257, ["reason", "at most 256"]),
        ("reason", b"bytes", ["reason", "string", "bytes"]),
        ("footsteps", {"a": 1}, ["footsteps", "array", "dict"]),
        ("footsteps", [None] * 17, ["footsteps", "17 items"]),
        ("safety", [0.1, 0.1, float("-inf"), 0.1], ["safety[2]", "finite"]),
        ("frame_seq", "98", ["frame_seq", "integer"]),
    ],
)
def test_wrong_types_and_values(field, value, words) -> None:
    reject(FootstepArray, mutated(ref_footsteps(), **{field: value}), *words)


def test_nested_field_errors_name_the_path() -> None:
    obj = wire(ref_footsteps())
    obj["footsteps"][2]["x"] = float("nan")
    reject(FootstepArray, pack(obj), "footsteps[2].x", "finite")
    obj = wire(ref_footsteps())
    obj["footsteps"][0]["side"] = "middle"
    reject(FootstepArray, pack(obj), "footsteps[0].side")
    obj = wire(ref_world())
    obj["torso"]["quat"] = [1.0, 1.0, 0.0, 0.0]
    reject(WorldState, pack(obj), "torso.quat", "norm")
    obj["torso"]["quat"] = [1.0, 0.0, 0.0]
    reject(WorldState, pack(obj), "torso.quat", "4 floats")
    obj = wire(ref_world())
    obj["blocks"][1]["pos"][0] = 1
    reject(WorldState, pack(obj), "blocks[1].pos[0]", "float")


def test_bad_arrays() -> None:
    good = wire(ref_depth(4, 5))

    def with_depth(**d: object) -> bytes:
        obj = wire(ref_depth(4, 5))
        obj["depth"] = {**good["depth"], **d}
        return pack(obj)

    reject(DepthFrame, with_depth(dtype="<f4"), "depth", "dtype")
    reject(DepthFrame, with_depth(dtype=">u2"), "depth", "dtype")
    reject(DepthFrame, with_depth(shape=[4, 5, 1]), "depth", "3-D")
    reject(DepthFrame, with_depth(shape=[4, -5]), "depth", "non-negative")
    reject(
        DepthFrame, with_depth(shape=[5, 4]), "depth shape [5, 4] differs from intrinsics [4, 5]"
    )
    reject(DepthFrame, with_depth(data=b"\x00" * 39), "39 bytes")
    reject(DepthFrame, with_depth(data="text"), "bin")
    reject(DepthFrame, with_depth(shape=[3000, 1], data=b"\x00" * 6000), "dimension 0 is 3000")
    big = [1100, 1000]  # each side allowed, the pixel count is not
    reject(DepthFrame, with_depth(shape=big, data=b"\x00" * (2 * 1100 * 1000)), "at most")
    # NaN in a float array that must be finite, and inf in the grid that only admits NaN
    obj = wire(ref_map())
    obj["regions"][0]["outline"]["data"] = np.array([[np.nan, 0.0]] * 4).tobytes()
    reject(MapSummary, pack(obj), "regions[0].outline", "NaN")
    grid = np.zeros((2, 2), np.float32)
    grid[0, 0] = np.inf
    obj = wire(ref_map())
    obj["grid_z"] = {"dtype": "<f4", "shape": [2, 2], "data": grid.tobytes()}
    reject(MapSummary, pack(obj), "inf")
    obj["regions"][0]["outline"]["shape"] = [2, 2]  # a polygon needs 3 vertices
    obj["regions"][0]["outline"]["data"] = b"\x00" * 32
    reject(MapSummary, pack(obj), "regions[0].outline", "dimension 0 is 2")


def test_cross_field_rules() -> None:
    reject(FootstepArray, mutated(ref_footsteps(), safety=[0.1]), "1 safety scores for 4 footsteps")
    reject(
        FootstepArray,
        mutated(ref_footsteps(), footsteps=[], safety=[]),
        "status 'ok' with no footsteps",
    )
    reject(FootstepArray, mutated(ref_footsteps(), frame_age_ns=None), "frame_seq and frame_age_ns")
    reject(PlanRequest, mutated(ref_request(), swing_side="left"), "swing_side equals stance.side")
    obj = wire(ref_world())
    obj["blocks"][1]["id"] = "s1"
    reject(WorldState, pack(obj), "duplicate block ids")
    reject(MapSummary, mutated(ref_map(), grid_resolution_m=0.0), "grid_resolution_m")


def test_table_keys_and_values_are_checked() -> None:
    reject(MapSummary, mutated(ref_map(), stage_ns={"segment": -1}), "stage_ns.segment", "outside")
    reject(MapSummary, mutated(ref_map(), stage_ns={"": 5}), "stage_ns.<key>", "empty")
    reject(MapSummary, mutated(ref_map(), stage_ns={f"s{i}": 1 for i in range(33)}), "33 entries")


def test_oversized_payload_is_refused_before_unpacking() -> None:
    reject(DepthFrame, b"\x00" * (codec.MAX_PAYLOAD_BYTES + 1), "at most")


def test_encode_refuses_invalid_messages_naming_the_field() -> None:
    fa = ref_footsteps()
    with pytest.raises(EncodeError, match=r"FootstepArray\.footsteps\[1\]\.y: must be finite"):
        FootstepArray(
            **{
                **vars(fa),
                "footsteps": (
                    fa.footsteps[0],
                    Footstep(side="right", x=0.0, y=math.nan, z=0.0, yaw=0.0),
                ),
            }
        ).encode()
    with pytest.raises(EncodeError, match="safety scores"):
        FootstepArray(**{**vars(fa), "safety": (0.1,)}).encode()
    with pytest.raises(EncodeError, match="depth: dtype float32"):
        DepthFrame(**{**vars(ref_depth(4, 5)), "depth": np.zeros((4, 5), np.float32)}).encode()
    with pytest.raises(EncodeError, match="seq: expected an integer, got bool"):
        Control(**{**vars(ref_control()), "seq": True}).encode()
    with pytest.raises(EncodeError, match="torso: expected Pose"):
        WorldState(**{**vars(ref_world()), "torso": (0.0, 0.0, 0.8)}).encode()
    with pytest.raises(TypeError):
        Status(seq=1)  # type: ignore[call-arg]  # required fields are required


# ---------------------------------------------------------------------------------------------
# Hypothesis: strategies derived from the field specs
# ---------------------------------------------------------------------------------------------


def _unit(n: int) -> st.SearchStrategy[tuple[float, ...]]:
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    vec = st.tuples(*[comp] * n).filter(lambda v: math.hypot(*v) > 0.1)
    return vec.map(lambda v: tuple(x / math.hypot(*v) for x in v))


def strategy(spec: codec.Spec) -> st.SearchStrategy:
    """Valid values of a spec (invariants of enclosing messages aside)."""
    if isinstance(spec, codec.Opt):
        return st.none() | strategy(spec.inner)
    if isinstance(spec, codec.Int):
        return st.integers(spec.lo, spec.hi)
    if isinstance(spec, codec.Real):
        return st.floats(
            min_value=spec.lo if math.isfinite(spec.lo) else None,
            max_value=spec.hi if math.isfinite(spec.hi) else None,
            allow_nan=False,
            allow_infinity=False,
        )
    if isinstance(spec, codec.Bool):
        return st.booleans()
    if isinstance(spec, codec.Text):
        if spec.choices is not None:
            return st.sampled_from(spec.choices)
        return st.text(min_size=1 if spec.nonempty else 0, max_size=min(spec.max_len, 12))
    if isinstance(spec, codec.Vec):
        if spec.unit:
            return _unit(spec.n)
        return st.tuples(*[st.floats(allow_nan=False, allow_infinity=False)] * spec.n)
    if isinstance(spec, codec.Seq):
        return st.lists(
            strategy(spec.item), min_size=spec.min_len, max_size=min(spec.max_len, 5)
        ).map(tuple)
    if isinstance(spec, codec.Table):
        return st.dictionaries(
            strategy(spec.key), strategy(spec.value), max_size=min(spec.max_len, 4)
        )
    if isinstance(spec, codec.Array):
        dims = tuple(
            st.integers(spec.min_dim, min(spec.max_dim, 6)) if d is None else st.just(d)
            for d in spec.shape
        )
        if spec.dtype.kind == "f":
            elems = st.floats(
                width=8 * spec.dtype.itemsize, allow_nan=not spec.check_finite, allow_infinity=False
            )
        else:
            elems = None
        return hnp.arrays(spec.dtype, st.tuples(*dims), elements=elems)
    if isinstance(spec, codec.Nested):
        return record_strategy(spec.cls)
    raise AssertionError(f"no strategy for {spec!r}")


def record_strategy(cls: type, **overrides: st.SearchStrategy) -> st.SearchStrategy:
    fields = {name: overrides.get(name, strategy(spec)) for name, spec in cls._specs}
    return st.builds(cls, **fields).filter(lambda r: r._invariant() is None)


@st.composite
def depth_frames(draw: st.DrawFn) -> DepthFrame:
    h, w = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    intr = draw(record_strategy(Intrinsics, width=st.just(w), height=st.just(h)))
    depth = draw(hnp.arrays(np.uint16, (h, w)))
    return draw(record_strategy(DepthFrame, intrinsics=st.just(intr), depth=st.just(depth)))


@st.composite
def footstep_arrays(draw: st.DrawFn) -> FootstepArray:
    n = draw(st.integers(0, m.MAX_FOOTSTEPS))
    steps = draw(st.lists(record_strategy(Footstep), min_size=n, max_size=n).map(tuple))
    safety = draw(st.lists(strategy(codec.Real()), min_size=n, max_size=n).map(tuple))
    status = draw(st.sampled_from(("partial", "failed") if n == 0 else m.PLAN_STATUSES))
    frame_seq = draw(st.none() | st.integers(0, 10**9))
    age = None if frame_seq is None else draw(st.integers(0, 10**12))
    return draw(
        record_strategy(
            FootstepArray,
            footsteps=st.just(steps),
            safety=st.just(safety),
            status=st.just(status),
            frame_seq=st.just(frame_seq),
            frame_age_ns=st.just(age),
        )
    )


MESSAGE_STRATEGIES = {
    WorldState: record_strategy(
        WorldState,
        blocks=st.lists(record_strategy(BlockPose), max_size=4, unique_by=lambda b: b.id).map(
            tuple
        ),
    ),
    PlanRequest: record_strategy(PlanRequest),
    DepthFrame: depth_frames(),
    FootstepArray: footstep_arrays(),
    MapSummary: record_strategy(MapSummary),
    Status: record_strategy(Status),
    Control: record_strategy(Control),
}
any_message = st.one_of(*MESSAGE_STRATEGIES.values())
FAST = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def test_strategies_cover_every_message_type() -> None:
    assert set(MESSAGE_STRATEGIES) == set(MESSAGE_TYPES.values())


@FAST
@given(any_message)
def test_property_round_trip(msg: codec.Message) -> None:
    raw = msg.encode()
    back = type(msg).decode(raw)
    assert back == msg
    assert back.encode() == raw
    assert decode_any(raw) == msg


@FAST
@given(st.binary(max_size=300))
def test_fuzz_random_bytes(raw: bytes) -> None:
    for cls in MESSAGE_STRATEGIES:
        try:
            cls.decode(raw)
        except DecodeError as e:
            assert "internal" not in e.reason, e.reason
    try:
        decode_any(raw)
    except DecodeError:
        pass


msgpack_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=8,
)


def _slots(obj: object) -> list[tuple[object, object]]:
    """Every (container, key) inside an unpacked msgpack tree."""
    out: list[tuple[object, object]] = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((obj, k))
            out.extend(_slots(v))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.append((obj, i))
            out.extend(_slots(v))
    return out


@FAST
@given(any_message, st.data())
def test_fuzz_mutated_valid_payloads(msg: codec.Message, data: st.DataObject) -> None:
    obj = msgpack.unpackb(msg.encode(), raw=False)
    for _ in range(data.draw(st.integers(1, 3))):
        slots = _slots(obj)
        container, key = data.draw(st.sampled_from(slots))
        op = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if op == "replace":
            container[key] = data.draw(msgpack_values)  # type: ignore[index]
        elif op == "delete":
            del container[key]  # type: ignore[attr-defined]
        elif isinstance(container, dict):
            container[data.draw(st.text(max_size=6))] = data.draw(msgpack_values)
        else:
            container.append(data.draw(msgpack_values))  # type: ignore[attr-defined]
    raw = pack(obj)
    try:
        back = type(msg).decode(raw)
    except DecodeError as e:
        assert "internal" not in e.reason, e.reason
    else:
        assert type(back).decode(back.encode()) == back  # whatever decodes is a valid message


@FAST
@given(any_message, st.data())
def test_fuzz_flipped_bytes(msg: codec.Message, data: st.DataObject) -> None:
    raw = bytearray(msg.encode())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    try:
        back = type(msg).decode(bytes(raw))
    except DecodeError as e:
        assert "internal" not in e.reason, e.reason
    else:
        assert type(back).decode(back.encode()) == back


def test_records_without_arrays_hash_by_value() -> None:
    a = Footstep(side="left", x=1, y=0.0, z=0.0, yaw=0.0)
    b = Footstep(side="left", x=1.0, y=0.0, z=0.0, yaw=0.0)
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert hash(ref_footsteps()) == hash(FootstepArray.decode(ref_footsteps().encode()))
    with pytest.raises(TypeError):
        hash(ref_depth(2, 2))  # holds an array: unhashable, like the array itself
    assert ref_world().block_poses()["s2"].pos == (0.75, -0.08, -0.05)
