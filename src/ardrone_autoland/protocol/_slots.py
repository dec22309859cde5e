"""Fast construction of the codecs' frozen slots dataclasses (parse hot paths only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any, TypeVar

_T = TypeVar("_T")


def slots_constructor(cls: type[_T]) -> Callable[..., _T]:
    """A positional constructor for the frozen slots dataclass ``cls``: the same object as
    ``cls(*values)``, several times faster (a frozen ``__init__`` goes through
    ``object.__setattr__`` by name for every field). Only for classes without
    ``__post_init__``: nothing is validated."""
    n = len(fields(cls))  # type: ignore[arg-type]
    return slots_builder(cls, ", ".join(f"v{i}" for i in range(n)), [f"v{i}" for i in range(n)])


def slots_builder(
    cls: type[_T], params: str, values: list[str], env: dict[str, Any] | None = None
) -> Callable[..., _T]:
    """Like :func:`slots_constructor`, with the signature ``params`` and one expression
    per field (in field order) over them and the names in ``env``: the fields can be
    taken straight from an unpacked tuple, without building an argument list."""
    return slots_function(cls, params, [], values, env)


def slots_function(
    cls: type[_T],
    params: str,
    prelude: list[str],
    values: list[str],
    env: dict[str, Any] | None = None,
) -> Callable[..., _T]:
    """Like :func:`slots_builder`, with ``prelude`` statements run first (``f =
    _unpack_from(data, offset)``): a parser that unpacks and builds in one call."""
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__ that this would skip")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    if len(values) != len(names):
        raise TypeError(f"{cls.__name__} has {len(names)} fields, got {len(values)} values")
    # The object is born as an unfrozen twin with the very same slots (plain attribute
    # stores, the interpreter's fast path), then becomes a ``cls``: a frozen dataclass's
    # own route, object.__setattr__ per field, costs ten times as much per field.
    twin = _TWINS.get(cls)
    if twin is None:
        twin = type(f"_{cls.__name__}Parts", cls.__bases__, {"__slots__": cls.__slots__})  # type: ignore[attr-defined]
        if getattr(twin, "__setattr__") is not object.__setattr__:  # noqa: B009 (a class attribute)
            raise TypeError(f"{cls.__name__}: a base class overrides __setattr__")
        _TWINS[cls] = twin
    scope: dict[str, Any] = {**(env or {}), "_new": object.__new__, "_twin": twin, "_cls": cls}
    body = [f"    {line}" for line in prelude]
    body.append("    o = _new(_twin)")
    body += [f"    o.{name} = {value}" for name, value in zip(names, values, strict=True)]
    body.append("    o.__class__ = _cls")
    src = f"def make({params}):\n" + "\n".join(body) + "\n    return o\n"
    exec(src, scope)  # generated from the dataclass's own field names
    make: Callable[..., _T] = scope["make"]
    return make


# One twin class per dataclass, shared by every builder of it.
_TWINS: dict[type, type] = {}
