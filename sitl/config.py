"""Validated YAML configuration (DESIGN §6).

One YAML file per concern (vehicle, sim, task, agent) ships inside its package with every key
set; a user file may override any subset of keys. Each concern is a dataclass: the YAML keys
are its field names, the field type is enforced, and the dataclass's ``validate()`` method
rejects physically meaningless values. Every error is a :class:`ConfigError` whose message
names the offending key (``vehicle.mass_kg: must be > 0, got -1``), so the CLIs print one
line instead of a traceback.

A user file holds sections named after the concerns::

    vehicle:
      mass_kg: 1.2
    sim:
      integrator: bdf5

and :func:`load` picks the section it is asked for; unknown sections are reported by
:func:`check_sections`.
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import importlib
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

T = TypeVar("T")
# libyaml's parser where PyYAML was built with it (~10x faster than the pure-Python one: every
# sitl-run and agent-fly parses several shipped files at start); the same safe subset of YAML
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class ConfigError(ValueError):
    """A configuration problem, phrased for the user (names the key and the file)."""


def read_yaml(path: str | Path) -> dict:
    """Read a YAML mapping from ``path``; a missing file, bad YAML or a non-mapping is a ConfigError."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config file: {e.strerror or e}") from None
    try:
        data = parse_yaml(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise ConfigError(f"{path}: invalid YAML{where}: {problem}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping of sections, got {type(data).__name__}")
    return data


def parse_yaml(text: str) -> Any:
    """The YAML document ``text`` (safe tags only), parsed by libyaml where available."""
    return yaml.load(text, Loader=_LOADER)


def shipped_yaml(package: str, name: str) -> Any:
    """The packaged file ``package/configs/name``, parsed: a fresh copy each call (callers merge
    into it), the file read and parsed once per process (a fork server's vehicles inherit it)."""
    return copy.deepcopy(_shipped_yaml(package, name))


@functools.lru_cache(maxsize=None)
def _shipped_yaml(package: str, name: str) -> Any:
    # beside the package's own file, as the wheel and an editable install both place it
    # (importlib.resources, for zipped packages, would cost ~20 ms of every vehicle's import)
    path = Path(importlib.import_module(package).__file__).parent / "configs" / name
    return parse_yaml(path.read_text())


def check_sections(data: dict, allowed: typing.Iterable[str], source: str) -> None:
    """Reject unknown top-level sections of a user file."""
    allowed = list(allowed)
    for key in data:
        if key not in allowed:
            raise ConfigError(f"{source}: unknown section '{key}' (expected one of: {', '.join(allowed)})")


def require(cond: bool, key: str, message: str) -> None:
    """Raise ConfigError(key: message) unless ``cond``; used by dataclass ``validate()`` methods."""
    if not cond:
        raise ConfigError(f"{key}: {message}")


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = get_origin(tp)
    if origin is Literal:
        choices = get_args(tp)
        if value not in choices:
            raise ConfigError(f"{key}: must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if value is None and len(args) < len(get_args(tp)):
            return None
        errors = []
        for a in args:
            try:
                return _coerce(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")
    if origin in (tuple, list):
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: must be a list, got {type(value).__name__} {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{key}: must be a list of {len(args)} values, got {len(value)}")
            items = [_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_coerce(item_tp, v, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: must be a mapping, got {type(value).__name__}")
        return from_dict(tp, value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be finite, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported config field type {tp!r} for {key}")


def from_dict(cls: type[T], data: dict, where: str) -> T:
    """Build dataclass ``cls`` from ``data``: every key must be a field, every field present."""
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in data:
        if k not in names:
            raise ConfigError(f"{where}.{k}: unknown key (known keys: {', '.join(names)})")
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f"{where}.{f.name}"
        if f.name in data:
            kwargs[f.name] = _coerce(hints[f.name], data[f.name], key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{key}: missing required key")
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate(where)
    return obj


def to_dict(obj: Any) -> dict:
    """Plain-dict view of a config dataclass (for recording as metadata)."""
    return dataclasses.asdict(obj)


def load(cls: type[T], section: str, package: str, default_file: str,
         user: dict | None = None, overrides: dict | None = None) -> T:
    """Load ``section`` of dataclass ``cls``: packaged defaults, then the user file's section, then overrides.

    ``user`` is the parsed user file (see :func:`read_yaml`), ``overrides`` a flat dict of
    command-line values (None values are ignored).
    """
    data = shipped_yaml(package, default_file) or {}
    if section in data and isinstance(data[section], dict):
        data = data[section]
    merged = dict(data)
    if user and section in user:
        part = user[section]
        if part is None:
            part = {}
        if not isinstance(part, dict):
            raise ConfigError(f"{section}: must be a mapping of keys, got {type(part).__name__}")
        merged.update(part)
    if overrides:
        merged.update({k: v for k, v in overrides.items() if v is not None})
    return from_dict(cls, merged, section)
