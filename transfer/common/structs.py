"""Config dataclasses from their JSON form (``dataclasses.asdict``), nested ones included, and
their values checked against the types their fields declare."""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(cls: type[T], document: dict[str, Any]) -> T:
    """``cls(**document)`` with nested dataclasses rebuilt and JSON lists turned back into the
    tuples a field declares; keys ``cls`` does not have are an error (``TypeError``)."""
    if not isinstance(document, dict):
        raise TypeError(f"{cls.__name__}: an object, not {type(document).__name__}")
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in document.items():
        values[name] = convert(hints.get(name), value)
    return cls(**values)


def _options(hint: Any) -> tuple[Any, ...]:
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return typing.get_args(hint)
    return (hint,)


def convert(hint: Any, value: Any) -> Any:
    """``value`` as a field of type ``hint`` holds it: a nested dataclass from its dict, a tuple
    from a list, a float from an int (what JSON and ``--set`` give); anything else unchanged."""
    if value is None or hint is None:
        return value
    for option in _options(hint):
        if dataclasses.is_dataclass(option) and isinstance(value, dict):
            return from_dict(option, value)
        if (option is tuple or typing.get_origin(option) is tuple) and isinstance(value, list):
            return tuple(value)
    if float in _options(hint) and type(value) is int:
        return float(value)
    return value


def matches(hint: Any, value: Any) -> bool:
    """Whether ``value`` has the declared type ``hint`` (bool is not a number here, an int is
    a float; lists and tuples are checked element by element)."""
    if hint is Any or hint is None:
        return True
    if len(options := _options(hint)) > 1:
        return any(matches(option, value) for option in options)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin in (tuple, list):
        if not isinstance(value, (tuple, list)):
            return False
        element = args[0] if args else Any
        return all(matches(element, item) for item in value)
    if origin is dict or hint is dict:
        return isinstance(value, dict)
    if dataclasses.is_dataclass(hint):
        return isinstance(value, hint)
    return True


def describe(hint: Any) -> str:
    """A type as a reader of the error says it: ``float | None`` -> 'a number or null'."""
    words = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    words[type(None)] = "null"
    parts = []
    for option in _options(hint):
        origin, args = typing.get_origin(option), typing.get_args(option)
        if origin in (tuple, list):
            element = describe(args[0]) if args else "values"
            parts.append(f"a list of {element.removeprefix('an ').removeprefix('a ')}s")
        else:
            parts.append(words.get(option, getattr(option, "__name__", str(option))))
    return " or ".join(parts)


def type_error(config: Any, prefix: str = "") -> str | None:
    """The first field of the dataclass ``config`` (nested ones included) whose value does not
    have its declared type, as ``'key=value: expected ...'``; None when every one does."""
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            if error := type_error(value, f"{prefix}{field.name}."):
                return error
        elif not matches(hints[field.name], value):
            shown = (
                json.dumps(value) if isinstance(value, (str, int, float, list, tuple)) else value
            )
            return f"{prefix}{field.name}={shown}: expected {describe(hints[field.name])}"
    return None
