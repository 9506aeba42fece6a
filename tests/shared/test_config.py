from dataclasses import dataclass, field

import pytest

from shared.config import ConfigError, load, replace


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    enabled: bool = True


@dataclass(frozen=True)
class Outer:
    rate_hz: int = 500
    name: str = "x"
    limits_m: tuple[float, float] = (-0.1, 0.2)
    inner: Inner = field(default_factory=Inner)


def test_defaults_and_partial_toml(tmp_path):
    assert load(Outer) == Outer()
    p = tmp_path / "c.toml"
    p.write_text("rate_hz = 250\n[inner]\ngain = 3\n")
    c = load(Outer, p)
    assert (
        c.rate_hz == 250
        and c.inner.gain == 3.0
        and isinstance(c.inner.gain, float)
        and c.inner.enabled
    )


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ("rate = 1", "rate"),
        ("rate_hz = 1.5", "rate_hz"),
        ('[inner]\ngain = "hi"', "inner.gain"),
        ("limits_m = [1.0]", "limits_m"),
        ("[inner]\nenabled = 1", "inner.enabled"),
        ("inner = 3", "inner"),
    ],
)
def test_bad_values_name_the_field(doc, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load(Outer, doc)


def test_section_and_replace():
    c = load(Inner, {"inner": {"gain": 2.0}}, section="inner")
    assert c.gain == 2.0
    assert replace(c, enabled=False).enabled is False
    with pytest.raises(ConfigError):
        replace(c, gain="fast")
