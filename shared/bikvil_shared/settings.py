"""One settings mechanism for every service: dataclasses of defaults, one loader from a file and the environment.

A service's settings are a dataclass (fields may be nested dataclasses: groups). :func:`load` builds it from

1. the defaults,
2. a settings file (TOML or JSON, ``{"field": value, "group": {"field": value}}``) given as ``file=`` or by the
   variable ``BIKVIL_<SERVICE>_SETTINGS``; an unknown key is an error,
3. environment variables ``BIKVIL_<SERVICE>_<FIELD>`` (top-level fields) and ``BIKVIL_<SERVICE>_<GROUP>_<FIELD>``
   (fields of a group; the short ``BIKVIL_<SERVICE>_<FIELD>`` too when no other group has that field name),
   plus per-service ``aliases`` (full variable name → field path, e.g. ``BIKVIL_PLANT`` → ``plant``),
4. ``override`` keyword arguments (``group.field`` or ``field``),

in that order. Values are parsed by the field's annotation: ``bool`` (1/0, true/false, yes/no, on/off),
``int``, ``float`` (finite only), ``str``, ``Path``, ``Literal[...]`` (one of), ``list``/``tuple`` (comma-separated,
elements parsed alike) and ``X | None`` (empty = None). A bad value raises :class:`SettingsError` naming the
variable (or file key) and the value. :func:`variables` lists every variable of a settings class (docs/contract.md).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import types
import typing
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

S = TypeVar("S")

TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off")


class SettingsError(ValueError):
    """A setting that cannot be used; the message names the variable or key and the bad value."""


def parse_bool(where: str, text: str) -> bool:
    v = text.strip().lower()
    if v in TRUE:
        return True
    if v in FALSE:
        return False
    raise SettingsError(f"{where}={text!r} is not a boolean (use one of {', '.join(TRUE + FALSE)})")


def parse_value(where: str, text: Any, typ: Any) -> Any:
    """``text`` (a string from the environment, or a value from a settings file) as type ``typ``."""
    origin, args = typing.get_origin(typ), typing.get_args(typ)
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        if text is None or (isinstance(text, str) and text.strip() in ("", "none", "None")):
            if len(rest) < len(args):
                return None
        return parse_value(where, text, rest[0] if len(rest) == 1 else str)
    if origin is typing.Literal:
        if text not in args:
            raise SettingsError(f"{where}={text!r} must be one of {', '.join(map(repr, args))}")
        return text
    if origin in (list, tuple) or typ in (list, tuple):
        items = [x.strip() for x in text.split(",") if x.strip()] if isinstance(text, str) else list(text)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(items) != len(args):
                raise SettingsError(f"{where}={text!r} needs {len(args)} comma-separated values")
            return tuple(parse_value(where, x, a) for x, a in zip(items, args))
        el = args[0] if args else str
        out = [parse_value(where, x, el) for x in items]
        return tuple(out) if (origin is tuple or typ is tuple) else out
    if typ is bool:
        if isinstance(text, bool):
            return text
        return parse_bool(where, str(text))
    if typ is int:
        if isinstance(text, bool) or (isinstance(text, float) and not text.is_integer()):
            raise SettingsError(f"{where}={text!r} is not an integer")
        try:
            return int(text)
        except (TypeError, ValueError):
            raise SettingsError(f"{where}={text!r} is not an integer") from None
    if typ is float:
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise SettingsError(f"{where}={text!r} is not a number") from None
        if not math.isfinite(v) or isinstance(text, bool):
            raise SettingsError(f"{where}={text!r} is not a finite number")
        return v
    if typ is Path:
        return Path(str(text))
    if typ is str or typ is Any or typ is object:
        return str(text) if typ is str else text
    raise SettingsError(f"{where}: settings of type {typ!r} cannot be read from text")


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_group(t: Any) -> bool:
    return isinstance(t, type) and dataclasses.is_dataclass(t)


def _groups(cls: type) -> dict[str, type]:
    hints = _hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if _is_group(hints[f.name])}


def _leaves(cls: type, prefix: str = "") -> list[str]:
    """Field paths (``group.sub.field``) of every non-group field, groups nested to any depth."""
    hints, out = _hints(cls), []
    for f in dataclasses.fields(cls):
        if _is_group(hints[f.name]):
            out += _leaves(hints[f.name], f"{prefix}{f.name}.")
        elif f.init:
            out.append(prefix + f.name)
    return out


def _short_names(cls: type) -> dict[str, str]:
    """Leaf name → path for nested fields whose name is unique in the whole tree (and not a top-level field)."""
    paths = _leaves(cls)
    count: dict[str, int] = {}
    for p in paths:
        count[p.rsplit(".", 1)[-1]] = count.get(p.rsplit(".", 1)[-1], 0) + 1
    return {p.rsplit(".", 1)[-1]: p for p in paths if "." in p and count[p.rsplit(".", 1)[-1]] == 1}


def variables(cls: type, service: str, aliases: Mapping[str, Any] | None = None) -> list[tuple[str, str, Any]]:
    """``(variable, field path, default)`` of every setting of ``cls`` read from ``BIKVIL_<SERVICE>_...``
    (the full name of each field; the short names and ``aliases`` are accepted too)."""
    pre = f"BIKVIL_{service.upper()}_"
    default = cls()
    out = [(pre + p.replace(".", "_").upper(), p, _get(default, p)) for p in _leaves(cls)]
    for var, target in (aliases or {}).items():
        path = target[0] if isinstance(target, tuple) else target
        out.append((var, path, _get(default, path)))
    return out


def _get(obj: Any, path: str) -> Any:
    for p in path.split("."):
        obj = getattr(obj, p)
    return obj


def _set(obj: Any, path: str, text: Any, where: str) -> None:
    *head, last = path.split(".")
    for p in head:
        obj = getattr(obj, p)
    names = {f.name for f in dataclasses.fields(obj)}
    if last not in names:
        raise SettingsError(f"{where}: unknown setting {path!r}")
    setattr(obj, last, parse_value(where, text, _hints(type(obj))[last]))


def read_file(path: str | Path) -> dict[str, Any]:
    """A settings file: ``.toml`` or ``.json``; SettingsError when unreadable."""
    p = Path(path)
    try:
        if p.suffix == ".toml":
            import tomllib
            return tomllib.loads(p.read_text())
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise SettingsError(f"settings file {p}: no such file") from None
    except (OSError, ValueError) as e:
        raise SettingsError(f"settings file {p}: unreadable ({e})") from None


def _apply_file(obj: Any, data: Mapping[str, Any], where: str, prefix: str = "") -> None:
    if not isinstance(data, Mapping):
        raise SettingsError(f"{where}: {prefix or 'top level'} must be a table of settings")
    groups = _groups(type(obj))
    for k, v in data.items():
        if k in groups:
            _apply_file(getattr(obj, k), v, where, f"{prefix}{k}.")
        else:
            _set(obj, k, v, f"{where}: {prefix}{k}")


def load(cls: type[S], service: str, env: Mapping[str, str] | None = None, file: str | Path | None = None,
         aliases: Mapping[str, str | tuple[str, Callable[[str], Any]]] | None = None, **override: Any) -> S:
    """``cls`` from defaults, settings file, ``BIKVIL_<SERVICE>_*`` variables and ``override`` (see module doc).

    ``aliases``: variable → field path, or → ``(field path, converter)`` for a value in other units."""
    e = os.environ if env is None else env
    pre = f"BIKVIL_{service.upper()}_"
    obj = cls()
    file = file or e.get(f"{pre}SETTINGS") or None
    if file:
        _apply_file(obj, read_file(file), f"settings file {file}")
    short = _short_names(cls)
    for var, path, _ in variables(cls, service):
        v = e.get(var)
        if v is not None and v != "" and var not in (aliases or {}):
            _set(obj, path, v, var)
    for name, path in short.items():
        var = f"{pre}{name.upper()}"
        v = e.get(var)
        if v is not None and v != "" and e.get(pre + path.replace(".", "_").upper()) in (None, ""):
            _set(obj, path, v, var)
    for var, target in (aliases or {}).items():
        v = e.get(var)
        if v is None or v == "":
            continue
        if isinstance(target, tuple):
            path, conv = target
            try:
                val = conv(v)
            except (TypeError, ValueError):
                raise SettingsError(f"{var}={v!r} is not valid for {path}") from None
            _set(obj, path, val, var)
        else:
            _set(obj, target, v, var)
    for k, v in override.items():
        if "." not in k and k not in {f.name for f in dataclasses.fields(cls)} and k in short:
            k = short[k]
        path_obj = obj
        *head, last = k.split(".")
        try:
            for p in head:
                path_obj = getattr(path_obj, p)
        except AttributeError:
            raise SettingsError(f"unknown {service} setting {k!r}") from None
        if last not in {f.name for f in dataclasses.fields(path_obj)}:
            raise SettingsError(f"unknown {service} setting {k!r}")
        setattr(path_obj, last, v)
    return obj


def as_dict(obj: Any) -> dict[str, Any]:
    """Settings as a plain nested dict (e.g. to write a settings file or show them)."""
    return json.loads(json.dumps(dataclasses.asdict(obj), default=str))


def markdown(cls: type, service: str, aliases: Mapping[str, Any] | None = None) -> str:
    """A Markdown table of the variables of ``cls`` (docs/settings.md is made of these)."""
    rows = ["| variable | setting | default |", "|---|---|---|"]
    rows += [f"| `{v}` | `{p}` | `{d!r}` |" for v, p, d in variables(cls, service, aliases)]
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m bikvil_shared.settings MODULE:CLASS SERVICE``: the variables of a settings class as Markdown."""
    import importlib
    import sys
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or ":" not in argv[0]:
        print("usage: python -m bikvil_shared.settings MODULE:CLASS SERVICE", file=sys.stderr)
        return 2
    mod, _, name = argv[0].partition(":")
    m = importlib.import_module(mod)
    print(markdown(getattr(m, name), argv[1], getattr(m, "ALIASES", None)), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
