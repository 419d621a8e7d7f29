"""One reader of settings from a mapping: a TOML table or a config.json object becomes the owner's typed dataclass.

``read(cls, table, where)`` checks every key against the dataclass's own fields and their annotations (integers,
finite numbers, strings, Literals, tuples from lists, optional values, nested dataclasses from sub-tables) and takes
every missing key from ``base`` (default: the dataclass's own defaults), so a default is written once, in the owner,
whichever source gives the rest. Problems are one ``ValueError`` sentence naming the key as the source spells it.
The values themselves (a cooling factor in (0, 1], a known kernel) are checked by the owner's ``__post_init__`` or
``check``, for every source alike.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, Literal


def read_toml(text: str, what: str) -> dict:
    """The top-level table of a TOML text, or one sentence (``what`` names the config) for bad TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{what} is not valid TOML: {err}.") from None


def check_keys(table: Mapping, allowed: Sequence[str] | set[str], where: str) -> None:
    """One sentence for the first key of ``table`` not in ``allowed`` (``where`` names the table)."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r} in {where}; allowed: {', '.join(sorted(allowed))}.")


def read(cls, table: Mapping, where: str, base=None, keys: Mapping[str, str] | None = None):
    """``base`` (default ``cls()``) with the fields ``table`` gives, each checked against its annotation.

    ``keys`` maps the source's key names to field names (a TOML key spelled otherwise than the field, or the
    subset of fields the source may give: a key not in it is refused); by default every field is a key under its
    own name. Fields without a default must be in ``table``. The owner's ``__post_init__`` then checks the values:
    its error comes back prefixed with ``where``.
    """
    if not isinstance(table, Mapping):
        raise ValueError(f"{where} must be a table, got {table!r}.")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    keys = dict(keys) if keys is not None else {name: name for name in fields}
    check_keys(table, keys, where)
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in table.items():
        name = keys[key]
        values[name] = convert(hints[name], value, f"{where} key {key!r}")
    if base is None:
        missing = [key for key, name in keys.items() if name not in values and _required(fields[name])]
        if missing:
            raise ValueError(f"{where} has no {missing[0]!r}.")
        make = lambda: cls(**values)
    else:
        make = lambda: dataclasses.replace(base, **values)
    try:
        return make()
    except (TypeError, ValueError) as err:
        message = str(err)
        for key, name in keys.items():  # the owner names its field in backticks, the source its key in quotes
            message = message.replace(f"`{name}`", repr(key))
        raise ValueError(f"{where}: {message}") from None


def _required(field: dataclasses.Field) -> bool:
    return field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING


def convert(annotation, value, where: str):
    """``value`` as ``annotation`` asks (a list for a tuple, an int for a float), or one sentence saying what
    ``where`` must be."""
    ok, converted = _convert(annotation, value, where)
    if not ok:
        raise ValueError(f"{where} must be {describe(annotation)}, got {value!r}.")
    return converted


def _convert(annotation, value, where: str) -> tuple[bool, Any]:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if annotation is Any:
        return True, value
    if origin in (typing.Union, types.UnionType):
        for option in sorted(args, key=lambda a: a is not type(None)):  # None first: exact before conversions
            ok, converted = _convert(option, value, where)
            if ok:
                return True, converted
        return False, None
    if annotation is type(None):
        return value is None, None
    if origin is Literal:
        return any(value == a and type(value) is type(a) for a in args), value
    if annotation is bool:
        return isinstance(value, bool), value
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if annotation is float:
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return number and math.isfinite(value), float(value) if number else None
    if annotation is str:
        return isinstance(value, str), value
    if origin is tuple or annotation is tuple:
        if not isinstance(value, (list, tuple)):
            return False, None
        if not args:
            return True, tuple(value)
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(items) != len(value):
            return False, None
        out = [_convert(item, v, where) for item, v in zip(items, value)]
        return all(ok for ok, _ in out), tuple(v for _, v in out)
    if origin is dict or annotation is dict:
        return isinstance(value, Mapping), dict(value) if isinstance(value, Mapping) else None
    if dataclasses.is_dataclass(annotation):
        if not isinstance(value, Mapping):
            return False, None
        defaults = not any(_required(f) for f in dataclasses.fields(annotation))  # else the table gives them all
        return True, read(annotation, value, where.replace(" key ", " table ", 1), base=annotation() if defaults else None)
    return isinstance(value, annotation), value


def describe(annotation) -> str:
    """What a value of ``annotation`` is, in words (for the error sentences)."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(describe(a) for a in args if a is not type(None))
    if origin is Literal:
        return "one of " + ", ".join(map(str, args))
    if origin is tuple or annotation is tuple:
        return "a list" if not args or args[-1] is Ellipsis else f"a list of {len(args)}"
    if dataclasses.is_dataclass(annotation) or origin is dict or annotation is dict:
        return "a table"
    return {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}.get(
        annotation, getattr(annotation, "__name__", str(annotation)))
