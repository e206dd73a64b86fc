"""Generic helpers turning nested dataclass configs into plain dicts / YAML and back."""

from __future__ import annotations

import dataclasses
import enum
import logging
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from fusion_slam import FusionSlamError
from fusion_slam.atomic import atomic_path

log = logging.getLogger(__name__)

T = TypeVar("T")


class ConfigError(FusionSlamError):
    """A configuration value or file is invalid."""


def to_dict(config: Any) -> dict:
    """Nested dataclass -> plain dict (tuples become lists, enums their values)."""

    def convert(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, tuple | list):
            return [convert(v) for v in value]
        if hasattr(value, "value") and hasattr(type(value), "__members__"):
            return value.value
        return value

    return convert(config)


def from_dict(cls: type[T], data: dict | None, where: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys are an error naming the key.

    Types are strict: a ``bool`` field takes only a YAML boolean (``"no"`` in quotes is a string
    and an error), a ``str`` field only a string, an enum field only one of its values (the
    message lists them), numbers only numbers. A class with a ``LEGACY_KEYS`` mapping (old flat
    key -> (section, field)) also reads those old keys, each with one logged warning."""
    data = dict(data or {})
    legacy = getattr(cls, "LEGACY_KEYS", None)
    if legacy:
        data = _move_legacy_keys(data, legacy, where)
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    names = {f.name for f in dataclasses.fields(cls)}
    for key in data:
        if key not in names:
            raise ConfigError(f"unknown setting '{where}.{key}'")
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        hint = hints[f.name]
        name = f"{where}.{f.name}"
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ConfigError(f"'{name}' must be a mapping")
            kwargs[f.name] = from_dict(hint, value, name)
        elif typing.get_origin(hint) is tuple or hint is tuple:
            kwargs[f.name] = _tuple_of(hint, value, name)
        elif isinstance(hint, type) and issubclass(hint, enum.Enum):
            kwargs[f.name] = _choice(hint, value, name)
        elif hint is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"'{name}' must be true or false, got {value!r}")
            kwargs[f.name] = value
        elif hint is str:
            if not isinstance(value, str):
                raise ConfigError(f"'{name}' must be a string, got {value!r}")
            kwargs[f.name] = value
        elif hint in (int, float):
            kwargs[f.name] = _number(hint, value, name)
        else:
            kwargs[f.name] = value
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _choice(kind: type[enum.Enum], value: Any, name: str) -> enum.Enum:
    """``value`` as a member of enum ``kind`` (a member or one of their values)."""
    if isinstance(value, kind):
        return value
    values = [m.value for m in kind]
    if isinstance(value, str | int) and not isinstance(value, bool) and value in values:
        return kind(value)
    choices = ", ".join(str(v) for v in values)
    raise ConfigError(f"'{name}' must be one of {choices}, got {value!r}")


def _move_legacy_keys(data: dict, legacy: dict[str, tuple[str, str]], where: str) -> dict:
    """``data`` with every old flat key moved into its section (one warning per key); a key
    given both ways is an error."""
    out = {k: v for k, v in data.items() if k not in legacy}
    for key, value in data.items():
        if key not in legacy:
            continue
        section, field = legacy[key]
        target = out.get(section, {})
        if not isinstance(target, dict):
            raise ConfigError(f"'{where}.{section}' must be a mapping")
        if field in target:
            raise ConfigError(
                f"'{where}.{key}' (old flat key) and '{where}.{section}.{field}' are both given"
            )
        log.warning(
            "config: '%s.%s' is an old flat key, read as '%s.%s.%s' (move it there)",
            where,
            key,
            where,
            section,
            field,
        )
        out[section] = {**target, field: value}
    return out


def _number(kind: type, value: Any, name: str) -> int | float:
    """``value`` as ``kind`` (int or float; an int is a valid float), else a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"'{name}' must be a number, got {value!r}")
    if kind is int:
        if not float(value).is_integer():
            raise ConfigError(f"'{name}' must be an integer, got {value!r}")
        return int(value)
    return float(value)


def _tuple_of(hint: Any, value: Any, name: str) -> tuple:
    """A YAML list as the tuple ``hint`` asks for; numbers are checked like plain fields."""
    if not isinstance(value, list | tuple):
        raise ConfigError(f"'{name}' must be a list, got {value!r}")
    args = typing.get_args(hint)
    if not args:  # a bare ``tuple``: anything goes
        return tuple(value)
    if len(args) == 2 and args[1] is Ellipsis:
        kinds = (args[0],) * len(value)
    elif len(args) != len(value):
        raise ConfigError(f"'{name}' must have {len(args)} elements, got {len(value)}")
    else:
        kinds = args
    return tuple(
        _number(kind, v, name) if kind in (int, float) else v for kind, v in zip(kinds, value)
    )


def save_yaml(config: Any, path: str | Path) -> None:
    """Write ``config`` as YAML through a temporary file and an atomic rename."""
    with atomic_path(path) as tmp:
        Path(tmp).write_text(yaml.safe_dump(to_dict(config), sort_keys=False))


def read_yaml_mapping(path: str | Path, what: str = "config file") -> dict:
    """The mapping in YAML file ``path``; a missing, unreadable, malformed or non-mapping file is
    one ConfigError line (a syntax error names its line and column). Empty file: ``{}``."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} not found: {path}")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path} is not a text (YAML) file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{what} {path} is not valid YAML{at}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path} must hold a mapping")
    return data


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read a YAML config file into ``cls``; a missing or malformed file is a ConfigError."""
    return from_dict(cls, read_yaml_mapping(path), where=Path(path).stem)


def require_positive(
    where: str, *, error: type[ConfigError] = ConfigError, **values: float
) -> None:
    """Raise ``error`` (a ConfigError) naming the first value that is not > 0 (NaN is not)."""
    for name, value in values.items():
        if not value > 0:
            raise error(f"{where}.{name} must be > 0, got {value}")


def require_non_negative(
    where: str, *, error: type[ConfigError] = ConfigError, **values: float
) -> None:
    """Raise ``error`` (a ConfigError) naming the first value that is not >= 0 (NaN is not)."""
    for name, value in values.items():
        if not value >= 0:
            raise error(f"{where}.{name} must be >= 0, got {value}")


def require_in_range(
    where: str,
    name: str,
    value: float,
    low: float,
    high: float,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Raise ConfigError unless ``low <= value <= high`` (``low < value`` when ``low_open``,
    ``value < high`` when ``high_open``)."""
    ok = (value > low if low_open else value >= low) and (
        value < high if high_open else value <= high
    )
    if not ok:
        left, right = "(" if low_open else "[", ")" if high_open else "]"
        raise ConfigError(f"{where}.{name} must be in {left}{low:g}, {high:g}{right}, got {value}")
