"""Fast construction of the codecs' frozen slots dataclasses (parse hot paths only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields
from typing import Any, TypeVar

_T = TypeVar("_T")


def slots_constructor(cls: type[_T]) -> Callable[..., _T]:
    """A positional constructor for the frozen slots dataclass ``cls`` that sets the slots
    through their member descriptors: the same object as ``cls(*values)``, about 3x
    faster (a frozen ``__init__`` goes through ``object.__setattr__`` by name for every
    field). Only for classes without ``__post_init__``: nothing is validated."""
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__ that this would skip")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    env: dict[str, Any] = {"_new": object.__new__, "_cls": cls}
    body = ["    o = _new(_cls)"]
    for i, name in enumerate(names):
        env[f"_set{i}"] = getattr(cls, name).__set__  # the slot's member descriptor
        body.append(f"    _set{i}(o, v{i})")
    args = ", ".join(f"v{i}" for i in range(len(names)))
    src = f"def make({args}):\n" + "\n".join(body) + "\n    return o\n"
    exec(src, env)  # generated from the dataclass's own field names
    make: Callable[..., _T] = env["make"]
    return make
