"""Frozen dataclasses to and from plain dictionaries and TOML, with named validation errors.

The conversion is driven by the dataclasses' type hints, so every section of a scene (from
``meshes``, ``fluid``, ``grains``, ``coupling`` or a demo's own case) loads and saves the same
way. Supported field types: bool, int, float, str, ``Literal[...]``, ``tuple[T, ...]``,
``tuple[T1, T2]``, ``dict[str, T]``, nested dataclasses, and ``X | None``.

TOML has no null: a field whose value is None is left out when saving, and a key left out when
loading takes the field's default. A ``--set key=none`` removes a key the same way.
"""

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from typing import Any


class SceneError(ValueError):
    """A scene value is invalid; the message starts with its dotted path."""


def _join(path: str, key: str) -> str:
    if not path:
        return key
    return f"{path}{key}" if key.startswith("[") else f"{path}.{key}"


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp is str:
        return "a string"
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(v) for v in typing.get_args(tp))
    if origin is tuple:
        return "a list"
    if origin is dict:
        return "a table"
    if dataclasses.is_dataclass(tp):
        return f"a table of {tp.__name__} keys"
    return getattr(tp, "__name__", str(tp))


def convert(value: Any, tp: Any, path: str) -> Any:
    """Convert a plain (TOML) value to type ``tp``; raise SceneError naming ``path``."""
    origin = typing.get_origin(tp)
    if tp is Any or tp is object:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        others = [a for a in args if a is not type(None)]
        errors = []
        for arg in others:
            try:
                return convert(value, arg, path)
            except SceneError as error:
                errors.append(error)
        if len(others) == 1:
            raise errors[0]
        raise SceneError(
            f"{path}: must be " + " or ".join(_describe(a) for a in others) + f" (got {value!r})"
        )
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise SceneError(f"{path}: must be {_describe(tp)} (got {value!r})")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise SceneError(f"{path}: must be true or false (got {value!r})")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SceneError(f"{path}: must be an integer (got {value!r})")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SceneError(f"{path}: must be a number (got {value!r})")
        if not math.isfinite(value):
            raise SceneError(f"{path}: must be a finite number (got {value!r})")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise SceneError(f"{path}: must be a string (got {value!r})")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise SceneError(f"{path}: must be a list (got {value!r})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(convert(v, args[0], _join(path, f"[{i}]")) for i, v in enumerate(value))
        if len(value) != len(args):
            raise SceneError(f"{path}: must be a list of {len(args)} values (got {value!r})")
        return tuple(
            convert(v, a, _join(path, f"[{i}]"))
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is dict:
        key_type, value_type = typing.get_args(tp)
        if not isinstance(value, Mapping):
            raise SceneError(f"{path}: must be a table (got {value!r})")
        return {
            convert(k, key_type, path): convert(v, value_type, _join(path, k))
            for k, v in value.items()
        }
    if dataclasses.is_dataclass(tp):
        if dataclasses.is_dataclass(value) and isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise SceneError(f"{path}: must be {_describe(tp)} (got {value!r})")
        return from_dict(tp, value, path)
    raise TypeError(f"{path}: unsupported field type {tp!r}")


def field_types(cls: type) -> dict[str, Any]:
    """The resolved type hint of each init field of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls) if f.init}


def from_dict(cls: type, data: Mapping[str, Any], path: str = "", types_: Mapping | None = None):
    """Build dataclass ``cls`` from a mapping, rejecting unknown keys and naming bad fields.

    Args:
        cls: the dataclass to build.
        data: plain values (as read from TOML).
        path: dotted path of this table in the scene, for messages.
        types_: optional overrides of field types (used for sections resolved lazily).
    """
    fields = field_types(cls)
    if types_:
        fields.update({k: v for k, v in types_.items() if k in fields})
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = path or cls.__name__
        raise SceneError(
            f"{_join(path, unknown[0])}: unknown key in {where}; valid keys: {', '.join(fields)}"
        )
    values = {k: convert(v, fields[k], _join(path, k)) for k, v in data.items()}
    try:
        return cls(**values)
    except SceneError:
        raise
    except (ValueError, TypeError) as error:
        message = str(error)
        raise SceneError(_join(path, message) if path else message) from error


def to_dict(obj: Any) -> Any:
    """Plain (TOML-ready) values of a dataclass, recursively; None fields are left out."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            value = getattr(obj, f.name)
            if value is not None:
                out[f.name] = to_dict(value)
        return out
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Mapping):
        return {str(k): to_dict(v) for k, v in obj.items()}
    if isinstance(obj, int | float | str | bool):
        return obj
    if hasattr(obj, "item"):  # numpy scalars
        return obj.item()
    raise TypeError(f"cannot write {type(obj).__name__} value {obj!r} to TOML")


# --- TOML writing (the standard library reads TOML but does not write it) -------------------


def _toml_key(key: str) -> str:
    if key and all(c.isalnum() or c in "_-" for c in key):
        return key
    return _toml_string(key)


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    escaped = escaped.replace("\t", "\\t")
    return f'"{escaped}"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest round-trip representation
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return (
            "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    raise TypeError(f"cannot write {value!r} to TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, Mapping) for v in value)


def dumps_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """TOML text for nested plain values: tables as [sections], lists of tables as [[arrays]]."""
    lines, tables = [], []
    for key, value in data.items():
        if isinstance(value, Mapping) or _is_table_array(value):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    chunks = ["\n".join(lines)] if lines else []
    for key, value in tables:
        name = f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key)
        if isinstance(value, Mapping):
            body = dumps_toml(value, name)
            chunks.append(f"[{name}]\n{body}".rstrip())
        else:
            for item in value:
                chunks.append(f"[[{name}]]\n{dumps_toml(item, name)}".rstrip())
    return "\n\n".join(c for c in chunks if c) + "\n"


def loads_toml(text: str) -> dict[str, Any]:
    """Parse TOML text (errors become SceneError)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SceneError(f"scene file: invalid TOML ({error})") from error


def parse_value(text: str) -> Any:
    """A command-line value: TOML syntax (1e-3, true, [1, 2], "a b"), else the bare string."""
    if text.strip().lower() == "none":
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def get_dotted(data: Mapping[str, Any], dotted: str) -> Any:
    """The value at ``a.b.c`` in nested dictionaries, None where there is none."""
    node: Any = data
    for key in dotted.split("."):
        if not isinstance(node, Mapping) or key not in node:
            return None
        node = node[key]
    return node


def set_dotted(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c = value`` in nested dictionaries (None removes the key)."""
    keys = dotted.split(".")
    if not all(keys):
        raise SceneError(f"{dotted}: not a dotted key (use section.key=value)")
    node = data
    for depth, key in enumerate(keys[:-1]):
        child = node.get(key)
        if child is None:
            child = node[key] = {}
        if isinstance(child, list) and keys[depth + 1].isdigit():
            raise SceneError(
                f"{dotted}: set list entries as a whole ({'.'.join(keys[: depth + 1])}=[...])"
            )
        if not isinstance(child, dict):
            raise SceneError(f"{'.'.join(keys[: depth + 1])}: is a value, not a table")
        node = child
    if value is None:
        node.pop(keys[-1], None)
    else:
        node[keys[-1]] = value
