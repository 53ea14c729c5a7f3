"""YAML-over-defaults configuration loading with pydantic validation and readable errors.

Each package declares its own frozen, range-checked dataclasses; this module only merges YAML layers and turns
validation failures into one line per problem naming the key, the value and what is allowed.
"""

from __future__ import annotations

import copy
import functools
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import TypeAdapter, ValidationError

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration that does not validate; the message names key, value and allowed range."""


def merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``override`` into a copy of ``base`` (mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def describe_errors(err: ValidationError, *, source: str) -> str:
    """One line per problem: ``source: key.path = value: what is allowed``."""
    lines = []
    for item in err.errors():
        key = ".".join(str(p) for p in item["loc"]) or "(top level)"
        lines.append(f"{source}: {key} = {item.get('input')!r}: {item['msg']}")
    return "\n".join(lines)


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML file whose top level is a mapping (an empty file is an empty mapping)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read configuration: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def package_yaml(package: str, name: str = "defaults.yaml") -> dict[str, Any]:
    """A YAML mapping shipped inside ``package`` (its defaults), as a plain dict (a fresh copy each call)."""
    return copy.deepcopy(_package_yaml(package, name))


@functools.cache
def _package_yaml(package: str, name: str) -> dict[str, Any]:
    # Parsed once per process: parsing costs milliseconds, more than validating, and every in-process flight
    # loads both configurations (a campaign loads them thousands of times).
    return yaml.safe_load(resources.files(package).joinpath(name).read_text(encoding="utf-8")) or {}


def validate(adapter: TypeAdapter[T], data: dict[str, Any], *, source: str) -> T:
    """Validate ``data``; a failure raises ``ConfigError`` with one line per problem."""
    try:
        return adapter.validate_python(data)
    except ValidationError as exc:
        raise ConfigError(describe_errors(exc, source=source)) from exc


def load_layers(
    adapter: TypeAdapter[T],
    defaults: dict[str, Any],
    path: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> T:
    """Defaults, then the YAML file at ``path`` (if any), then ``overrides``, validated as one."""
    data = defaults
    source = "defaults"
    if path is not None:
        data = merge(data, read_yaml(path))
        source = str(path)
    if overrides:
        data = merge(data, overrides)
        source = f"{source} + overrides"
    return validate(adapter, data, source=source)
