"""Click options for every Scenario knob, shared by `autoland sim`, `fly --sim`, `bench`.

Usage::

    @click.command()
    @scenario_options
    def command(scenario: Scenario, ...) -> None: ...

Each leaf field of :class:`~.scenario.Scenario` (and of its nested ``DynamicsParams`` /
``SensorParams``, prefixed ``--dynamics-`` / ``--sensors-``) becomes one option; options
left unset keep the Scenario default, so the defaults live in one place only.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import itertools
import textwrap
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import click

from ardrone_autoland.sim.scenario import Scenario

F = TypeVar("F", bound=Callable[..., Any])

_PREFIX = "scenario__"


@dataclass(frozen=True, slots=True)
class _Leaf:
    path: tuple[str, ...]
    kind: Any  # float, int, str, bool or ("tuple", n)
    optional: bool
    help: str


@functools.cache
def _attribute_docs(cls: type) -> dict[str, str]:
    """First sentence of each field's attribute docstring (``x: float = 1`` + ``\"\"\"...\"\"\"``).

    DynamicsParams and SensorParams document their fields that way; reusing it keeps the
    option help next to the parameter's source instead of copying it here.
    """
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            text = " ".join(nxt.value.value.split())
            docs[node.target.id] = text.split(". ")[0].rstrip(".").replace("``", "")
    return docs


def _leaves(cls: type, path: tuple[str, ...] = ()) -> list[_Leaf]:
    hints = typing.get_type_hints(cls)
    docs = _attribute_docs(cls)
    leaves: list[_Leaf] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        optional = False
        args = typing.get_args(tp)
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            non_none = [a for a in args if a is not type(None)]
            if len(non_none) != 1:
                continue
            tp, optional = non_none[0], True
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            leaves.extend(_leaves(tp, (*path, f.name)))
            continue
        help_text = f.metadata.get("help") or docs.get(f.name) or f.name.replace("_", " ")
        if tp in (float, int, str, bool):
            leaves.append(_Leaf((*path, f.name), tp, optional, help_text))
        elif typing.get_origin(tp) is tuple:
            items = typing.get_args(tp)
            if items and Ellipsis not in items and all(i in (float, int) for i in items):
                leaves.append(_Leaf((*path, f.name), ("tuple", len(items)), optional, help_text))
    return leaves


def _option_name(path: tuple[str, ...]) -> str:
    return "--" + "-".join(path).replace("_", "-")


def scenario_options(func: F) -> F:
    """Add one click option per Scenario knob and pass ``scenario=Scenario(...)`` to ``func``.

    Options left unset keep the Scenario default; nested parameter sets get a prefix
    (``--dynamics-<field>``, ``--sensors-<field>``). Optional fields take ``none``.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        values = {k: kwargs.pop(k) for k in list(kwargs) if k.startswith(_PREFIX)}
        try:
            kwargs["scenario"] = scenario_from_options(values)
        except ValueError as exc:  # a Scenario check: a clear error before anything runs
            raise click.UsageError(str(exc)) from exc
        return func(*args, **kwargs)

    decorated: Any = wrapper
    defaults = Scenario()
    for leaf in reversed(_leaves(Scenario)):
        param = _PREFIX + "__".join(leaf.path)
        name = _option_name(leaf.path)
        value: Any = defaults
        for part in leaf.path:
            value = getattr(value, part)
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else str(value)
        common: dict[str, Any] = {"default": None, "show_default": shown}
        if leaf.kind is bool:
            decorated = click.option(f"{name}/--no-{name[2:]}", param, help=leaf.help, **common)(
                decorated
            )
        elif isinstance(leaf.kind, tuple):
            decorated = click.option(
                name, param, type=float, nargs=leaf.kind[1], help=leaf.help, **common
            )(decorated)
        else:
            decorated = click.option(
                name,
                param,
                type=_OptionalType(leaf.kind) if leaf.optional else leaf.kind,
                help=leaf.help + (" (or none)" if leaf.optional else ""),
                **common,
            )(decorated)
    return typing.cast(F, decorated)


class _OptionalType(click.ParamType):
    name = "value|none"

    def __init__(self, kind: type) -> None:
        self.kind = kind

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.lower() == "none":
            return _NONE
        try:
            return self.kind(value)
        except ValueError:
            self.fail(f"{value!r} is not a valid {self.kind.__name__} or 'none'", param, ctx)


_NONE = object()  # "none" given on the command line, distinct from "option not given"


def scenario_from_options(values: Mapping[str, Any], base: Scenario | None = None) -> Scenario:
    """Build a Scenario from ``scenario__a__b`` keyed option values; None means unset."""
    scenario = base if base is not None else Scenario()
    nested: dict[tuple[str, ...], Any] = {}
    for key, value in values.items():
        if value is None or not key.startswith(_PREFIX):
            continue
        path = tuple(key[len(_PREFIX) :].split("__"))
        nested[path] = None if value is _NONE else value
    return _replace_paths(scenario, nested)


def _replace_paths(obj: Any, values: dict[tuple[str, ...], Any]) -> Any:
    direct = {p[0]: v for p, v in values.items() if len(p) == 1}
    groups: dict[str, dict[tuple[str, ...], Any]] = {}
    for p, v in values.items():
        if len(p) > 1:
            groups.setdefault(p[0], {})[p[1:]] = v
    for name, sub in groups.items():
        direct[name] = _replace_paths(getattr(obj, name), sub)
    for name, v in list(direct.items()):
        current = getattr(obj, name)
        if isinstance(current, tuple) and isinstance(v, tuple):
            direct[name] = tuple(type(c)(x) for c, x in zip(current, v, strict=True))
    return dataclasses.replace(obj, **direct) if direct else obj
