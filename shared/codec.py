"""The strict, symmetric msgpack codec of the bus messages (`shared.messages` declares them).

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
"""

from __future__ import annotations

import abc
import dataclasses
import math
import operator
import typing
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import msgpack
import numpy as np

MAX_PAYLOAD_BYTES = 8 * 1024 * 1024  # larger payloads are refused before unpacking
INT64_MAX = 2**63 - 1
MAX_NAME_LEN = 64
MAX_TEXT_LEN = 256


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
    """Decode any known message by its type tag; raises `DecodeError` and nothing else. The known
    messages are those declared so far (`shared.messages` declares the bus's on import)."""
    obj = _unpack(raw)
    tag = obj.get("_t")
    cls = MESSAGE_TYPES.get(tag) if type(tag) is str else None
    if cls is None:
        raise DecodeError(f"unknown message type {str(tag)[:40]!r}")
    return cls._decode_obj(obj, obj.get("_v"))
