"""Config dataclasses from their JSON form (``dataclasses.asdict``), nested ones included."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(cls: type[T], document: dict[str, Any]) -> T:
    """``cls(**document)`` with nested dataclasses rebuilt and JSON lists turned back into the
    tuples a field declares; keys ``cls`` does not have are an error (``TypeError``)."""
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in document.items():
        values[name] = _convert(hints.get(name), value)
    return cls(**values)


def _convert(hint: Any, value: Any) -> Any:
    if value is None or hint is None:
        return value
    options = (
        typing.get_args(hint)
        if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
        else (hint,)
    )
    for option in options:
        if dataclasses.is_dataclass(option) and isinstance(value, dict):
            return from_dict(option, value)
        if (option is tuple or typing.get_origin(option) is tuple) and isinstance(value, list):
            return tuple(value)
    return value
