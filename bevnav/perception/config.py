"""Dataclass configs <-> plain dicts (TOML-ready), shared by the encoder configs."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def to_dict(config: Any) -> dict:
    """A dataclass as a plain dict of numbers, strings, lists and nested dicts."""

    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        return value

    return plain(config)


def from_dict(cls: type[T], data: dict) -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclasses and tuples are rebuilt.

    Unknown keys raise ``TypeError`` naming them, so a typo in a TOML file is not ignored.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise TypeError(f"{cls.__name__}: unknown keys {unknown}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = from_dict(hint, value)
        elif typing.get_origin(hint) is tuple and isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


class DictConfig:
    """Mixin for the frozen config dataclasses: ``to_dict()`` / ``from_dict(data)``."""

    def to_dict(self) -> dict:
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: dict):
        return from_dict(cls, data)


def resolve_config(presets: dict, preset: str, config=None, overrides: dict | None = None):
    """The config an encoder is built from: ``config`` (a dataclass or its dict) if given,
    else ``presets[preset]``; then ``overrides`` (field -> value) replace fields."""
    if config is None:
        if preset not in presets:
            raise ValueError(f"unknown preset {preset!r} (choose from {', '.join(presets)})")
        config = presets[preset]
    elif isinstance(config, dict):
        config = from_dict(type(next(iter(presets.values()))), config)
    return dataclasses.replace(config, **overrides) if overrides else config
