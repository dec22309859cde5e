"""Fast construction of the codecs' frozen slots dataclasses (parse hot paths only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any, TypeVar

_T = TypeVar("_T")


def slots_function(
    cls: type[_T],
    params: str,
    prelude: list[str],
    values: list[str],
    env: dict[str, Any] | None = None,
) -> Callable[..., _T]:
    """A positional builder for the frozen slots dataclass ``cls``: the same object as
    ``cls(*values)``, several times faster (a frozen ``__init__`` goes through
    ``object.__setattr__`` by name for every field), with the signature ``params``, one
    expression per field (in field order) over them and the names in ``env``, and
    ``prelude`` statements run first (``f = _unpack_from(data, offset)``): a parser
    that unpacks and builds in one call. Only for classes without ``__post_init__``:
    nothing is validated."""
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    if len(values) != len(names):
        raise TypeError(f"{cls.__name__} has {len(names)} fields, got {len(values)} values")
    statements = [f"o.{name} = {value}" for name, value in zip(names, values, strict=True)]
    return slots_code(cls, params, prelude, statements, names, env)


def slots_unpacker(
    cls: type[_T],
    params: str,
    source: str,
    targets: list[str],
    values: dict[str, str],
    env: dict[str, Any] | None = None,
) -> Callable[..., _T]:
    """Like :func:`slots_function` for a value taken mostly from one tuple: ``source`` is
    unpacked in one statement, each item straight into the field named by ``targets``
    or into a local (a name starting with ``_``) that an expression of ``values`` (field
    -> expression, for the other fields) uses. One unpack costs a third of indexing the
    tuple once per field."""
    items = ", ".join(t if t.startswith("_") else f"o.{t}" for t in targets)
    statements = [f"{items}, = {source}"]
    statements += [f"o.{name} = {value}" for name, value in values.items()]
    assigned = [t for t in targets if not t.startswith("_")] + list(values)
    return slots_code(cls, params, [], statements, assigned, env)


def slots_code(
    cls: type[_T],
    params: str,
    prelude: list[str],
    statements: list[str],
    assigned: list[str],
    env: dict[str, Any] | None = None,
) -> Callable[..., _T]:
    """The builder the others generate: ``prelude``, then a new object ``o`` whose fields
    ``statements`` set (``assigned`` names them, each field once), made a ``cls``."""
    lines, scope = slots_lines(cls, statements, assigned)
    scope.update(env or {})
    body = [*prelude, *lines, "return o"]
    src = f"def make({params}):\n" + "".join(f"    {line}\n" for line in body)
    exec(src, scope)  # generated from the dataclass's own field names
    make: Callable[..., _T] = scope["make"]
    return make


def slots_lines(
    cls: type, statements: list[str], assigned: list[str], suffix: str = ""
) -> tuple[list[str], dict[str, Any]]:
    """The lines that build one ``cls`` in a local ``o`` from ``statements`` (which set
    each field of ``o`` once, ``assigned`` naming them), and the names they need;
    ``suffix`` keeps those names apart when one function builds several values."""
    names = [f.name for f in fields(cls)]
    if sorted(assigned) != sorted(names):
        raise TypeError(f"{cls.__name__}: the statements must set each field once")
    # The object is born as an unfrozen twin with the very same slots (plain attribute
    # stores, the interpreter's fast path), then becomes a ``cls``: a frozen dataclass's
    # own route, object.__setattr__ per field, costs ten times as much per field.
    scope: dict[str, Any] = {"_new": object.__new__, f"_twin{suffix}": _twin(cls)}
    scope[f"_cls{suffix}"] = cls
    lines = [f"o = _new(_twin{suffix})", *statements, f"o.__class__ = _cls{suffix}"]
    return lines, scope


def _twin(cls: type) -> type:
    """The unfrozen class with ``cls``'s slots that a builder fills (see slots_code)."""
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__ that this would skip")
    twin = _TWINS.get(cls)
    if twin is None:
        twin = type(f"_{cls.__name__}Parts", cls.__bases__, {"__slots__": cls.__slots__})  # type: ignore[attr-defined]
        if getattr(twin, "__setattr__") is not object.__setattr__:  # noqa: B009 (a class attribute)
            raise TypeError(f"{cls.__name__}: a base class overrides __setattr__")
        _TWINS[cls] = twin
    return twin


# One twin class per dataclass, shared by every builder of it.
_TWINS: dict[type, type] = {}
