"""Map plain YAML / dict data onto typed dataclasses, with errors that name the key.

``from_dict(Config, data, where="zoo/ours.yml")`` builds nested dataclasses field by field,
checks types, and rejects unknown keys with the nearest valid key as a suggestion;
:func:`read_yaml_mapping` reads the YAML file such data comes from.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar, Union

import yaml

T = TypeVar("T")


def read_yaml_mapping(path: str | Path, what: str = "file") -> dict:
    """Read a YAML file whose top level is a mapping, with errors that name the file.

    :param path: the file
    :param what: what the file is, for the missing-file message (``no such {what}``)
    :return: its top-level mapping
    :raises FileNotFoundError: when there is no such file
    :raises ValueError: when the file is not valid YAML or its top level is not a mapping
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def suggest(key: str, allowed: typing.Iterable[str]) -> str:
    """A ``did you mean`` hint for an unknown key (empty when nothing is close).

    :param key: the unknown key
    :param allowed: valid keys
    :return: a sentence fragment to append to an error message
    """
    allowed = list(allowed)
    same_case = [a for a in allowed if a.lower() == key.lower()]
    close = same_case or difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_keys(data: dict, allowed: typing.Iterable[str], where: str) -> None:
    """Raise ``ValueError`` for the first key of ``data`` not in ``allowed``.

    :param data: a mapping read from a file
    :param allowed: the keys that are accepted
    :param where: file and path of the mapping, for the message
    """
    allowed = list(allowed)
    for key in data:
        if key not in allowed:
            raise ValueError(
                f"{where}: unknown key {key!r}{suggest(str(key), allowed)} (allowed: {', '.join(sorted(allowed))})"
            )


def _convert(value: Any, tp: Any, where: str) -> Any:  # noqa: C901  (one branch per kind of type)
    """Check / convert one value against a type annotation."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except (TypeError, ValueError) as err:
                errors.append(str(err).removeprefix(f"{where}: "))
        raise TypeError(f"{where}: {value!r} matches none of {_type_name(tp)}: {'; '.join(errors)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise TypeError(f"{where}: expected a mapping for {tp.__name__}, got {type(value).__name__} {value!r}")
        return from_dict(tp, value, where)
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"{where}: expected a list, got {type(value).__name__} {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ValueError(f"{where}: expected {len(args)} values, got {len(value)}: {value!r}")
            return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_convert(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise TypeError(f"{where}: expected a mapping, got {type(value).__name__} {value!r}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp in (str, bool):
        if not isinstance(value, tp):
            raise TypeError(f"{where}: expected {tp.__name__}, got {type(value).__name__} {value!r}")
        return value
    return value


def _type_name(tp: Any) -> str:
    """``int | None`` rather than ``typing.Optional[int]``."""
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (Union, types.UnionType):
        return " | ".join(_type_name(a) for a in args)
    return "None" if tp is type(None) else getattr(tp, "__name__", str(tp))


def _child(where: str, key: str) -> str:
    """``file: key`` below a file name, ``file: key.sub`` deeper."""
    return f"{where}.{key}" if ": " in where else f"{where}: {key}"


def from_dict(cls: type[T], data: dict, where: str = "config") -> T:
    """Build the dataclass ``cls`` from ``data``, recursively.

    :param cls: a dataclass type
    :param data: mapping of field names to values (missing fields keep their defaults)
    :param where: file and key path used in error messages
    :return: an instance of ``cls``
    """
    if not isinstance(data, dict):
        raise TypeError(f"{where}: expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    check_keys(data, fields, where)
    hints = typing.get_type_hints(cls)
    kwargs = {k: _convert(v, hints[k], _child(where, k)) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def merge(base: dict, override: dict) -> dict:
    """Deep-merge ``override`` into a copy of ``base`` (mappings merge, other values replace).

    :param base: the file's values
    :param override: values that win
    :return: the merged mapping
    """
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
