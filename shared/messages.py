"""What the processes say to each other (paper Fig. 2: Vision PC <-> Motion PC), as msgpack messages.

Each message is a frozen, keyword-only dataclass declared once with field *specs*; the specs give both
the codec and the validation, so `encode()` / `decode()` are symmetric and strict:

    raw = FootstepArray(seq=1, ...).encode()        # EncodeError if the message is not valid
    msg = FootstepArray.decode(raw)                  # DecodeError (a ValueError) and nothing else
    msg = decode_any(raw)                            # dispatch on the type tag

Wire format: a msgpack map ``{"_t": TYPE, "_v": SCHEMA_VERSION, <field>: <value>, ...}``; nested
records are maps too, numpy arrays are ``{"dtype": "<u2", "shape": [h, w], "data": <bin>}``
(little-endian, C order). Decoding refuses: bytes that are not msgpack, another message type,
another schema version, missing or extra fields, wrong types (bool is not int, int is not float),
NaN/inf where a finite number is needed, out-of-range numbers, arrays of the wrong dtype/shape or too
large, strings too long or outside their choices, and broken cross-field invariants. Decoded arrays
are read-only views of the received bytes.

Clocks. Every message carries ``stamp_ns``, the time it was made on its *sender's* clock
(`time.monotonic_ns`), and the simulation time ``sim_time_s``. Two hosts' clocks are never compared:
the latencies of INTERFACES.md §3 are built from round trips and from durations measured where they
happen, unless both ends read the *same* clock (one kernel: `clock_domain()` equal), see
`link_one_way_ns` and `replan_latency_ns`:

- mapping  = `MapSummary.mapping_ns` (vision clock: depth frame in -> map out),
- planning = `FootstepArray.planning_ns` (vision clock: map + request in -> array out),
- link     = on one clock (vision and motion on one host): motion's receive - `stamp_ns`, the
             one-way transport itself; otherwise (motion's receive - `request_stamp_ns` -
             `request_to_publish_ns`) / 2, half of the request/answer round trip on the motion
             clock minus the time vision held the request,
- replan   = `frame_age_ns` (vision clock: capture -> publish) + link + (SDB apply - receive,
             motion clock).

Frames and units: SI, world frame x forward, y left, z up; quaternions are (w, x, y, z) unit
quaternions; yaw in rad about z; sides are "left" / "right".
"""

from __future__ import annotations

import abc
import dataclasses
import math
import operator
import os
import typing
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

MAX_PAYLOAD_BYTES = 8 * 1024 * 1024  # larger payloads are refused before unpacking
INT64_MAX = 2**63 - 1
MAX_FOOTSTEPS = 16  # paper §V plans at most 4; the wire bound leaves room
MAX_BLOCKS = 256
MAX_REGIONS = 256
MAX_POLYGON_VERTICES = 1024
MAX_DEPTH_DIM = 2048  # pixels per side
MAX_DEPTH_PIXELS = 1024 * 1024  # 320 x 288 typical (Azure Kinect WFOV binned)
MAX_GRID_DIM = 1024  # cells per side of MapSummary.grid_z
MAX_QPOS = 256
MAX_NAME_LEN = 64
MAX_TEXT_LEN = 256

SIDES = ("left", "right")
PHASES = ("standing", "double", "single", "stopping")
REQUEST_REASONS = ("startup", "single_support_start", "swing_refresh")
PLAN_STATUSES = ("ok", "partial", "failed")
PROCESS_STATES = ("starting", "ready", "running", "stopping", "stopped", "error")
CONTROL_COMMANDS = ("stop", "shutdown")


class DecodeError(ValueError):
    """A payload is not a valid message of the expected type; `reason` says why (path: problem)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class EncodeError(ValueError):
    """A message cannot be encoded because one of its fields is invalid; the text names the field."""


class _Invalid(Exception):
    """Internal: a validation failure, with the path to the offending field built up on the way out."""

    def __init__(self, message: str, path: str = ""):
        super().__init__(message)
        self.message = message
        self.path = path

    def at(self, name: str) -> _Invalid:
        sep = "" if not self.path or self.path.startswith("[") else "."
        self.path = f"{name}{sep}{self.path}"
        return self

    def __str__(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


# ---------------------------------------------------------------------------------------------
# Field specs: each knows how to check a Python value into its wire form and parse it back.
# ---------------------------------------------------------------------------------------------


class Spec(abc.ABC):
    """A field's type, bounds and wire form. `check` (encode side) and `parse` (decode side)."""

    default: Any = dataclasses.MISSING
    show_in_repr: bool = True

    @abc.abstractmethod
    def check(self, value: Any) -> Any:
        """Python value -> msgpack-able wire object; raises _Invalid."""

    @abc.abstractmethod
    def parse(self, obj: Any) -> Any:
        """msgpack object -> Python value; raises _Invalid."""

    def equal(self, a: Any, b: Any) -> bool:
        return bool(a == b)


def _type_name(obj: Any) -> str:
    return "nil" if obj is None else type(obj).__name__


_NUMBERS = (int, float, np.integer, np.floating)


def _as_float(x: Any) -> float:
    """A real number as a Python float (bool, strings, arrays refused); range not checked."""
    t = type(x)
    if t is float:
        return x
    if t is int or (t is not bool and isinstance(x, _NUMBERS)):
        return float(x)
    raise _Invalid(f"expected a number, got {_type_name(x)}")


class Int(Spec):
    """An integer in [lo, hi] (bool is refused)."""

    def __init__(self, lo: int = 0, hi: int = INT64_MAX, default: Any = dataclasses.MISSING):
        self.lo, self.hi, self.default = lo, hi, default

    def _range(self, v: int) -> int:
        if not self.lo <= v <= self.hi:
            raise _Invalid(f"{v} outside [{self.lo}, {self.hi}]")
        return v

    def check(self, value: Any) -> int:
        if isinstance(value, bool | np.bool_):
            raise _Invalid("expected an integer, got bool")
        try:
            v = operator.index(value)
        except TypeError:
            raise _Invalid(f"expected an integer, got {_type_name(value)}") from None
        return self._range(v)

    def parse(self, obj: Any) -> int:
        if type(obj) is not int:
            raise _Invalid(f"expected an integer, got {_type_name(obj)}")
        return self._range(obj)


class Real(Spec):
    """A finite float in [lo, hi]; on the wire always a msgpack float."""

    def __init__(
        self, lo: float = -math.inf, hi: float = math.inf, default: Any = dataclasses.MISSING
    ):
        self.lo, self.hi, self.default = lo, hi, default

    def _range(self, v: float) -> float:
        if not math.isfinite(v):
            raise _Invalid(f"must be finite, got {v}")
        if not self.lo <= v <= self.hi:
            raise _Invalid(f"{v} outside [{self.lo}, {self.hi}]")
        return v

    def check(self, value: Any) -> float:
        return self._range(_as_float(value))

    def parse(self, obj: Any) -> float:
        if type(obj) is not float:
            raise _Invalid(f"expected a float, got {_type_name(obj)}")
        return self._range(obj)


class Bool(Spec):
    def __init__(self, default: Any = dataclasses.MISSING):
        self.default = default

    def check(self, value: Any) -> bool:
        if not isinstance(value, bool | np.bool_):
            raise _Invalid(f"expected true/false, got {_type_name(value)}")
        return bool(value)

    def parse(self, obj: Any) -> bool:
        if type(obj) is not bool:
            raise _Invalid(f"expected true/false, got {_type_name(obj)}")
        return obj


class Text(Spec):
    """A string of at most `max_len` characters, optionally one of `choices`."""

    def __init__(
        self,
        max_len: int = MAX_TEXT_LEN,
        choices: tuple[str, ...] | None = None,
        nonempty: bool = False,
        default: Any = dataclasses.MISSING,
    ):
        self.max_len, self.choices, self.nonempty, self.default = (
            max_len,
            choices,
            nonempty,
            default,
        )

    def _valid(self, v: str) -> str:
        if self.choices is not None and v not in self.choices:
            raise _Invalid(f"{v[:40]!r} not one of {list(self.choices)}")
        if len(v) > self.max_len:
            raise _Invalid(f"string of {len(v)} characters, at most {self.max_len}")
        if self.nonempty and not v:
            raise _Invalid("must not be empty")
        return v

    def check(self, value: Any) -> str:
        if not isinstance(value, str):
            raise _Invalid(f"expected a string, got {_type_name(value)}")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise _Invalid("not encodable as UTF-8") from None
        return self._valid(value)

    def parse(self, obj: Any) -> str:
        if type(obj) is not str:
            raise _Invalid(f"expected a string, got {_type_name(obj)}")
        return self._valid(obj)


class Vec(Spec):
    """A fixed-length tuple of finite floats (positions, quaternions, normals).

    `unit=True` also requires a Euclidean norm within `tol` of 1 (quaternions, normals).
    """

    def __init__(
        self, n: int, unit: bool = False, tol: float = 1e-3, default: Any = dataclasses.MISSING
    ):
        self.n, self.unit, self.tol, self.default = n, unit, tol, default

    def _norm_ok(self, v: tuple[float, ...]) -> tuple[float, ...]:
        if self.unit:
            norm = math.hypot(*v)
            if not abs(norm - 1.0) <= self.tol:
                raise _Invalid(f"norm {norm:.6g} is not 1 (tolerance {self.tol})")
        return v

    def check(self, value: Any) -> list[float]:
        if isinstance(value, str | bytes | dict) or not hasattr(value, "__len__"):
            raise _Invalid(f"expected {self.n} numbers, got {_type_name(value)}")
        if len(value) != self.n:
            raise _Invalid(f"expected {self.n} numbers, got {len(value)}")
        out = []
        for i, x in enumerate(value):
            try:
                f = _as_float(x)
            except _Invalid as e:
                raise e.at(f"[{i}]") from None
            if not math.isfinite(f):
                raise _Invalid(f"must be finite, got {f}", f"[{i}]")
            out.append(f)
        self._norm_ok(tuple(out))
        return out

    def parse(self, obj: Any) -> tuple[float, ...]:
        if type(obj) is not list or len(obj) != self.n:
            n = len(obj) if type(obj) is list else _type_name(obj)
            raise _Invalid(f"expected a list of {self.n} floats, got {n}")
        for i, x in enumerate(obj):
            if type(x) is not float:
                raise _Invalid(f"expected a float, got {_type_name(x)}", f"[{i}]")
            if not math.isfinite(x):
                raise _Invalid(f"must be finite, got {x}", f"[{i}]")
        return self._norm_ok(tuple(obj))

    def equal(self, a: Any, b: Any) -> bool:
        return len(a) == len(b) and all(float(x) == float(y) for x, y in zip(a, b, strict=True))


class Seq(Spec):
    """A tuple of items of one spec, `min_len` to `max_len` long (a msgpack array)."""

    def __init__(
        self, item: Spec, max_len: int, min_len: int = 0, default: Any = dataclasses.MISSING
    ):
        self.item, self.max_len, self.min_len, self.default = item, max_len, min_len, default

    def _len(self, n: int) -> None:
        if not self.min_len <= n <= self.max_len:
            raise _Invalid(f"{n} items, expected {self.min_len} to {self.max_len}")

    def check(self, value: Any) -> list[Any]:
        if not isinstance(value, list | tuple):
            raise _Invalid(f"expected a sequence, got {_type_name(value)}")
        self._len(len(value))
        out = []
        for i, v in enumerate(value):
            try:
                out.append(self.item.check(v))
            except _Invalid as e:
                raise e.at(f"[{i}]") from None
        return out

    def parse(self, obj: Any) -> tuple[Any, ...]:
        if type(obj) is not list:
            raise _Invalid(f"expected an array, got {_type_name(obj)}")
        self._len(len(obj))
        out = []
        for i, v in enumerate(obj):
            try:
                out.append(self.item.parse(v))
            except _Invalid as e:
                raise e.at(f"[{i}]") from None
        return tuple(out)

    def equal(self, a: Any, b: Any) -> bool:
        return len(a) == len(b) and all(self.item.equal(x, y) for x, y in zip(a, b, strict=True))


class Table(Spec):
    """A dict from bounded names to values of one spec (a msgpack map), at most `max_len` entries."""

    def __init__(
        self,
        value: Spec,
        max_len: int,
        key_len: int = MAX_NAME_LEN,
        default: Any = dataclasses.MISSING,
    ):
        self.key = Text(key_len, nonempty=True)
        self.value, self.max_len, self.default = value, max_len, default

    def check(self, value: Any) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise _Invalid(f"expected a mapping, got {_type_name(value)}")
        if len(value) > self.max_len:
            raise _Invalid(f"{len(value)} entries, at most {self.max_len}")
        out = {}
        for k, v in value.items():
            try:
                kk = self.key.check(k)
            except _Invalid as e:
                raise e.at("<key>") from None
            try:
                out[kk] = self.value.check(v)
            except _Invalid as e:
                raise e.at(kk) from None
        return out

    def parse(self, obj: Any) -> dict[str, Any]:
        if type(obj) is not dict:
            raise _Invalid(f"expected a map, got {_type_name(obj)}")
        if len(obj) > self.max_len:
            raise _Invalid(f"{len(obj)} entries, at most {self.max_len}")
        out = {}
        for k, v in obj.items():
            try:
                kk = self.key.parse(k)
            except _Invalid as e:
                raise e.at("<key>") from None
            try:
                out[kk] = self.value.parse(v)
            except _Invalid as e:
                raise e.at(kk) from None
        return out

    def equal(self, a: Any, b: Any) -> bool:
        return a.keys() == b.keys() and all(self.value.equal(a[k], b[k]) for k in a)


class Array(Spec):
    """A numpy array of one dtype; `shape` has an int for a fixed dimension, None for a free one.

    Free dimensions run from `min_dim` to `max_dim`; the element count is at most `max_elems`.
    Float arrays must be finite unless `allow_nonfinite` (e.g. NaN for "no data" cells).
    """

    show_in_repr = False

    def __init__(
        self,
        dtype: str,
        shape: tuple[int | None, ...],
        max_dim: int,
        max_elems: int,
        min_dim: int = 0,
        allow_nonfinite: bool = False,
        default: Any = dataclasses.MISSING,
    ):
        self.dtype = np.dtype(dtype).newbyteorder("<")
        self.wire_dtype = self.dtype.str  # e.g. "<u2", "<f8"; "|u1" for single bytes
        self.shape, self.max_dim, self.min_dim, self.max_elems = shape, max_dim, min_dim, max_elems
        self.check_finite = self.dtype.kind == "f" and not allow_nonfinite
        self.default = default

    def _shape_ok(self, shape: tuple[int, ...]) -> None:
        if len(shape) != len(self.shape):
            raise _Invalid(
                f"{len(shape)}-D array, expected {len(self.shape)}-D {self._shape_text()}"
            )
        for i, (got, want) in enumerate(zip(shape, self.shape, strict=True)):
            if want is None:
                if not self.min_dim <= got <= self.max_dim:
                    raise _Invalid(
                        f"dimension {i} is {got}, expected {self.min_dim} to {self.max_dim}"
                    )
            elif got != want:
                raise _Invalid(f"shape {list(shape)}, expected {self._shape_text()}")
        if math.prod(shape) > self.max_elems:
            raise _Invalid(f"{math.prod(shape)} elements, at most {self.max_elems}")

    def _shape_text(self) -> str:
        return "[" + ", ".join("n" if s is None else str(s) for s in self.shape) + "]"

    def _finite(self, a: np.ndarray) -> None:
        if self.check_finite and a.size and not np.isfinite(a).all():
            raise _Invalid("array holds NaN or inf")

    def check(self, value: Any) -> dict[str, Any]:
        if not isinstance(value, np.ndarray):
            raise _Invalid(f"expected a numpy array, got {_type_name(value)}")
        if value.dtype != self.dtype:
            raise _Invalid(f"dtype {value.dtype}, expected {self.dtype}")
        self._shape_ok(value.shape)
        self._finite(value)
        data = np.ascontiguousarray(value, dtype=self.dtype).tobytes()
        return {"dtype": self.wire_dtype, "shape": list(value.shape), "data": data}

    def parse(self, obj: Any) -> np.ndarray:
        if type(obj) is not dict:
            raise _Invalid(f"expected an array map, got {_type_name(obj)}")
        if obj.keys() != {"dtype", "shape", "data"}:
            raise _Invalid(
                f"array map keys {sorted(map(str, obj))}, expected ['data', 'dtype', 'shape']"
            )
        dtype, shape, data = obj["dtype"], obj["shape"], obj["data"]
        if dtype != self.wire_dtype:
            raise _Invalid(f"dtype {str(dtype)[:16]!r}, expected {self.wire_dtype!r}")
        if type(shape) is not list or not all(type(s) is int and s >= 0 for s in shape):
            raise _Invalid("shape must be a list of non-negative integers")
        self._shape_ok(tuple(shape))
        if type(data) is not bytes:
            raise _Invalid(f"array data must be bin, got {_type_name(data)}")
        want = math.prod(shape) * self.dtype.itemsize
        if len(data) != want:
            raise _Invalid(f"array data is {len(data)} bytes, shape and dtype need {want}")
        a = np.frombuffer(data, dtype=self.dtype).reshape(shape)
        self._finite(a)
        return a

    def equal(self, a: Any, b: Any) -> bool:
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and a.dtype == b.dtype
            and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
        )


class Nested(Spec):
    """A record (see `record`) as a msgpack map."""

    def __init__(self, cls: type, default: Any = dataclasses.MISSING):
        if not hasattr(cls, "_specs"):
            raise TypeError(f"{cls.__name__} is not a @record")
        self.cls, self.default = cls, default

    def check(self, value: Any) -> dict[str, Any]:
        if type(value) is not self.cls:
            raise _Invalid(f"expected {self.cls.__name__}, got {_type_name(value)}")
        return value._to_wire()

    def parse(self, obj: Any) -> Any:
        return self.cls._from_wire(obj)


class Opt(Spec):
    """Either None (msgpack nil) or a value of `inner`; defaults to None."""

    def __init__(self, inner: Spec, default: Any = None):
        self.inner, self.default = inner, default
        self.show_in_repr = inner.show_in_repr

    def check(self, value: Any) -> Any:
        return None if value is None else self.inner.check(value)

    def parse(self, obj: Any) -> Any:
        return None if obj is None else self.inner.parse(obj)

    def equal(self, a: Any, b: Any) -> bool:
        if a is None or b is None:
            return a is None and b is None
        return self.inner.equal(a, b)


# ---------------------------------------------------------------------------------------------
# Records and messages: a class body of `name: type = Spec(...)` lines becomes a frozen dataclass
# with a strict codec.
# ---------------------------------------------------------------------------------------------

R = TypeVar("R")


def _hashable(spec: Spec) -> bool:
    if isinstance(spec, Array | Table):
        return False
    if isinstance(spec, Opt):
        return _hashable(spec.inner)
    if isinstance(spec, Seq):
        return _hashable(spec.item)
    if isinstance(spec, Nested):
        return spec.cls.__hash__ is not None
    return True


def _build(cls: type[R]) -> type[R]:
    specs: list[tuple[str, Spec]] = []
    for name in cls.__dict__.get("__annotations__", {}):
        spec = cls.__dict__.get(name)
        if not isinstance(spec, Spec):
            raise TypeError(f"{cls.__name__}.{name}: declare the field with a Spec")
        if name.startswith("_"):
            raise TypeError(f"{cls.__name__}.{name}: field names must not start with '_'")
        default = spec.default
        kw: dict[str, Any] = {"metadata": {"spec": spec}, "repr": spec.show_in_repr}
        if default is not dataclasses.MISSING:
            kw["default"] = default
        setattr(cls, name, dataclasses.field(**kw))
        specs.append((name, spec))
    cls = dataclasses.dataclass(frozen=True, eq=False, kw_only=True)(cls)
    cls._specs = tuple(specs)  # type: ignore[attr-defined]
    cls._names = frozenset(n for n, _ in specs)  # type: ignore[attr-defined]

    def _to_wire(self: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, spec in self._specs:
            try:
                out[name] = spec.check(getattr(self, name))
            except _Invalid as e:
                raise e.at(name) from None
        problem = self._invariant()
        if problem:
            raise _Invalid(problem)
        return out

    def _from_wire(klass: type, obj: Any) -> Any:
        if type(obj) is not dict:
            raise _Invalid(f"expected a {klass.__name__} map, got {_type_name(obj)}")
        keys = obj.keys() - _ENVELOPE if klass._is_message else obj.keys()
        if keys != klass._names:
            missing = sorted(klass._names - keys)
            extra = sorted(str(k)[:40] for k in keys - klass._names)
            parts = ([f"missing fields {missing}"] if missing else []) + (
                [f"unknown fields {extra}"] if extra else []
            )
            raise _Invalid(f"{klass.__name__}: " + ", ".join(parts))
        kwargs = {}
        for name, spec in klass._specs:
            try:
                kwargs[name] = spec.parse(obj[name])
            except _Invalid as e:
                raise e.at(name) from None
        inst = klass(**kwargs)
        problem = inst._invariant()
        if problem:
            raise _Invalid(problem)
        return inst

    def __eq__(self: Any, other: Any) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(spec.equal(getattr(self, n), getattr(other, n)) for n, spec in self._specs)

    def __hash__(self: Any) -> int:
        return hash(tuple(getattr(self, n) for n, _ in self._specs))

    cls._to_wire = _to_wire  # type: ignore[attr-defined]
    cls._from_wire = classmethod(_from_wire)  # type: ignore[attr-defined]
    cls.__eq__ = __eq__  # type: ignore[method-assign]
    # Hashable (by value) only when every field is: no arrays, no tables.
    cls.__hash__ = __hash__ if all(_hashable(sp) for _, sp in specs) else None  # type: ignore[assignment]
    if not hasattr(cls, "_invariant"):
        cls._invariant = lambda self: None  # type: ignore[attr-defined]
    cls._is_message = False  # type: ignore[attr-defined]
    return cls


@typing.dataclass_transform(kw_only_default=True, frozen_default=True)
def record(cls: type[R]) -> type[R]:
    """Class decorator: a nested record (no type tag) whose fields are declared with `Spec`s.

    A method `_invariant(self) -> str | None` may state a cross-field rule (None = fine).
    """
    return _build(cls)


_ENVELOPE = frozenset({"_t", "_v"})
MESSAGE_TYPES: dict[str, type[Message]] = {}


class Message:
    """Base of all top-level messages: a type tag, a schema version and the strict codec."""

    TYPE: ClassVar[str]
    SCHEMA_VERSION: ClassVar[int]
    _specs: ClassVar[tuple[tuple[str, Spec], ...]]

    def encode(self) -> bytes:
        """msgpack bytes; raises `EncodeError` naming the field if the message is not valid."""
        try:
            wire = self._to_wire()  # type: ignore[attr-defined]
        except _Invalid as e:
            name = type(self).__name__
            raise EncodeError(f"{name}.{e}" if e.path else f"{name}: {e}") from None
        wire["_t"] = self.TYPE
        wire["_v"] = self.SCHEMA_VERSION
        return msgpack.packb(wire, use_bin_type=True)

    @classmethod
    def decode(cls: type[M], raw: bytes | bytearray | memoryview) -> M:
        """The message from `raw`; raises `DecodeError` (with a reason) and nothing else."""
        obj = _unpack(raw)
        tag, version = obj.get("_t"), obj.get("_v")
        if tag != cls.TYPE:
            raise DecodeError(f"wrong message type {str(tag)[:40]!r}, expected {cls.TYPE!r}")
        return cls._decode_obj(obj, version)  # type: ignore[attr-defined]

    @classmethod
    def _decode_obj(cls: type[M], obj: dict[Any, Any], version: Any) -> M:
        if type(version) is not int or version != cls.SCHEMA_VERSION:
            raise DecodeError(
                f"{cls.TYPE}: schema version {str(version)[:20]}, this build reads {cls.SCHEMA_VERSION}"
            )
        try:
            return cls._from_wire(obj)  # type: ignore[attr-defined]
        except _Invalid as e:
            raise DecodeError(f"{cls.TYPE}.{e}" if e.path else f"{cls.TYPE}: {e}") from None
        except (
            TypeError,
            ValueError,
            KeyError,
            AttributeError,
            OverflowError,
        ) as e:  # belt and braces
            raise DecodeError(
                f"{cls.TYPE}: internal decode error {type(e).__name__}: {e}"
            ) from None


M = TypeVar("M", bound=Message)


@typing.dataclass_transform(kw_only_default=True, frozen_default=True)
def message(type_tag: str, version: int) -> Callable[[type[M]], type[M]]:
    """Class decorator for a top-level message (subclass of `Message`) with its wire type tag."""

    def wrap(cls: type[M]) -> type[M]:
        if not issubclass(cls, Message):
            raise TypeError(f"{cls.__name__} must subclass Message")
        if type_tag in MESSAGE_TYPES:
            raise TypeError(f"message type {type_tag!r} declared twice")
        cls.TYPE = type_tag
        cls.SCHEMA_VERSION = version
        cls = _build(cls)
        cls._is_message = True  # type: ignore[attr-defined]
        MESSAGE_TYPES[type_tag] = cls
        return cls

    return wrap


def _unpack(raw: Any) -> dict[Any, Any]:
    if not isinstance(raw, bytes | bytearray | memoryview):
        raise DecodeError(f"payload must be bytes, got {_type_name(raw)}")
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise DecodeError(f"payload of {len(raw)} bytes, at most {MAX_PAYLOAD_BYTES}")
    try:
        obj = msgpack.unpackb(raw, raw=False, strict_map_key=True, use_list=True)
    except Exception as e:  # msgpack raises several types (ExtraData, FormatError, StackError, ...)
        raise DecodeError(f"not a msgpack payload: {type(e).__name__}: {str(e)[:80]}") from None
    if type(obj) is not dict:
        raise DecodeError(f"payload is a msgpack {_type_name(obj)}, expected a message map")
    return obj


def decode_any(raw: bytes | bytearray | memoryview) -> Message:
    """Decode any known message by its type tag; raises `DecodeError` and nothing else."""
    obj = _unpack(raw)
    tag = obj.get("_t")
    cls = MESSAGE_TYPES.get(tag) if type(tag) is str else None
    if cls is None:
        raise DecodeError(f"unknown message type {str(tag)[:40]!r}")
    return cls._decode_obj(obj, obj.get("_v"))


# ---------------------------------------------------------------------------------------------
# Shared spec shorthands
# ---------------------------------------------------------------------------------------------

SEQ = Int(0, INT64_MAX)  # per-sender message counter
STAMP = Int(0, INT64_MAX)  # time.monotonic_ns() on the sender's clock
DURATION = Int(0, INT64_MAX)  # [ns] measured on one clock
SIM_TIME = Real(0.0)  # [s] simulation time
SIDE = Text(8, choices=SIDES)


# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@record
class Pose:
    """A rigid pose in the world frame: position [m] and unit quaternion (w, x, y, z)."""

    pos: tuple[float, float, float] = Vec(3)
    quat: tuple[float, float, float, float] = Vec(4, unit=True)


@record
class Footstep:
    """One foothold: which foot, the sole centre [m] in the world frame and its yaw [rad]."""

    side: str = SIDE
    x: float = Real()
    y: float = Real()
    z: float = Real()
    yaw: float = Real()

    def as_tuple(self) -> tuple[str, float, float, float, float]:
        """(side, x, y, z, yaw), the shape of `sim.courses.footholds_from_geometry` entries."""
        return (self.side, self.x, self.y, self.z, self.yaw)


@record
class BlockPose:
    """Pose of one movable (or any) block of the course, by its course id."""

    id: str = Text(MAX_NAME_LEN, nonempty=True)
    pos: tuple[float, float, float] = Vec(3)
    quat: tuple[float, float, float, float] = Vec(4, unit=True)


@record
class Goal:
    """Where the walk should end: the course goal's x, y [m] in the world frame."""

    x: float = Real()
    y: float = Real()


@record
class Intrinsics:
    """Pinhole intrinsics of a depth image [px]: u = fx * X / Z + cx, v = fy * Y / Z + cy."""

    fx: float = Real(1e-6)
    fy: float = Real(1e-6)
    cx: float = Real()
    cy: float = Real()
    width: int = Int(1, MAX_DEPTH_DIM)
    height: int = Int(1, MAX_DEPTH_DIM)


@record
class Region:
    """One steppable planar region (paper §IV): its plane and outline in the world frame."""

    id: int = Int(0, 2**31 - 1)
    height_m: float = Real()  # mean z of the region's plane
    normal: tuple[float, float, float] = Vec(3, unit=True)  # unit, pointing up
    outline: np.ndarray = Array(
        "f8", (None, 2), MAX_POLYGON_VERTICES, 2 * MAX_POLYGON_VERTICES, min_dim=3
    )
    area_m2: float = Real(0.0)


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------


@message("world_state", version=2)
class WorldState(Message):
    """Motion -> camera (and recorder), >= 60 Hz: the simulated world the camera renders.

    `blocks` holds the current pose of the course's blocks (movable ones at least); `qpos` optionally
    the robot's MuJoCo generalised positions so the camera can render the legs too. `odom_torso` is
    the motion process's own estimate of the torso pose at the same instant, in the frame of its SDB
    and footsteps (leg odometry + IMU, which drifts from the world); the camera passes it on with
    the frame rendered from this state, so vision can express its plans in that frame (v2).
    """

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float = SIM_TIME
    torso: Pose = Nested(Pose)
    left_foot: Pose = Nested(Pose)  # sole centre
    right_foot: Pose = Nested(Pose)
    left_contact: bool = Bool()
    right_contact: bool = Bool()
    blocks: tuple[BlockPose, ...] = Seq(Nested(BlockPose), MAX_BLOCKS)
    phase: str = Text(16, choices=PHASES)
    swing_side: str | None = Opt(SIDE)  # None unless phase == "single"
    phase_progress: float = Real(0.0, 1.0)  # fraction of the current phase elapsed
    step_index: int = Int(0)  # footsteps lifted so far
    qpos: np.ndarray | None = Opt(Array("f8", (None,), MAX_QPOS, MAX_QPOS))
    odom_torso: Pose | None = Opt(Nested(Pose))

    def block_poses(self) -> dict[str, BlockPose]:
        """{block id: its pose}."""
        return {b.id: b for b in self.blocks}

    def _invariant(self) -> str | None:
        ids = [b.id for b in self.blocks]
        if len(set(ids)) != len(ids):
            return "blocks: duplicate block ids"
        return None


@message("plan_request", version=2)
class PlanRequest(Message):
    """Motion -> vision: a gait event asking for footsteps (paper §III: at single-support start, and
    refreshed during the swing so the landing can be replanned mid-swing).

    `target` is the landing the controller holds for the swing foot now; `stance` the stance foot;
    `other_foot` the other sole where it stands on the ground (double support; v2), None in single
    support: the ground under both soles is known by touch, also where the camera cannot see it;
    `stamp_ns` (motion clock) comes back in `FootstepArray.request_stamp_ns` for the round trip.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float = SIM_TIME
    reason: str = Text(32, choices=REQUEST_REASONS)
    phase: str = Text(16, choices=PHASES)
    swing_side: str | None = Opt(SIDE)
    step_index: int = Int(0)  # index of the step being swung (or next to swing)
    target: Footstep | None = Opt(Nested(Footstep))  # current landing target of the swing foot
    stance: Footstep = Nested(Footstep)  # stance foot pose (side = stance side)
    swing_pos: tuple[float, float, float] | None = Opt(Vec(3))  # swing foot's sole centre now [m]
    swing_remaining_s: float = Real(0.0)  # time left until the planned touchdown [s]
    goal: Goal | None = Opt(Nested(Goal))
    # lockstep: plan on the map of the depth frame rendered from this WorldState seq (deterministic)
    frame_world_seq: int | None = Opt(Int(0))
    other_foot: Footstep | None = Opt(Nested(Footstep))  # the other sole on the ground (v2)

    def _invariant(self) -> str | None:
        if self.swing_side is not None and self.swing_side == self.stance.side:
            return "swing_side equals stance.side"
        if self.other_foot is not None and self.other_foot.side == self.stance.side:
            return "other_foot.side equals stance.side"
        if (
            self.target is not None
            and self.swing_side is not None
            and self.target.side != self.swing_side
        ):
            return "target.side differs from swing_side"
        return None


@message("depth_frame", version=2)
class DepthFrame(Message):
    """Camera -> vision (same host): one depth image with the simulated VIO poses at capture.

    `depth` is uint16 millimetres along the optical axis, 0 = no return, shape (height, width).
    `camera` is the pose of the camera's optical frame (x right, y down, z forward, OpenCV
    convention) in the world frame; `base` the torso pose, both as the VIO reports them (the map
    frame). `odom_base` is the torso pose at the same instant in the motion process's footstep frame
    (WorldState.odom_torso), None if unknown: with it, vision plans in motion's frame (v2).
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # capture time, camera-host clock
    sim_time_s: float = SIM_TIME
    world_seq: int | None = Opt(Int(0))  # the WorldState it was rendered from
    intrinsics: Intrinsics = Nested(Intrinsics)
    camera: Pose = Nested(Pose)
    base: Pose = Nested(Pose)
    depth: np.ndarray = Array("u2", (None, None), MAX_DEPTH_DIM, MAX_DEPTH_PIXELS, min_dim=1)
    odom_base: Pose | None = Opt(Nested(Pose))

    def _invariant(self) -> str | None:
        want = (self.intrinsics.height, self.intrinsics.width)
        if self.depth.shape != want:
            return f"depth shape {list(self.depth.shape)} differs from intrinsics {list(want)}"
        return None


@message("footsteps", version=3)
class FootstepArray(Message):
    """Vision -> motion: the planned footsteps answering one PlanRequest (paper §V, Alg. 1).

    `footsteps[0]` is the next landing of the swing foot, then alternating feet. `safety[i]` is the
    edge-distance safety score of footstep i (Eq. 2), `score` the chosen candidate's total score.
    Durations are vision-clock: `request_to_publish_ns` from the receipt of the request to publish,
    `planning_ns` the planner's own compute, `mapping_ns` the compute of the map used,
    `capture_to_map_ns` that frame's capture -> map ready, `frame_age_ns` its capture -> publish
    (so map ready -> publish = frame_age_ns - capture_to_map_ns). Frame stamps are camera-host
    clock, which is the vision host's: the camera process runs beside vision (paper Fig. 2).
    `clock_domain` (v2) names vision's clock (`clock_domain()`): where it is motion's own,
    `stamp_ns` and motion's receive stamp are on one clock and the link is measured one-way.
    `target_invalid` (v3): the swing's landing target of the request is not valid on this map
    (it was tested, not trusted as unobserved), so `footsteps[0]` replaces it however close it is.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # publish time, vision clock
    sim_time_s: float = SIM_TIME  # sim time of the depth frame the map came from (0 if none)
    request_seq: int = SEQ
    request_stamp_ns: int = STAMP  # echoed PlanRequest.stamp_ns (motion clock)
    request_sim_time_s: float = SIM_TIME
    frame_seq: int | None = Opt(Int(0))  # DepthFrame.seq of the map used
    request_to_publish_ns: int = DURATION
    planning_ns: int = DURATION
    mapping_ns: int | None = Opt(DURATION)
    capture_to_map_ns: int | None = Opt(DURATION)
    frame_age_ns: int | None = Opt(DURATION)
    footsteps: tuple[Footstep, ...] = Seq(Nested(Footstep), MAX_FOOTSTEPS)
    safety: tuple[float, ...] = Seq(Real(), MAX_FOOTSTEPS)
    score: float = Real()
    samples: int = Int(0)  # candidates sampled within the time budget
    status: str = Text(16, choices=PLAN_STATUSES)
    reason: str = Text(MAX_TEXT_LEN, default="")  # why partial / failed
    clock_domain: str = Text(MAX_NAME_LEN * 2, default="")  # vision's clock; "" = unknown
    # the request's landing target failed the validity test on this map (v3): not map noise
    target_invalid: bool = Bool(default=False)

    def _invariant(self) -> str | None:
        if len(self.safety) != len(self.footsteps):
            return f"{len(self.safety)} safety scores for {len(self.footsteps)} footsteps"
        if self.status == "ok" and not self.footsteps:
            return "status 'ok' with no footsteps"
        if (self.frame_seq is None) != (self.frame_age_ns is None):
            return "frame_seq and frame_age_ns must both be set or both be None"
        return None


@message("map_summary", version=1)
class MapSummary(Message):
    """Vision -> recorder: what the mapping stage made of one depth frame (paper §IV).

    `stage_ns` maps stage names (e.g. "points", "downsample", "segment", "grid") to their durations.
    `grid_z` is an optional downsampled height grid [m] (NaN = not steppable): cell (i, j) has its
    centre at x = origin_x + (i + 0.5) * res, y = origin_y + (j + 0.5) * res, world frame.
    """

    seq: int = SEQ
    stamp_ns: int = STAMP  # publish time, vision clock
    sim_time_s: float = SIM_TIME  # of the frame
    frame_seq: int = SEQ
    capture_stamp_ns: int = STAMP  # the frame's capture, camera-host (= vision) clock
    mapping_ns: int = DURATION
    stage_ns: dict[str, int] = Table(DURATION, 32)
    points: int = Int(0)  # points that entered segmentation
    regions: tuple[Region, ...] = Seq(Nested(Region), MAX_REGIONS)
    grid_z: np.ndarray | None = Opt(
        Array("f4", (None, None), MAX_GRID_DIM, 512 * 512, allow_nonfinite=True)
    )
    grid_origin_xy: tuple[float, float] = Vec(2, default=(0.0, 0.0))
    grid_resolution_m: float = Real(0.0, default=0.0)

    def _invariant(self) -> str | None:
        if self.grid_z is not None and self.grid_resolution_m <= 0.0:
            return "grid_resolution_m must be > 0 with a grid"
        if self.grid_z is not None and bool(np.isinf(self.grid_z).any()):
            return "grid_z: inf heights (use NaN for no data)"
        return None


@message("status", version=1)
class Status(Message):
    """Any -> any: a process's heartbeat and state (starting / ready / running / stopping / ...)."""

    seq: int = SEQ
    stamp_ns: int = STAMP
    sim_time_s: float | None = Opt(SIM_TIME)  # None where the process has no sim clock
    process: str = Text(MAX_NAME_LEN, nonempty=True)
    state: str = Text(16, choices=PROCESS_STATES)
    pid: int = Int(0, 2**31 - 1, default=0)
    detail: str = Text(MAX_TEXT_LEN, default="")


@message("control", version=1)
class Control(Message):
    """Any -> all: "stop" (safe stop of the walk) or "shutdown" (exit cleanly)."""

    seq: int = SEQ
    stamp_ns: int = STAMP
    sender: str = Text(MAX_NAME_LEN, nonempty=True)
    command: str = Text(16, choices=CONTROL_COMMANDS)
    reason: str = Text(MAX_TEXT_LEN, default="")


# ---------------------------------------------------------------------------------------------
# Latencies on one clock (INTERFACES.md §3)
# ---------------------------------------------------------------------------------------------


def clock_domain() -> str:
    """Which `time.monotonic_ns` this process reads: equal strings = one clock, comparable stamps.

    Linux: the kernel's boot id and the time namespace (CLOCK_MONOTONIC is one per boot and time
    namespace, shared by every process in it, network namespaces included); "" (never equal) where
    that cannot be read."""
    try:
        with open("/proc/sys/kernel/random/boot_id") as fh:
            boot = fh.read().strip()
    except OSError:
        return ""
    try:
        ns = os.stat("/proc/self/ns/time").st_ino
    except OSError:
        ns = 0  # kernels before 5.6 have no time namespaces: one monotonic clock per boot
    return f"linux:{boot}:{ns}"[: MAX_NAME_LEN * 2]


def link_half_rtt_ns(reply: FootstepArray, receive_stamp_ns: int) -> int:
    """One-way vision -> motion transport [ns] from the request/answer round trip, motion clock.

    (receive - request_stamp_ns - request_to_publish_ns) / 2: the round trip less the time the
    request spent inside vision, halved (the two ways assumed equal). Clamped at 0.
    """
    rtt = receive_stamp_ns - reply.request_stamp_ns - reply.request_to_publish_ns
    return max(0, rtt // 2)


def link_one_way_ns(
    reply: FootstepArray, receive_stamp_ns: int, own_clock_domain: str = ""
) -> tuple[int, bool]:
    """(One-way vision -> motion transport of `reply` [ns], whether it was measured on one clock).

    When `reply.clock_domain` is `own_clock_domain` (vision and motion read one monotonic clock):
    receive - `reply.stamp_ns`, the answer's own way, provided it fits in the round trip less
    vision's hold time, as it must on one clock. Otherwise (other hosts, unknown or inconsistent
    stamps): `link_half_rtt_ns`, which assumes the two ways equal.
    """
    if own_clock_domain and reply.clock_domain == own_clock_domain:
        one_way = receive_stamp_ns - reply.stamp_ns
        back = receive_stamp_ns - reply.request_stamp_ns - reply.request_to_publish_ns
        if 0 <= one_way <= back + 1000:  # 1 us for the stamps' rounding
            return one_way, True
    return link_half_rtt_ns(reply, receive_stamp_ns), False


def replan_latency_ns(
    reply: FootstepArray, receive_stamp_ns: int, applied_stamp_ns: int, own_clock_domain: str = ""
) -> int | None:
    """Depth-frame capture -> its footstep applied in the Step Data Buffer [ns], without clock sync.

    frame_age_ns (vision clock) + one-way link (`link_one_way_ns`) + (applied - receive) (motion
    clock). None if the answer was built from no frame.
    """
    if reply.frame_age_ns is None:
        return None
    return (
        reply.frame_age_ns
        + link_one_way_ns(reply, receive_stamp_ns, own_clock_domain)[0]
        + max(0, applied_stamp_ns - receive_stamp_ns)
    )


__all__ = [
    "BlockPose",
    "Control",
    "DecodeError",
    "DepthFrame",
    "EncodeError",
    "Footstep",
    "FootstepArray",
    "Goal",
    "Intrinsics",
    "MESSAGE_TYPES",
    "MapSummary",
    "Message",
    "PlanRequest",
    "Pose",
    "Region",
    "Status",
    "WorldState",
    "clock_domain",
    "decode_any",
    "link_half_rtt_ns",
    "link_one_way_ns",
    "replan_latency_ns",
]
