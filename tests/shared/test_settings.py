"""The one settings loader: defaults < settings file < BIKVIL_<SERVICE>_* variables < overrides; typed parsing."""
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import pytest

from bikvil_shared.settings import SettingsError, as_dict, load, variables


@dataclass
class Inner:
    limit: float = 0.5
    count: int = 3
    shared_name: int = 1


@dataclass
class Other:
    shared_name: int = 2


@dataclass
class Demo:
    flag: bool = False
    mode: Literal["a", "b"] = "a"
    names: list[str] = field(default_factory=list)
    pair: tuple[int, int] = (1, 2)
    where: Optional[Path] = None
    inner: Inner = field(default_factory=Inner)
    other: Other = field(default_factory=Other)


def test_defaults_and_typed_environment():
    s = load(Demo, "unit", env={"BIKVIL_UNIT_FLAG": "on", "BIKVIL_UNIT_MODE": "b", "BIKVIL_UNIT_NAMES": "x, y",
                                "BIKVIL_UNIT_PAIR": "3,4", "BIKVIL_UNIT_WHERE": "/tmp/w",
                                "BIKVIL_UNIT_INNER_LIMIT": "0.25", "BIKVIL_UNIT_COUNT": "7",
                                "BIKVIL_UNIT_OTHER_SHARED_NAME": "9", "BIKVIL_UNIT_SHARED_NAME": "5"})
    assert s.flag is True and s.mode == "b" and s.names == ["x", "y"] and s.pair == (3, 4)
    assert s.where == Path("/tmp/w") and s.inner.limit == 0.25 and s.inner.count == 7   # short name: unique field
    assert s.other.shared_name == 9 and s.inner.shared_name == 1   # an ambiguous short name is not read
    assert load(Demo, "unit", env={}) == Demo()


@pytest.mark.parametrize("var,value,says", [
    ("BIKVIL_UNIT_FLAG", "maybe", "not a boolean"), ("BIKVIL_UNIT_COUNT", "2.5", "not an integer"),
    ("BIKVIL_UNIT_INNER_LIMIT", "nan", "not a finite number"), ("BIKVIL_UNIT_INNER_LIMIT", "inf", "finite"),
    ("BIKVIL_UNIT_INNER_LIMIT", "big", "not a number"), ("BIKVIL_UNIT_MODE", "c", "must be one of"),
    ("BIKVIL_UNIT_PAIR", "1,2,3", "needs 2")])
def test_bad_values_name_the_variable(var, value, says):
    with pytest.raises(SettingsError, match=says) as e:
        load(Demo, "unit", env={var: value})
    assert var in str(e.value) and repr(value) in str(e.value)


def test_settings_file_then_environment_then_override(tmp_path):
    f = tmp_path / "unit.toml"
    f.write_text('flag = true\n[inner]\nlimit = 0.1\ncount = 4\n')
    s = load(Demo, "unit", env={"BIKVIL_UNIT_SETTINGS": str(f), "BIKVIL_UNIT_INNER_COUNT": "5"}, flag=False)
    assert (s.inner.limit, s.inner.count, s.flag) == (0.1, 5, False)
    j = tmp_path / "unit.json"
    j.write_text('{"inner": {"nope": 1}}')
    with pytest.raises(SettingsError, match="unknown setting"):
        load(Demo, "unit", env={}, file=j)
    j.write_text('{"inner": {"count": "many"}}')
    with pytest.raises(SettingsError, match="inner.count"):
        load(Demo, "unit", env={}, file=j)
    with pytest.raises(SettingsError, match="no such file"):
        load(Demo, "unit", env={}, file=tmp_path / "missing.toml")
    with pytest.raises(SettingsError, match="unknown unit setting"):
        load(Demo, "unit", env={}, bogus=1)


def test_aliases_and_variable_listing():
    s = load(Demo, "unit", env={"OLD_COUNT": "8", "OLD_MB": "2"},
             aliases={"OLD_COUNT": "inner.count", "OLD_MB": ("inner.limit", lambda v: float(v) * 1000)})
    assert s.inner.count == 8 and s.inner.limit == 2000.0
    names = [v for v, _, _ in variables(Demo, "unit")]
    assert "BIKVIL_UNIT_INNER_LIMIT" in names and "BIKVIL_UNIT_FLAG" in names
    assert as_dict(s)["inner"]["count"] == 8
